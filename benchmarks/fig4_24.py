"""Fig 4.24 (Heap 1998, §4.4.4, Figs 4.20-4.24): specificity of an HPDM of automatically
collected hand shapes against the linear PDM, for 20 to 80 patches.

The thesis sampled "just over a thousand" hand shapes from a live video of gestures against a
black background, thresholded, with 100 landmarks at equal intervals round the boundary.
That video is not available; the stand-in is the articulated 2D hand of `jaxshape.data`
(`hand_training_sequence`: a continuous random walk over open hand, fist, pointing, thumb
in/out, fingers together and the hand turned sideways, smooth and sudden changes), rendered
at 320x240 and put through the same automatic pipeline (`jaxshape.image`: Otsu threshold,
largest object, 100 landmarks equally spaced from the left end of the wrist cut, left to
slide along the boundary). The ground truth the specificity needs (the thesis does not say
what it used) is a second, independent sequence from the same generator: its automatically
collected shapes stand for the valid shape region.

Models: a global PCA of 98% of the variance shared by all (the thesis gives no figure), the
linear PDM (±3 s.d. box) and HPDMs with k-means patches, overlap 1.5 (the thesis's), local
variance 90%, Mahalanobis radius 2, nearest-patch constraint. Specificity error (eq 4.10,
90th percentile) with 10,000 uniform random points of the global PCA space (±3 s.d. box);
accuracy error D̂ (eq 4.9) on the held-out shapes. Figs 4.22-4.23 are drawn too: the PDM's
four main modes (±2 s.d.) above the HPDM's shape-space traversals of the same axes, and the
five 'maximally non-valid' shapes (the constrained random shapes farthest from every valid
one) of each model; their distances to the nearest valid shape are reported, which says in
numbers how hand-like they stay. Sizes: 1,100 training and 2,000 ground-truth frames, k = 20,
30, 40, 50, 60, 80; `--quick`: 150 and 150 frames, 1,000 random points, k = 20 and 30, two
modes and traversals drawn.

The thesis: HPDM specificity far better than the linear PDM's (counted as held below half of
it at k=20), "not much improvement in specificity gained by using 80 clusters over 20"
(held if the gain from k=20 to the largest k is under a quarter of the gain from the linear
PDM to k=20), and the HPDM's traversals and worst shapes stay hand-like while the PDM's are
"barely even recognisable as hands" (held if the HPDM's worst five lie under half as far
from a valid shape as the PDM's, and its traversals closer than the PDM's modes).

Usage: python benchmarks/fig4_24.py [--quick] [--json PATH] [--plot PATH] [--seed S]
(the plot also writes PATH's stem + `_traversals.png` and `_nonvalid.png`).
"""

from __future__ import annotations

import os
import time

import _claims
import _common
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data, eval, models
from jaxshape.geometry import align_shapes

VARIANCE = 0.98
OVERLAP = 1.5
KS = (20, 30, 40, 50, 60, 80)
N_SD = 2.0


def sizes(quick: bool) -> dict:
    if quick:
        # every measure at its smallest: two k, two traversals, JIT compiles dominate
        return {"n_train": 150, "n_truth": 150, "n_samples": 1000, "ks": (20, 30), "n_modes": 2,
                "accuracy": True}
    return {"n_train": 1100, "n_truth": 2000, "n_samples": 10_000, "ks": KS, "n_modes": 4,
            "accuracy": True}


def collect(key, n_frames: int):
    t0 = time.perf_counter()
    seq = data.hand_training_sequence(key, n_frames)
    t1 = time.perf_counter()
    hs = data.hand_shape_set(seq, 100)
    return hs, t1 - t0, time.perf_counter() - t1


def to_b(space, shapes):
    aligned, _ = align_shapes(jnp.asarray(shapes), space.mean, space.alignment_weights, True)
    return jax.vmap(space.to_params)(aligned)


def nearest_distance(b, c):
    d, _ = eval.nearest_neighbours(jnp.asarray(b, jnp.float32), c)
    return np.asarray(d, np.float64)


def modes_and_traversals(pdm, hpdm, n_modes: int = 4, n_steps: int = 9):
    """`b` of the PDM's modes (±N_SD s.d.) and the HPDM's traversals of the same axes."""
    modes, travs = [], []
    for m in range(min(n_modes, pdm.n_params)):
        values = jnp.linspace(-N_SD, N_SD, n_steps) * pdm.sd[m]
        b = jnp.zeros((n_steps, pdm.n_params)).at[:, m].set(values)
        modes.append(np.asarray(b))
        travs.append(np.asarray(hpdm.traverse(m, values)))
    return np.stack(modes), np.stack(travs)


def plot(path, ks, spec, pdm_spec, floor, b_train, hpdm_plot, pdm, modes, travs, worst):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxshape.viz import draw_shape, save_figure

    stem = os.path.splitext(path)[0]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.9))
    ax = axes[0]
    ax.plot(ks, spec, "o-", label="HPDM (O = 1.5)")
    ax.axhline(pdm_spec, color="tab:red", ls="--", label="linear PDM")
    ax.axhline(floor, color="grey", ls=":", label="floor (valid shapes)")
    ax.set_xlabel("number of clusters k")
    ax.set_ylabel("specificity error")
    ax.set_ylim(0, None)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Fig 4.24: specificity against k", fontsize=9)
    origins = np.asarray(hpdm_plot.patches.origin)
    for ax, (i, j) in zip(axes[1:], [(0, 1), (0, 2)]):
        ax.plot(b_train[:, i], b_train[:, j], color="0.75", lw=0.5)
        ax.scatter(b_train[:, i], b_train[:, j], s=2, c="0.4")
        ax.scatter(origins[:, i], origins[:, j], s=14, c="tab:orange",
                   label=f"{len(origins)} patch origins")
        ax.set_xlabel(f"b{i}")
        ax.set_ylabel(f"b{j}")
        ax.legend(fontsize=7)
        ax.set_title(f"Fig 4.21: training data, b{j} against b{i}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)

    def shape_row(axs, bs, colour):
        for ax, b in zip(axs, bs):
            shapes = np.asarray(jax.vmap(pdm.from_params)(jnp.asarray(b, jnp.float32)))
            for n, s in enumerate(shapes):
                mid = n == len(shapes) // 2
                draw_shape(ax, s, color="k" if mid else colour, alpha=1.0 if mid else 0.4,
                           lw=1.2 if mid else 0.7)

    n_modes = modes.shape[0]
    fig, axes = plt.subplots(2, n_modes, figsize=(2.7 * n_modes, 5.6), squeeze=False)
    shape_row(axes[0], modes, "tab:red")
    shape_row(axes[1], travs, "tab:blue")
    for m in range(n_modes):
        axes[0, m].set_title(f"PDM mode {m + 1}", fontsize=8)
        axes[1, m].set_title(f"HPDM traversal {m + 1}", fontsize=8)
    for ax in axes.ravel():
        ax.set_aspect("equal")
        ax.invert_yaxis()
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"Fig 4.22: modes (±{N_SD:g} s.d.) of the linear PDM (top) and HPDM "
                 "traversals (bottom)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, stem + "_traversals.png")

    fig, axes = plt.subplots(2, worst["PDM"][0].shape[0], figsize=(12, 5.2), squeeze=False)
    for row, name in enumerate(("PDM", "HPDM")):
        shapes, dist = worst[name]
        for ax, s, d in zip(axes[row], shapes, dist):
            draw_shape(ax, s, color="tab:red" if name == "PDM" else "tab:blue")
            ax.set_title(f"{'linear PDM' if name == 'PDM' else 'HPDM'}: {d:.0f}", fontsize=8)
            ax.set_aspect("equal")
            ax.invert_yaxis()
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle("Fig 4.23: maximally non-valid shapes, with their distance to the nearest "
                 "valid shape", fontsize=9)
    fig.tight_layout()
    save_figure(fig, stem + "_nonvalid.png")


def findings(results: dict) -> dict:
    """The numbers the thesis's claims of Figs 4.22-4.24 are about, from the specificity
    errors (`specificity`: `hpdm` per k of `ks`, `linear_pdm`) and the distances of the drawn
    shapes to the nearest valid one (`drawn`, as `main` builds it), and whether each
    criterion (module docstring) is met."""
    ks, spec = list(results["ks"]), results["specificity"]
    hp, pdm = np.asarray(spec["hpdm"], np.float64), float(spec["linear_pdm"])
    drawn = results["drawn"]
    j20 = int(np.argmin(np.abs(np.asarray(ks) - 20)))
    gain_to_20, gain_past_20 = pdm - hp[j20], hp[j20] - hp[-1]
    worst_ratio = (np.mean(drawn["hpdm_worst5_distance"])
                   / np.mean(drawn["pdm_worst5_distance"]))
    trav_ratio = drawn["hpdm_traversal_distance_median"] / drawn["pdm_mode_distance_median"]
    held = {"far_better_than_pdm": bool(hp[j20] / pdm < 0.5),
            "little_gain_20_to_80": bool(len(ks) > 1 and gain_to_20 > 0
                                         and gain_past_20 < 0.25 * gain_to_20),
            "hpdm_shapes_hand_like": bool(worst_ratio < 0.5 and trav_ratio < 1.0)}
    return {"j20": j20, "ratio20": float(hp[j20] / pdm), "gain_to_20": float(gain_to_20),
            "gain_past_20": float(gain_past_20), "worst_ratio": float(worst_ratio),
            "traversal_ratio": float(trav_ratio), "held": held}


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's claims of Figs 4.22-4.24 from the numbers `findings` takes, with the
    criteria of the module docstring. A --quick run (150 shapes, k = 20 and 30, two traversals)
    tests none of them."""
    ks = list(results["ks"])
    f = findings(results)
    j20 = f["j20"]
    share = (f["gain_past_20"] / f["gain_to_20"] if len(ks) > 1 and f["gain_to_20"]
             else float("nan"))
    k_draw = results["drawn"]["k"]
    return [
        _claims.claim(
            "HPDM specificity far better than the linear PDM's", "far better", f["ratio20"],
            held=f["held"]["far_better_than_pdm"], tested=not quick,
            note=f"HPDM specificity error at k = {ks[j20]} / the linear PDM's; held under 0.5"),
        _claims.claim(
            "little specificity gain from 20 to 80 clusters", "not much improvement", share,
            held=f["held"]["little_gain_20_to_80"] if len(ks) > 1 else None, tested=not quick,
            note=f"the fall from k = {ks[j20]} to {ks[-1]} as a share of the fall from the "
                 f"linear PDM to k = {ks[j20]}; held under 0.25"),
        _claims.claim(
            "HPDM's maximally non-valid shapes stay hand-like", "hand-like", f["worst_ratio"],
            held=f["worst_ratio"] < 0.5, tested=not quick,
            note=f"mean distance of the 5 farthest constrained random shapes from a valid one, "
                 f"HPDM (k = {k_draw}) / linear PDM; held under 0.5"),
        _claims.claim(
            "HPDM's traversals stay closer to valid shapes than the PDM's modes",
            "hand-like", f["traversal_ratio"], held=f["traversal_ratio"] < 1.0,
            tested=not quick,
            note=f"median distance to the nearest valid shape, HPDM (k = {k_draw}) traversals "
                 f"/ PDM modes (±2 s.d.); held under 1"),
    ]


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sz = sizes(args.quick)
    ks = sz["ks"]
    key = jax.random.key(args.seed)
    k_train, k_truth, k_fit, k_spec = jax.random.split(key, 4)
    train, r1, e1 = collect(k_train, sz["n_train"])
    truth, r2, e2 = collect(k_truth, sz["n_truth"])
    counts = {"train": train.silhouettes.counts(), "truth": truth.silhouettes.counts()}
    n_frames = sz["n_train"] + sz["n_truth"]
    print(f"automatically collected hand shapes: {len(train.shapes)} training, "
          f"{len(truth.shapes)} ground truth; rendering {r1 + r2:.0f} s, silhouettes + "
          f"landmarks {e1 + e2:.1f} s ({1000 * (e1 + e2) / n_frames:.1f} ms/frame); "
          f"status {counts}")
    t_start = time.perf_counter()
    pdm = models.PDM.fit(train.shapes, VARIANCE)
    c = to_b(pdm, truth.shapes)
    b_train = np.asarray(to_b(pdm, train.shapes))
    floor = float(np.percentile(nearest_distance(b_train, c), 90))
    spec_pdm = eval.specificity(k_spec, pdm, truth.shapes, space=pdm, n_samples=sz["n_samples"])
    def accuracy(model):
        return float(eval.accuracy(model, truth.shapes).percent) if sz["accuracy"] else None

    acc_pdm = accuracy(pdm)
    spec, acc, hpdms, dims = [], [], {}, {}
    for k in ks:
        hpdm = models.HPDM.fit(k_fit, train.shapes, k, OVERLAP, variance=VARIANCE)
        hpdms[k] = hpdm
        s = eval.specificity(k_spec, hpdm, truth.shapes, space=pdm, n_samples=sz["n_samples"])
        spec.append(float(s.error))
        acc.append(accuracy(hpdm))
        dims[str(k)] = np.bincount(np.asarray(hpdm.patches.dims),
                                   minlength=pdm.n_params + 1).tolist()
        if k == ks[-1]:
            spec_last = s
    run_s = time.perf_counter() - t_start
    pdm_error = float(spec_pdm.error)

    def pc(a):
        return "-" if a is None else f"{a:.3f}"

    print(f"global PCA {VARIANCE:.0%}: {pdm.n_params} modes; linear PDM specificity error "
          f"{pdm_error:.2f}, accuracy error {pc(acc_pdm)}%; floor (training shapes vs the "
          f"same ground truth) {floor:.2f}")
    rows = [[f"k={k}", f"{s:.2f}", f"{s / pdm_error:.2f}", pc(a)]
            for k, s, a in zip(ks, spec, acc)]
    rows.append(["linear PDM", f"{pdm_error:.2f}", "1.00", pc(acc_pdm)])
    print(_common.table(rows, ["model", "specificity error", "/ linear PDM",
                               "accuracy error D̂ %"]))

    # Figs 4.22-4.23 in numbers: how far the drawn shapes lie from a valid one
    k_draw = ks[-1]
    hpdm_draw = hpdms[k_draw]
    modes, travs = modes_and_traversals(pdm, hpdm_draw, sz["n_modes"])
    mode_d = nearest_distance(modes.reshape(-1, pdm.n_params), c)
    trav_d = nearest_distance(travs.reshape(-1, pdm.n_params), c)
    worst = {"PDM": eval.maximally_non_valid(pdm, spec_pdm, 5),
             "HPDM": eval.maximally_non_valid(pdm, spec_last, 5)}
    worst = {n: (np.asarray(s), np.asarray(d, np.float64)) for n, (s, d) in worst.items()}
    rows = [["PDM modes ±2 s.d. / HPDM traversals", f"{np.median(mode_d):.1f}",
             f"{np.median(trav_d):.1f}"],
            ["5 maximally non-valid shapes (mean)", f"{worst['PDM'][1].mean():.1f}",
             f"{worst['HPDM'][1].mean():.1f}"]]
    print(f"distance to the nearest valid shape (global PCA units; HPDM k={k_draw})")
    print(_common.table(rows, ["shapes", "linear PDM", "HPDM"]))

    drawn = {"k": k_draw, "pdm_mode_distance_median": float(np.median(mode_d)),
                  "hpdm_traversal_distance_median": float(np.median(trav_d)),
                  "pdm_worst5_distance": worst["PDM"][1].tolist(),
                  "hpdm_worst5_distance": worst["HPDM"][1].tolist()}
    measured = {"ks": list(ks), "specificity": {"hpdm": spec, "linear_pdm": pdm_error},
                "drawn": drawn}
    f = findings(measured)
    claim_list = _claims.report(claims(measured, args.quick))
    if args.plot:
        plot(args.plot, ks, spec, pdm_error, floor, b_train, hpdm_draw, pdm, modes, travs, worst)
    _common.write_json(args.json, {
        "experiment": "fig4_24",
        "params": {"n_train_frames": sz["n_train"], "n_truth_frames": sz["n_truth"],
                   "n_samples": sz["n_samples"], "ks": list(ks), "overlap": OVERLAP,
                   "variance": VARIANCE, "global_modes": pdm.n_params, "local_variance": 0.9,
                   "radius": 2.0, "method": "nearest", "specificity_extent_sd": 3.0,
                   "n_landmarks": 100, "n_drawn_modes": sz["n_modes"], "seed": args.seed,
                   "quick": args.quick,
                   "data": "synthetic articulated 2D hand (jaxshape.data."
                           "hand_training_sequence), landmarks by jaxshape.image."
                           "extract_silhouettes (thesis: ~1000 shapes from live video)"},
        "n_train_shapes": int(len(train.shapes)), "n_truth_shapes": int(len(truth.shapes)),
        "status_counts": counts, "render_s": r1 + r2, "extract_s": e1 + e2,
        "extract_ms_per_frame": 1000 * (e1 + e2) / n_frames, "model_run_s": run_s,
        "specificity": {"hpdm": spec, "linear_pdm": pdm_error, "floor": floor},
        "accuracy_percent": {"hpdm": acc, "linear_pdm": acc_pdm},
        "ratio_hpdm_to_pdm": [s / pdm_error for s in spec],
        "gain_pdm_to_k20": f["gain_to_20"], "gain_k20_to_kmax": f["gain_past_20"],
        "patch_dims_histogram": dims,
        "drawn": drawn,
        "claims": claim_list, "quick": args.quick,
        "outcome": "\n".join(_claims.line(c) for c in claim_list),
        "held": f["held"],
        "thesis": "HPDM specificity far better than the linear PDM; little gain from 20 to 80 "
                  "clusters; HPDM traversals and maximally non-valid shapes stay hand-like",
    })


if __name__ == "__main__":
    main()
