"""Fig 4.15 (Heap 1998, §4.4.2): constraint surfaces against the HPDM in 2D shape spaces, a
thick circle (10 and 15 patches) and a thick 'U' (15 patches).

Each space is a set of 2D points (`jaxshape.data.thick_circle`, `thick_u`: centre-line
radius 1, thickness T = 0.3, arms 1.5 long; 500 training points uniform in the band, 500
test points uniform in a box round it), used as one-landmark shapes `(E, 1, 2)` with no
alignment and the full (2D) global PCA. Both models use k-means patches with overlap 1.5.
The test points are constrained under each model (`model.project`) and scored with the
band's exact signed distance d (negative inside):

- `inside`: the fraction of constrained points with d <= 0.01 (in the band);
- `outside p90`: the 90th percentile of max(d, 0), how far outside the band the constrained
  points may still lie (the HPDM's hypercuboid of M = 2 is ±2 s.d. = ±0.58 T across a
  uniform band, a little wider than it, and its flat patches polygonise the circle, so it
  puts points slightly outside; an under-constrained model leaves them where they were);
- `spread`: the 10-90 percentile range of d over the constrained points (training points:
  about 0.8 T/2), which also grows with the polygonisation of the circle by flat patches;
- `thickness`: the local thickness of what the model allows: each point's signed offset
  across the band from the centre line (r - R on the circle and the U's bend, |x| - R on the
  arms; the U's end caps left out), the 10-90 percentile range of the offsets within bins
  along the centre line (10° of arc, or 0.25 of arm), the median over bins holding at least
  5 points (training points: about 0.8 T; a model collapsed onto lines: near 0);
- `beyond ends` (U only): the 99th percentile and the maximum of how far constrained points
  lie past the arms' ends `y = L + T/2`.

Patch dimensions. In 2D the constraint surface's cut-off (keep axes with eigenvalue at least
`c` of the largest) and the HPDM's local-variance rule (fewest axes holding 90%) are the same
test, `λ2/λ1 >= 0.1` against `λ2/λ1 > 0.11`: with both defaults the two models give the same
patches the same dimension, so the thesis's picture (a one-dimensional constraint surface
beside an HPDM that keeps the thickness at 10 patches) cannot arise. Here the 10-patch
circle's patches have λ2/λ1 mostly ≈ 0.11-0.2 and the 15-patch ones ≈ 0.2-0.3. We show the
figure with the constraint surface's cut-off ratio at 0.2 (the thesis gives none; chosen from
the sweep as the value at which the thesis's constraint-surface picture appears) and the HPDM
keeping 95% of each patch's variance, and print a sweep of the cut-off (the default 0.1
among them) and the HPDM at the thesis's 90%, so what each choice does is on the table; and
whether any cut-off of the sweep lets the constraint surface keep both thickness and ends.
HPDM constraint: nearest patch, hypercuboid limiter with M = 2 (eqs 4.3-4.4); beyond the
thesis, also the exact hyperellipsoid projection.

The thesis: the constraint surface makes the circle too thin at 10 patches, under-constrains
it at 15 and extends the U's ends; the HPDM keeps the thickness and the ends. Counted as held:
too thin = thickness under half the training points'; under-constrains = outside p90 over
T/2; extends the ends = 99th percentile past the ends over T/2; keeps the thickness =
thickness at least half the training points' and outside p90 at most T/2; keeps the ends =
99th percentile past the ends at most T/2.

`--quick`: 300 training and 300 test points, and the cut-off sweep cut to 0.1 (the default)
and 0.2 (the figure's).

Usage: python benchmarks/fig4_15.py [--quick] [--json PATH] [--plot PATH] [--seed S]
"""

from __future__ import annotations

import time

import _claims
import _common
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data, models

RADIUS, THICKNESS, ARM = 1.0, 0.3, 1.5
OVERLAP = 1.5
CS_CUTOFF = 0.2
HPDM_LOCAL_VARIANCE = 0.95
CUTOFF_SWEEP = (0.05, 0.1, 0.15, 0.2, 0.3)
CASES = (("circle", 10), ("circle", 15), ("U", 15))
TOL = 0.01


def band_distance(kind: str, points):
    if kind == "circle":
        return data.thick_circle_distance(points, RADIUS, THICKNESS)
    return data.thick_u_distance(points, RADIUS, THICKNESS, ARM)


def constrain_points(model, points):
    """Test points (n, 2) constrained under a model of one-landmark 'shapes'."""
    return jax.jit(jax.vmap(model.project))(points[:, None, :])[:, 0, :]


def local_thickness(kind: str, points) -> float:
    """Median over bins along the centre line of the 10-90 percentile range of the signed
    offset across the band (see the module docstring)."""
    p = np.asarray(points, np.float64)
    x, y = p[:, 0], p[:, 1]
    r = np.hypot(x, y)
    angle = np.degrees(np.arctan2(y, x)) % 360.0
    if kind == "circle":
        offset, bins = r - RADIUS, np.floor(angle / 10.0)
    else:
        bend = y < 0
        arm = (y >= 0) & (y <= ARM)
        offset = np.where(bend, r - RADIUS, np.abs(x) - RADIUS)
        bins = np.where(bend, np.floor(angle / 10.0),
                        1000 + np.sign(x) * (1 + np.floor(y / 0.25)))
        offset, bins = offset[bend | arm], bins[bend | arm]
    ranges = [np.subtract(*np.percentile(offset[bins == b], [90, 10]))
              for b in np.unique(bins) if np.sum(bins == b) >= 5]
    return float(np.median(ranges)) if ranges else float("nan")


def scores(kind: str, points) -> dict:
    d = np.asarray(band_distance(kind, points))
    p10, p90 = np.percentile(d, [10, 90])
    out = {"inside": float(np.mean(d <= TOL)), "spread": float(p90 - p10),
           "outside_p90": float(np.percentile(np.maximum(d, 0.0), 90)),
           "thickness": local_thickness(kind, points),
           "mean_outside": float(np.mean(np.maximum(d, 0.0)))}
    if kind == "U":
        past = np.maximum(np.asarray(points)[:, 1] - (ARM + THICKNESS / 2), 0.0)
        out["beyond_ends_p99"] = float(np.percentile(past, 99))
        out["beyond_ends_max"] = float(past.max())
        out["fraction_beyond_ends"] = float(np.mean(past > TOL))
    return out


def model_set(key, kind: str, train, k: int, cutoffs) -> dict:
    x = train[:, None, :]
    fitted = {}
    for c in cutoffs:
        fitted[f"constraint surface, cut-off {c}"] = models.ConstraintSurface.fit(
            key, x, k, OVERLAP, cutoff_ratio=c, align=False)
    hpdm = models.HPDM.fit(key, x, k, OVERLAP, variance=1.0, align=False,
                           local_variance=HPDM_LOCAL_VARIANCE)
    fitted[f"HPDM, local variance {HPDM_LOCAL_VARIANCE}"] = hpdm
    fitted[f"HPDM, local variance {HPDM_LOCAL_VARIANCE}, exact"] = hpdm.with_method("exact")
    fitted["HPDM, local variance 0.9 (thesis rule)"] = models.HPDM.fit(
        key, x, k, OVERLAP, variance=1.0, align=False, local_variance=0.9)
    return fitted


CS_MAIN = f"constraint surface, cut-off {CS_CUTOFF}"
HP_MAIN = f"HPDM, local variance {HPDM_LOCAL_VARIANCE}"


def keeps_thickness(r: dict, ref: float) -> bool:
    """Thickness at least half the training points' `ref`, and outside p90 at most T/2."""
    return r["thickness"] >= 0.5 * ref and r["outside_p90"] <= THICKNESS / 2


def findings(scores: dict) -> dict:
    """Whether each of the thesis's criteria (module docstring) is met, from `scores`
    (case -> points -> `scores(...)`, as `main` builds them)."""
    ref = {c: scores[c]["training points"]["thickness"] for c in scores}
    cs = {c: scores[c][CS_MAIN] for c in scores}
    hp = {c: scores[c][HP_MAIN] for c in scores}
    half_t = THICKNESS / 2
    held = {"cs_too_thin_10": bool(cs["circle-10"]["thickness"] < 0.5 * ref["circle-10"]),
            "cs_under_constrains_15": bool(cs["circle-15"]["outside_p90"] > half_t),
            "cs_extends_u_ends": bool(cs["U-15"]["beyond_ends_p99"] > half_t),
            "hpdm_keeps_thickness": all(keeps_thickness(hp[c], ref[c]) for c in scores),
            "hpdm_keeps_ends": bool(hp["U-15"]["beyond_ends_p99"] <= half_t)}
    return {"ref": ref, "cs": cs, "hp": hp, "held": held}


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's claims of Fig 4.15 from the constrained test points' scores
    (`results["scores"]`: case -> points -> `scores(...)`), for the constraint surface at
    cut-off CS_CUTOFF and the HPDM at local variance HPDM_LOCAL_VARIANCE, with the criteria of
    the module docstring. The --quick run's 300 training and test points (500 at full size)
    fill the same bands with the same patches: it tests them too."""
    f = findings(results["scores"])
    ref, cs, hp, held = f["ref"], f["cs"], f["hp"], f["held"]
    half_t = THICKNESS / 2
    size = "; --quick: 300 points" if quick else ""
    ratio = {c: hp[c]["thickness"] / ref[c] for c in hp}
    thinnest = min(ratio, key=ratio.get)
    widest = max(hp, key=lambda c: hp[c]["outside_p90"])
    return [
        _claims.claim(
            "constraint surface makes the circle too thin at 10 patches", "too thin",
            cs["circle-10"]["thickness"] / ref["circle-10"], held=held["cs_too_thin_10"],
            note=f"its thickness / the training points'; held under 0.5; cut-off {CS_CUTOFF}"
                 + size),
        _claims.claim(
            "constraint surface under-constrains the circle at 15 patches", "under-constrains",
            cs["circle-15"]["outside_p90"], held=held["cs_under_constrains_15"],
            note=f"90th percentile of the distance outside the band; held over T/2 = {half_t:g}"
                 + size),
        _claims.claim(
            "constraint surface extends the U's ends", "extends them",
            cs["U-15"]["beyond_ends_p99"], held=held["cs_extends_u_ends"],
            note=f"99th percentile of the distance past the arms' ends; held over T/2 = "
                 f"{half_t:g}" + size),
        _claims.claim(
            "HPDM keeps the thickness", "keeps it", ratio[thinnest],
            held=held["hpdm_keeps_thickness"],
            note=f"least thickness / the training points' over the three cases ({thinnest}); "
                 f"held if at least 0.5 in every case and the 90th percentile outside the band "
                 f"at most T/2 (largest {hp[widest]['outside_p90']:.3f}, {widest}); local "
                 f"variance {HPDM_LOCAL_VARIANCE}" + size),
        _claims.claim(
            "HPDM keeps the U's ends", "keeps them", hp["U-15"]["beyond_ends_p99"],
            held=held["hpdm_keeps_ends"],
            note=f"99th percentile of the distance past the arms' ends; held at most T/2 = "
                 f"{half_t:g}" + size),
    ]


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    n_train, n_test = (300, 300) if args.quick else (500, 500)
    cutoffs = (0.1, CS_CUTOFF) if args.quick else CUTOFF_SWEEP
    key = jax.random.key(args.seed)
    k_circle, k_u, k_fit = jax.random.split(key, 3)
    sets = {"circle": data.thick_circle(k_circle, n_train, n_test, RADIUS, THICKNESS),
            "U": data.thick_u(k_u, n_train, n_test, RADIUS, THICKNESS, ARM)}
    t_start = time.perf_counter()
    results, constrained, dims = {}, {}, {}
    for kind, k in CASES:
        case = f"{kind}-{k}"
        ps = sets[kind]
        results[case] = {"training points": scores(kind, ps.train),
                         "test points (unconstrained)": scores(kind, ps.test)}
        dims[case] = {}
        for name, model in model_set(k_fit, kind, ps.train, k, cutoffs).items():
            pts = constrain_points(model, ps.test)
            results[case][name] = scores(kind, pts)
            dims[case][name] = np.bincount(np.asarray(model.patches.dims), minlength=3)[1:].tolist()
            if name in (CS_MAIN, HP_MAIN):
                constrained[(case, name)] = np.asarray(pts)
    run_s = time.perf_counter() - t_start

    for case, res in results.items():
        u = case.startswith("U")
        header = ["points", "1D/2D patches", "inside", "outside p90", "spread of d",
                  "thickness"]
        header += ["beyond ends p99", "beyond ends max"] if u else []
        rows = []
        for name, r in res.items():
            row = [name, "/".join(map(str, dims[case].get(name, ["-"]))), f"{r['inside']:.3f}",
                   f"{r['outside_p90']:.3f}", f"{r['spread']:.3f}", f"{r['thickness']:.3f}"]
            row += [f"{r['beyond_ends_p99']:.3f}", f"{r['beyond_ends_max']:.3f}"] if u else []
            rows.append(row)
        print(f"{case} ({'U' if u else 'circle'}, T={THICKNESS}): constrained test points")
        print(_common.table(rows, header))
    print(f"run time {run_s:.1f} s")

    f = findings(results)
    cs_any = {c: bool(all(keeps_thickness(results[case][f"constraint surface, cut-off {c}"],
                                          f["ref"][case]) for case in results)
                      and results["U-15"][f"constraint surface, cut-off {c}"]["beyond_ends_p99"]
                      <= THICKNESS / 2) for c in cutoffs}
    no_cutoff_works = not any(cs_any.values())
    d10 = results["circle-10"]
    default = "constraint surface, cut-off 0.1"
    print(f"at the default cut-off 0.1 the 10-patch constraint surface keeps "
          f"{dims['circle-10'][default][1]} of 10 patches 2D (thickness "
          f"{d10[default]['thickness']:.3f}, outside p90 {d10[default]['outside_p90']:.2f}); no "
          f"cut-off in {list(cutoffs)} keeps both thickness and ends: "
          f"{'true' if no_cutoff_works else 'false'}")
    claim_list = _claims.report(claims({"scores": results}, args.quick))

    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from jaxshape.viz import save_figure

        fig, axes = plt.subplots(3, 4, figsize=(11, 8.4))
        grid = np.linspace(-2.5, 2.5, 301)
        gx, gy = np.meshgrid(grid, grid)
        gp = jnp.stack([jnp.asarray(gx), jnp.asarray(gy)], axis=-1).astype(jnp.float32)
        titles = ("training data", "test data", f"constraint surface (cut-off {CS_CUTOFF})",
                  f"HPDM (local variance {HPDM_LOCAL_VARIANCE})")
        for row, (kind, k) in enumerate(CASES):
            case = f"{kind}-{k}"
            ps = sets[kind]
            band = np.asarray(band_distance(kind, gp))
            panels = (np.asarray(ps.train), np.asarray(ps.test), constrained[(case, CS_MAIN)],
                      constrained[(case, HP_MAIN)])
            for col, pts in enumerate(panels):
                ax = axes[row, col]
                ax.contour(gx, gy, band, levels=[0.0], colors="0.6", linewidths=0.8)
                ax.scatter(pts[:, 0], pts[:, 1], s=2, color="k" if col < 2 else "tab:blue")
                ax.set_aspect("equal")
                ax.set_xlim(-2.2, 2.2)
                ax.set_ylim(-2.0, 2.5)
                ax.set_xticks([])
                ax.set_yticks([])
                if row == 0:
                    ax.set_title(titles[col], fontsize=9)
                if col == 0:
                    ax.set_ylabel(f"{kind}, {k} patches", fontsize=9)
        fig.suptitle("Fig 4.15: constraint surfaces vs the HPDM (grey: the band's edge)",
                     fontsize=10)
        fig.tight_layout()
        save_figure(fig, args.plot)

    _common.write_json(args.json, {
        "experiment": "fig4_15",
        "params": {"n_train": n_train, "n_test": n_test, "radius": RADIUS,
                   "thickness": THICKNESS, "arm_length": ARM, "overlap": OVERLAP,
                   "constraint_surface_cutoff_ratio": CS_CUTOFF, "cutoff_sweep": list(cutoffs),
                   "hpdm_local_variance": HPDM_LOCAL_VARIANCE, "hpdm_radius": 2.0,
                   "hpdm_method": "nearest", "inside_tolerance": TOL, "seed": args.seed,
                   "quick": args.quick, "cases": [f"{kind}-{k}" for kind, k in CASES]},
        "scores": results,
        "patch_dims_1d_2d": dims,
        "run_s": run_s,
        "claims": claim_list, "quick": args.quick,
        "outcome": "\n".join(_claims.line(c) for c in claim_list),
        "held": {**f["held"], "no_cutoff_gives_cs_thickness_and_ends": no_cutoff_works},
        "cs_keeps_thickness_and_ends_by_cutoff": {str(c): v for c, v in cs_any.items()},
        "thesis": "constraint surface too thin at 10 patches, under-constrains at 15, extends "
                  "the U's ends; HPDM keeps the thickness and the ends",
    })


if __name__ == "__main__":
    main()
