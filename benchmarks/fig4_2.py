"""Fig 4.2 (Heap 1998, §4.1, Figs 4.1-4.3): the 'three gesture' hand in PDM shape space.

The thesis's hand video is not available; the stand-in is the articulated 2D hand of
`jaxshape.data` (`three_gestures`: flat palm, fist, pointing and the transitions between
them, both ways round, with small random variation and in-plane drift), rendered at 320x240
and put through the automatic pipeline: threshold (Otsu), the largest object's boundary,
100 landmarks equally spaced by arc length from the left end of the wrist cut
(`jaxshape.image.extract_silhouettes`). A linear PDM (99% of the variance) is fitted and the
training shapes projected onto its three most significant axes b0, b1, b2.

What the thesis reports, and how it is measured here:

- "the data forms a hollow triangle, with each vertex corresponding to one of the gestures and
  the edges being the transitions" (the script goes round the triangle both ways, so every
  transition is there): the vertices are the mean (b0, b1, b2) of each
  gesture's held frames; *hollow* is measured as the distance from the triangle's centre
  to the nearest training shape, over the triangle's inradius (0 for a filled triangle, 1
  for points exactly on the edges; held above 0.5), and *loop* as the largest angular gap
  of the shapes seen from the centre in the triangle's plane (held under 90°).
- "The triangle is also non-planar, bending through the third dimension": the transition
  frames' RMS distance from the plane through the three vertices, over the held frames' RMS
  spread along the same normal (the noise scale); held above 2.
- "Even the mean shape is invalid": the PDM mean's distance (all retained modes) to the
  nearest training shape, over the 95th percentile of the training shapes' own
  nearest-neighbour distances (frames within 3 of each other left out); held above 1.

Usage: python benchmarks/fig4_2.py [--quick] [--json PATH] [--plot PATH] [--seed S]
"""

from __future__ import annotations

import time

import _claims
import _common
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data, models
from jaxshape.geometry import align_shapes

VARIANCE = 0.99
GESTURES = data.THREE_GESTURES


def sizes(quick: bool) -> dict:
    if quick:
        return {"n_frames": 120, "transition": 12, "hold": 5}
    return {"n_frames": 720, "transition": 24, "hold": 8}


def project(pdm, shapes):
    aligned, _ = align_shapes(jnp.asarray(shapes), pdm.mean, pdm.alignment_weights, True)
    return np.asarray(jax.vmap(pdm.to_params)(aligned), np.float64)


def triangle_measures(b3: np.ndarray, labels, phase) -> dict:
    """Hollowness, loop, non-planarity of the first three PDM coordinates."""
    labels, phase = np.asarray(labels), np.asarray(phase)
    hold = phase == "hold"
    verts = np.stack([b3[hold & (labels == g)].mean(0) for g in GESTURES])
    centre = verts.mean(0)
    e1, e2 = verts[1] - verts[0], verts[2] - verts[0]
    normal = np.cross(e1, e2)
    normal /= np.linalg.norm(normal)

    def seg_dist(p, a, b):
        u = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1)
        return np.linalg.norm(p - (a + u * (b - a)))

    inradius = min(seg_dist(centre, verts[i], verts[(i + 1) % 3]) for i in range(3))
    hollow = float(np.min(np.linalg.norm(b3 - centre, axis=1)) / inradius)
    # angular gap round the centre, in the vertices' plane
    u = e1 / np.linalg.norm(e1)
    v = np.cross(normal, u)
    rel = b3 - centre
    ang = np.sort(np.arctan2(rel @ v, rel @ u))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]]))
    max_gap = float(np.degrees(gaps.max()))
    # bending out of the vertices' plane, against the holds' spread along its normal
    off = rel @ normal
    trans = phase == "transition"
    spread = np.sqrt(np.mean(np.concatenate(
        [(off[hold & (labels == g)] - off[hold & (labels == g)].mean()) ** 2
         for g in GESTURES])))
    bend = float(np.sqrt(np.mean(off[trans] ** 2)) / spread)
    edge_d = np.array([min(seg_dist(p, verts[i], verts[(i + 1) % 3]) for i in range(3))
                       for p in b3[trans]])
    return {"vertices": verts.tolist(), "centre": centre.tolist(), "inradius": float(inradius),
            "hollow_ratio": hollow, "max_angular_gap_deg": max_gap, "bend_ratio": bend,
            "out_of_plane_rms": float(np.sqrt(np.mean(off[trans] ** 2))),
            "hold_spread_along_normal": float(spread),
            "transition_distance_to_edges_median": float(np.median(edge_d)),
            "edge_length_mean": float(np.mean([np.linalg.norm(verts[i] - verts[(i + 1) % 3])
                                               for i in range(3)]))}


def mean_shape_measures(b: np.ndarray, frame_index: np.ndarray) -> dict:
    """The mean (b = 0) against the training shapes' own nearest-neighbour distances."""
    d_mean = np.linalg.norm(b, axis=1)
    dist = np.linalg.norm(b[:, None, :] - b[None, :, :], axis=-1)
    near_in_time = np.abs(frame_index[:, None] - frame_index[None, :]) <= 3
    dist[near_in_time] = np.inf
    nn = dist.min(1)
    p95 = float(np.percentile(nn[np.isfinite(nn)], 95))
    return {"mean_to_nearest": float(d_mean.min()), "nearest_index": int(np.argmin(d_mean)),
            "training_nn_p95": p95, "mean_shape_ratio": float(d_mean.min() / p95),
            "training_nn_median": float(np.median(nn[np.isfinite(nn)]))}


def plot(path, shapes, b, labels, phase, pdm, tri, ms):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxshape.viz import draw_shape, save_figure

    colours = {"flat": "tab:blue", "fist": "tab:red", "point": "tab:green"}
    fig, axes = plt.subplots(2, 3, figsize=(12, 7.6))
    labels, phase = np.asarray(labels), np.asarray(phase)
    for ax, (i, j) in zip(axes[0], [(0, 1), (0, 2), (1, 2)]):
        ax.plot(b[:, i], b[:, j], color="0.8", lw=0.6, zorder=1)
        trans = phase != "hold"
        ax.scatter(b[trans, i], b[trans, j], s=4, c="0.5", label="transitions", zorder=2)
        for g, c in colours.items():
            m = (~trans) & (labels == g)
            ax.scatter(b[m, i], b[m, j], s=8, c=c, label=g, zorder=3)
        v = np.asarray(tri["vertices"])
        ax.plot(*v[[0, 1, 2, 0]][:, [i, j]].T, "k--", lw=0.8)
        ax.plot(0, 0, "k+", ms=10, mew=2, label="PDM mean")
        ax.set_xlabel(f"b{i}")
        ax.set_ylabel(f"b{j}")
        ax.set_title(f"b{j} against b{i}", fontsize=9)
    axes[0, 0].legend(fontsize=7)
    # Fig 4.1: training examples; Fig 4.3: PDM shapes, good and poor
    ax = axes[1, 0]
    picks = [int(np.flatnonzero((phase == "hold") & (labels == g))[0]) for g in GESTURES]
    picks += [int(k) for k in np.flatnonzero(phase == "transition")[[5, 40]]]
    for n, k in enumerate(picks):
        draw_shape(ax, shapes[k] + np.array([120.0 * n, 0.0]), lw=1.0)
    ax.set_title("Fig 4.1: training examples (flat, fist, point, transitions)", fontsize=8)
    ax = axes[1, 1]
    good = np.asarray(pdm.from_params(jnp.asarray(b[picks[0]], jnp.float32)))
    draw_shape(ax, good, color="tab:blue", lw=1.2)
    mean = np.asarray(pdm.mean)
    draw_shape(ax, mean + np.array([1.2 * np.ptp(mean[:, 0]), 0.0]), color="tab:red", lw=1.2)
    ax.set_title(f"Fig 4.3: a training shape (left) and the PDM mean (right, "
                 f"{ms['mean_shape_ratio']:.1f}x the p95 NN distance from any)", fontsize=8)
    ax = axes[1, 2]
    rng = np.random.default_rng(0)
    sd = np.asarray(pdm.sd)
    for n in range(4):
        bb = rng.uniform(-2, 2, sd.shape) * sd
        s = np.asarray(pdm.from_params(jnp.asarray(bb, jnp.float32)))
        draw_shape(ax, s + np.array([1.2 * np.ptp(mean[:, 0]) * n, 0.0]), color="tab:purple")
    ax.set_title("PDM shapes, b uniform in ±2 s.d. (Fig 4.3, right: poor)", fontsize=8)
    for ax in axes[1]:
        ax.set_aspect("equal")
        ax.invert_yaxis()
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("Fig 4.2: the three-gesture hand in PDM shape space (automatic landmarks)",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


HOLLOW = "three-gesture data form a hollow triangle in the first 3 PDM axes"
LOOP = "the transitions close the triangle's loop"
BENT = "the triangle is non-planar"
MEAN = "the PDM mean shape is invalid"


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's claims of Fig 4.2 from `triangle_measures` (`results["triangle"]`) and
    `mean_shape_measures` (`results["mean_shape"]`), with the thresholds of the module
    docstring. A --quick run has fewer frames, and fewer per gesture and transition, but
    every gesture and transition: the shape of the data is there to test, less precisely."""
    tri, ms = results["triangle"], results["mean_shape"]
    note = "; --quick: fewer frames" if quick else ""
    return [
        _claims.claim(HOLLOW, "hollow", tri["hollow_ratio"], held=tri["hollow_ratio"] > 0.5,
                      note="nearest shape to the triangle's centre / its inradius (0 filled, "
                           "1 on the edges); held above 0.5" + note),
        _claims.claim(LOOP, "edges are the transitions", tri["max_angular_gap_deg"],
                      held=tri["max_angular_gap_deg"] < 90.0,
                      note="largest angular gap of the shapes round the centre (deg); held "
                           "under 90" + note),
        _claims.claim(BENT, "bends through the third dimension", tri["bend_ratio"],
                      held=tri["bend_ratio"] > 2.0,
                      note="transitions' RMS distance from the vertices' plane / the holds' "
                           "spread along its normal; held above 2" + note),
        _claims.claim(MEAN, "invalid", ms["mean_shape_ratio"], held=ms["mean_shape_ratio"] > 1.0,
                      note="the mean's distance to the nearest training shape / the 95th "
                           "percentile of the training shapes' own; held above 1" + note),
    ]


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sz = sizes(args.quick)
    key = jax.random.key(args.seed)
    t0 = time.perf_counter()
    seq = data.three_gestures(key, sz["n_frames"], transition=sz["transition"], hold=sz["hold"])
    render_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    hs = data.hand_shape_set(seq, 100)
    extract_s = time.perf_counter() - t0
    counts = hs.silhouettes.counts()
    phase = [seq.phase[i] for i in hs.frame_index]
    pdm = models.PDM.fit(hs.shapes, VARIANCE)
    b = project(pdm, hs.shapes)
    ev = np.asarray(pdm.eigenvalues, np.float64)
    share = (ev / ev.sum())[:3]
    tri = triangle_measures(b[:, :3], hs.labels, phase)
    ms = mean_shape_measures(b, hs.frame_index)

    print(f"three-gesture hand: {sz['n_frames']} frames rendered in {render_s:.1f} s, "
          f"silhouettes + landmarks in {extract_s:.1f} s "
          f"({1000 * extract_s / sz['n_frames']:.1f} ms/frame); status {counts}")
    print(f"PDM ({VARIANCE:.0%} variance): {pdm.n_params} modes; b0, b1, b2 hold "
          f"{share[0]:.1%}, {share[1]:.1%}, {share[2]:.1%} of the variance")
    v = np.asarray(tri["vertices"])
    rows = [[g, *(f"{x:+.3f}" for x in v[i])] for i, g in enumerate(GESTURES)]
    print(_common.table(rows, ["vertex (held gesture)", "b0", "b1", "b2"]))
    rows = [
        ["hollow: nearest shape to the centre / inradius", f"{tri['hollow_ratio']:.2f}", "> 0.5"],
        ["loop: largest angular gap round the centre", f"{tri['max_angular_gap_deg']:.0f}°",
         "< 90°"],
        ["non-planar: transitions off the vertices' plane / hold spread",
         f"{tri['bend_ratio']:.1f}", "> 2"],
        ["mean shape: distance to nearest training shape / p95 NN",
         f"{ms['mean_shape_ratio']:.2f}", "> 1"],
    ]
    print(_common.table(rows, ["measure", "value", "held if"]))
    claim_list = _claims.report(claims({"triangle": tri, "mean_shape": ms}, args.quick))
    verdict = {c["claim"]: c["verdict"] == "held" for c in claim_list}
    held = {"hollow_triangle": verdict[HOLLOW] and verdict[LOOP],
            "non_planar": verdict[BENT], "mean_shape_invalid": verdict[MEAN]}
    if args.plot:
        plot(args.plot, hs.shapes, b, hs.labels, phase, pdm, tri, ms)
    _common.write_json(args.json, {
        "experiment": "fig4_2",
        "params": {**sz, "seed": args.seed, "quick": args.quick, "variance": VARIANCE,
                   "n_landmarks": 100, "size": [240, 320],
                   "data": "synthetic articulated 2D hand (jaxshape.data.three_gestures), "
                           "landmarks by jaxshape.image.extract_silhouettes (thesis: video)"},
        "status_counts": counts, "n_shapes": int(len(hs.shapes)), "n_modes": pdm.n_params,
        "variance_share_first3": share.tolist(),
        "render_s": render_s, "extract_s": extract_s,
        "extract_ms_per_frame": 1000 * extract_s / sz["n_frames"],
        "triangle": tri, "mean_shape": ms,
        "b_first3": b[:, :3].tolist(), "labels": list(hs.labels), "phase": phase,
        "claims": claim_list, "quick": args.quick,
        "outcome": "\n".join(_claims.line(c) for c in claim_list),
        "held": held,
        "thesis": "the data form a hollow, non-planar triangle in the first 3 PCA axes; the "
                  "PDM mean shape is itself invalid",
    })


if __name__ == "__main__":
    main()
