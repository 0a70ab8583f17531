"""Figs 3.8-3.9 (Heap 1998, §3.4.2): the 'compacter' and the 'annotator' on real hands.

The thesis used 30 photographs of hands, palm down, fingers outstretched, with 61 landmarks
each, some inside the outline. We use the IMM hands (Stegmann & Gomez 2002; 40 photographs of
4 people's left hands, 56 landmarks on the outline only, from the wrist round the five
fingers), read by `jaxshape.io.load_imm_hands` from ../shared/data/imm_hands. So the palm is
represented only by the finger crotches and the sides of the wrist, and the set mixes four
people's hands.

Both algorithms align as the thesis's PDM training does, by Cootes's weighted least squares
(`geometry.landmark_weights`). The compacter runs with the thesis's thresholds (0.05 and 0.04
of the model size). The annotator keeps the thesis's 5 px, 5 degrees and 0.1 with two
changes, printed with the results: its pixel thresholds (pivot variability, merging) are
scaled by `model size / 200 px`, taking the thesis's hands to have been about 200 px across
(its figures do not say; the IMM hands are ~450 px in 800 x 600 images); and its static
threshold is 2.5% of the model size instead of 1.5%, since with four people's hands no
landmark stays within 1.5% after alignment (the palm's stay within 1.6-2.5%).

Prints what each found and whether the thesis's outcome held: the compacter's base set is the
palm; the annotator finds one rigid set per finger and two for the thumb, pivots where
expected (near each finger's base) and a thumb pivot parented by another pivot.

Usage: python benchmarks/fig3_8_9.py [--quick] [--json PATH] [--plot PATH]
"""

from __future__ import annotations

import collections
import sys

import _claims
import _common
import equinox as eqx
import numpy as np

from jaxshape import geometry, io, models
from jaxshape.models import pivots

# Landmark groups of the IMM hand outline (checked by drawing the numbered mean shape).
FINGERS = {"thumb": range(2, 11), "index": range(13, 22), "middle": range(23, 32),
           "ring": range(33, 42), "little": range(43, 52)}
PALM = frozenset({0, 1, 11, 12, 22, 32, 42, 52, 53, 54, 55} | {2, 10, 13, 21, 23, 31, 33, 41,
                                                                43, 51})
THESIS_HAND_PX = 200.0


def finger_of(landmarks) -> str | None:
    """The finger holding at least 75% of the landmarks, if any."""
    counts = collections.Counter(f for i in landmarks for f, r in FINGERS.items() if i in r)
    if not counts:
        return None
    finger, k = counts.most_common(1)[0]
    return finger if k >= 0.75 * len(landmarks) else None


def run_compacter(hands, weights):
    result = pivots.compacter(hands, weights=weights)
    hybrid = models.HybridPDM.fit(hands, result.mapping, 0.95, weights=weights)
    pdm = models.PDM.fit(hands, 1.0, weights=weights)
    groups = collections.defaultdict(list)
    for p in result.mapping.polar_landmarks:
        groups[result.mapping.centre[p]].append(p)
    palm_share = float(np.mean([i in PALM for i in result.base_set]))
    return result, hybrid, {
        "base_set": list(result.base_set), "base_set_size": len(result.base_set),
        "base_set_palm_share": palm_share,
        "palm_in_base_set": float(np.mean([i in result.base_set for i in PALM])),
        "polar_groups": {int(c): ps for c, ps in groups.items()},
        "eigenvalue_sum": result.eigenvalue_sum,
        "pdm_eigenvalue_sum": float(pdm.eigenvalues.sum()),
        "model_size_px": result.model_size,
    }


def run_annotator(hands, weights, scale):
    result = pivots.annotator(hands, static_threshold=0.025, max_variability=5.0 * scale,
                              merge_distance=5.0 * scale, weights=weights)
    hybrid = models.HybridPDM.fit(result.shapes, result.mapping, 0.95)
    n = hands.shape[1]
    # the augmented shapes aligned on the original landmarks, weighted as the input was
    w = np.r_[np.asarray(weights), np.zeros(result.shapes.shape[1] - n)]
    mean = np.asarray(geometry.procrustes(result.shapes, w).mean)
    sets = [{"landmarks": list(s), "finger": finger_of(s),
             "palm_share": float(np.mean([i in PALM for i in s])),
             "parent": result.parents.get(g), "pivot_landmark": result.pivot_landmark.get(g)}
            for g, s in enumerate(result.rigid_sets)]
    pivot_info = []
    for c, lm in result.pivot_landmark.items():
        finger = finger_of(result.rigid_sets[c])
        info = {"child_set": c, "parent_set": result.parents[c], "landmark": lm,
                "new": lm >= n, "finger": finger,
                "mean_position": mean[lm].tolist(),
                "parented_by_pivot": (result.mapping.kind[lm] != 0
                                      and result.mapping.centre[lm] in result.pivot_landmark
                                      .values())}
        if finger is not None:
            r = FINGERS[finger]
            base = 0.5 * (mean[r[0]] + mean[r[-1]])
            width = np.linalg.norm(mean[r[0]] - mean[r[-1]])
            info["distance_to_finger_base_px"] = float(np.linalg.norm(mean[lm] - base))
            info["near_finger_base"] = bool(np.linalg.norm(mean[lm] - base) < width)
        pivot_info.append(info)
    per_finger = collections.Counter(s["finger"] for s in sets if s["finger"])
    return result, hybrid, mean, {
        "rigid_sets": sets, "base_set": list(result.base_set), "root": result.root,
        "pivots": pivot_info, "sets_per_finger": dict(per_finger),
        "eigenvalue_sum": float(hybrid.eigenvalues.sum()),
        "thresholds": {"rigid_threshold": 2.5e-3, "static_threshold": 0.025,
                       "max_variability_px": 5.0 * scale, "merge_distance_px": 5.0 * scale,
                       "min_angle_sd_deg": 5.0, "max_size_ratio_dev": 0.1},
    }


DIGITS = ("index", "middle", "ring", "little")
#: the JSON's name for each claim's verdict, in the order `claims` gives them
FLAGS = ("compacter_base_set_is_palm", "annotator_set_per_finger",
         "annotator_exactly_one_set_per_finger", "annotator_two_thumb_sets",
         "annotator_pivots_where_expected", "annotator_thumb_pivot_parented_by_pivot")


def findings(comp: dict, ann: dict) -> dict:
    """What the compacter and annotator found, in the terms of the thesis's findings."""
    per = ann["sets_per_finger"]
    return {
        "palm_share": comp["base_set_palm_share"], "sets_per_finger": per,
        "fingers_with_a_set": sum(per.get(f, 0) >= 1 for f in DIGITS),
        "fingers_with_one_set": sum(per.get(f, 0) == 1 for f in DIGITS),
        "thumb_sets": per.get("thumb", 0),
        "fingers_pivoted": sorted({p["finger"] for p in ann["pivots"]
                                   if p.get("near_finger_base")}),
        "thumb_pivot_parented_by_pivot": any(p["parented_by_pivot"] and p["finger"] == "thumb"
                                             for p in ann["pivots"]),
    }


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's findings of §3.4.2 from what the compacter (`results["compacter"]`) and
    the annotator (`results["annotator"]`) found, as `run_compacter` and `run_annotator`
    report them. --quick changes no size here (the 40 IMM hands either way), so it tests
    them all."""
    f = findings(results["compacter"], results["annotator"])
    per = ", ".join(f"{k} {v}" for k, v in sorted(f["sets_per_finger"].items())) or "none"
    chain = f["thumb_pivot_parented_by_pivot"]
    return [
        _claims.claim("compacter's base set is the palm", "palm", f["palm_share"],
                      held=f["palm_share"] >= 0.75,
                      note="share of the base set's landmarks on the palm; held at 0.75 or "
                           "more"),
        _claims.claim("annotator finds a rigid set for every finger", "one per finger",
                      f["fingers_with_a_set"], held=f["fingers_with_a_set"] == len(DIGITS),
                      note=f"fingers (of 4, thumb apart) with a set; sets per finger: {per}"),
        _claims.claim("annotator finds exactly one rigid set per finger", "one per finger",
                      f["fingers_with_one_set"], held=f["fingers_with_one_set"] == len(DIGITS),
                      note="fingers (of 4, thumb apart) with exactly one set"),
        _claims.claim("annotator finds two rigid sets for the thumb", "2", f["thumb_sets"],
                      held=f["thumb_sets"] >= 2, note="sets on the thumb; held at 2 or more"),
        _claims.claim("annotator's pivots lie where expected", "near each finger's base",
                      len(f["fingers_pivoted"]), held=len(f["fingers_pivoted"]) >= 4,
                      note=f"digits (of 5) with a pivot within a finger width of their base: "
                           f"{', '.join(f['fingers_pivoted']) or 'none'}; held at 4 or more"),
        _claims.claim("annotator's thumb pivot is parented by another pivot",
                      "pivot 6 parented by pivot 5", "yes" if chain else "no", held=chain),
    ]


def main():
    p = _common.parser(__doc__.splitlines()[0])
    args = p.parse_args()
    try:
        hands = io.load_imm_hands().shapes.astype(np.float32)
    except FileNotFoundError as exc:
        sys.exit(f"fig3_8_9: the IMM hand data are missing ({exc}); they live in "
                 f"../shared/data/imm_hands beside the repository")
    weights = geometry.landmark_weights(hands)
    size = pivots.model_size(geometry.procrustes(hands, weights).mean)
    scale = size / THESIS_HAND_PX

    c_result, c_model, comp = run_compacter(hands, weights)
    a_result, a_model, a_mean, ann = run_annotator(hands, weights, scale)

    print(f"IMM hands: {hands.shape[0]} examples x {hands.shape[1]} outline landmarks "
          f"(thesis: 30 x 61); model size {size:.0f} px")
    print(f"compacter: base set of {comp['base_set_size']} ({comp['base_set_palm_share']:.0%} "
          f"palm landmarks): {comp['base_set']}")
    rows = [[c, ps] for c, ps in sorted(comp["polar_groups"].items())]
    print(_common.table(rows, ["centre", "landmarks polar about it"]))
    print(f"annotator: base set {ann['base_set']}, {len(ann['rigid_sets'])} rigid sets, "
          f"pixel thresholds x {scale:.2f}")
    rows = [[g, s["landmarks"], s["finger"] or ("palm" if s["palm_share"] >= 0.75 else "-"),
             "-" if s["parent"] is None else s["parent"],
             "-" if s["pivot_landmark"] is None else s["pivot_landmark"]]
            for g, s in enumerate(ann["rigid_sets"])]
    print(_common.table(rows, ["set", "landmarks", "part", "parent set", "pivot landmark"]))
    rows = [[pv["landmark"], "new" if pv["new"] else "merged", pv["child_set"],
             pv["parent_set"], pv["finger"] or "-",
             f"{pv.get('distance_to_finger_base_px', float('nan')):.0f}",
             "yes" if pv["parented_by_pivot"] else "no"] for pv in ann["pivots"]]
    print(_common.table(rows, ["pivot", "kind", "child set", "parent set", "finger",
                               "to finger base (px)", "polar about a pivot"]))
    rows = [["linear PDM", f"{comp['pdm_eigenvalue_sum']:.0f}"],
            ["hybrid, compacter", f"{comp['eigenvalue_sum']:.0f}"],
            ["hybrid, annotator (on the N + P augmented landmarks)",
             f"{ann['eigenvalue_sum']:.0f}"]]
    print(_common.table(rows, ["model", "eigenvalue sum (px²)"]))
    claim_list = _claims.report(claims({"compacter": comp, "annotator": ann}, args.quick))
    flags = {k: c["verdict"] == "held" for k, c in zip(FLAGS, claim_list)}

    if args.plot:
        plot(hands, weights, c_result, c_model, a_result, a_model, a_mean, args.plot)
    _common.write_json(args.json, {
        "experiment": "fig3_8_9",
        "params": {"quick": args.quick, "data": "IMM hands, 40 x 56 outline landmarks",
                   "alignment": "landmark_weights (Cootes et al. 1995)",
                   "thesis_hand_px": THESIS_HAND_PX, "pixel_scale": scale},
        "compacter": comp, "annotator": ann, "flags": flags,
        "claims": claim_list, "quick": args.quick,
        "outcome": "\n".join(_claims.line(c) for c in claim_list),
        "outcome_held": all(flags.values()),
        "thesis": "compacter base set = palm (and part of the middle finger); annotator one "
                  "set per finger, two for the thumb, pivots where expected, thumb pivot 6 "
                  "parented by pivot 5",
    })


# the figure's modes of variation, compiled (run op by op, a hybrid model's polar mapping is
# hundreds of small operations); the integer mode is static
_mode_shapes = eqx.filter_jit(lambda model, mode: model.mode_shapes(mode))


def plot(hands, weights, c_result, c_model, a_result, a_model, amean, path):
    from jaxshape.viz import _pyplot, draw_shape, save_figure

    plt = _pyplot()
    n = hands.shape[1]
    fig, axes = plt.subplots(2, 4, figsize=(15, 7.5))
    mean = np.asarray(geometry.procrustes(hands, weights).mean)
    colours = plt.get_cmap("tab10")

    ax = axes[0, 0]
    draw_shape(ax, mean, color="0.6")
    base = np.asarray(c_result.base_set)
    ax.plot(mean[base, 0], mean[base, 1], "o", ms=4, color="tab:red")
    ax.set_title("compacter (a): base set", fontsize=9)

    ax = axes[0, 1]
    draw_shape(ax, mean, color="0.6")
    groups = collections.defaultdict(list)
    for p in c_result.mapping.polar_landmarks:
        groups[c_result.mapping.centre[p]].append(p)
    for k, (c, ps) in enumerate(sorted(groups.items())):
        pts = mean[ps]
        centre = pts.mean(axis=0)
        radius = np.linalg.norm(pts - centre, axis=1).max() + 8.0
        ax.add_patch(plt.Circle(centre, radius, fill=False, color=colours(k % 10)))
        ax.plot([centre[0], mean[c, 0]], [centre[1], mean[c, 1]], color=colours(k % 10), lw=1)
        ax.plot(*mean[c], "s", ms=4, color=colours(k % 10))
    ax.set_title("compacter (b): polar landmarks and centres", fontsize=9)

    ax = axes[1, 0]
    draw_shape(ax, amean[:n], color="0.6")
    for g, s in enumerate(a_result.rigid_sets):
        ax.plot(amean[list(s), 0], amean[list(s), 1], "o", ms=5 - 2 * (g > 9),
                color=colours(g % 10), alpha=0.8)
    ax.set_title("annotator (a): rigid sets", fontsize=9)

    ax = axes[1, 1]
    draw_shape(ax, amean[:n], color="0.6")
    for k, lm in enumerate(a_result.pivot_landmark.values()):
        ax.plot(*amean[lm], "*", ms=9, color="tab:red")
        ax.annotate(str(k + 1), amean[lm], fontsize=8, xytext=(3, 3), textcoords="offset points")
        m = a_result.mapping
        if m.kind[lm] != 0:
            ax.plot([amean[lm, 0], amean[m.centre[lm], 0]], [amean[lm, 1], amean[m.centre[lm], 1]],
                    color="tab:red", lw=1)
    ax.set_title("annotator (b): augmented pivots", fontsize=9)

    for row, model, count in ((0, c_model, n), (1, a_model, n)):
        for mode in range(2):
            ax = axes[row, 2 + mode]
            if mode < model.n_params:
                for k, s in enumerate(np.asarray(_mode_shapes(model, mode))):
                    draw_shape(ax, s[:count], color="k" if k == 2 else "tab:blue",
                               alpha=1.0 if k == 2 else 0.4, lw=1.4 if k == 2 else 0.8)
            ax.set_title(f"{'compacter' if row == 0 else 'annotator'} "
                         f"({'c' if mode == 0 else 'd'}): mode {mode + 1}, ±2 s.d.", fontsize=9)
    for ax in axes.ravel():
        ax.set_aspect("equal")
        ax.invert_yaxis()
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    save_figure(fig, path)


if __name__ == "__main__":
    main()
