"""Fig 4.12 (Heap 1998, §4.4.1): lamp HPDM accuracy and specificity against the number of
patches k, one curve per degree of overlap O.

The synthetic 49-landmark anglepoise lamp (`jaxshape.data.lamp49`: three pivot angles drawn
uniformly; the thesis's lamp outline is not given, ours is), 500 noise-free training shapes.
The global PCA keeps 99.9% of the variance, which is its 6 non-null modes: the thesis notes
that the lamp's linear PDM space "is only 6 dimensional" and covers the whole valid region
(with the default 90% it would keep 3 modes and truncation alone would cost ~3% accuracy).
Accuracy error D̂ (eqs 4.8-4.9) is measured on 500 fresh valid shapes; specificity error
(eq 4.10, 90th percentile) with 10,000 uniform random points of the global PCA space
(±3 s.d. box) against 5,000 fresh valid shapes as ground truth, all in one shared global
PCA space (the linear PDM of the same training set). Patches: k-means, local variance 90%,
Mahalanobis radius M = 2, nearest-patch hypercuboid constraint (eqs 4.3-4.4). Several
training sets (seeds) give mean ± s.d.; the test and ground-truth sets are shared.

The thesis: accuracy error falls to a minimum near 30 patches, then rises; specificity
error falls with k with little gain past 30; more overlap means more accuracy and less
specificity, and O = 1.5 is the best trade-off ("the improvement in accuracy above this
value is small, but lowering it would hamper specificity" -- read here as: 1.5 is the knee,
buying more accuracy than larger overlaps add, for less specificity than they cost).
"Little gain past 30": the specificity gain from k=30 to the largest k is under a quarter of
the gain from the smallest k to 30.

Beyond the thesis: the specificity floor (the same measure for fresh valid shapes, i.e. a
perfect model, limited by the finite ground truth) and the run time.

Usage: python benchmarks/fig4_12.py [--quick] [--json PATH] [--plot PATH] [--seed S]
"""

from __future__ import annotations

import time

import _claims
import _common
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data, eval, models

GLOBAL_VARIANCE = 0.999  # keeps the lamp's 6 non-null modes (see the module docstring)
KS = (5, 10, 15, 20, 30, 40, 50, 60, 80)
OVERLAPS = (1.0, 1.5, 2.0, 3.0)


def sizes(quick: bool) -> dict:
    """The experiment's sizes: full (the thesis's) or quick."""
    if quick:
        return {"n_train": 300, "n_test": 200, "n_truth": 1500, "n_samples": 2048, "n_sets": 1}
    return {"n_train": 500, "n_test": 500, "n_truth": 5000, "n_samples": 10_000, "n_sets": 3}


def reference_sets(key, n_test: int, n_truth: int):
    """Fresh valid lamp shapes: `(test, truth)` for accuracy and specificity."""
    k_test, k_truth = jax.random.split(key)
    return (data.sample_valid_lamp49(k_test, n_test),
            data.sample_valid_lamp49(k_truth, n_truth))


def specificity_floor(key, space, truth, n: int = 2000) -> float:
    """The specificity error of a perfect model: fresh valid shapes, measured against the
    ground truth exactly as eq 4.10 measures constrained random points."""
    from jaxshape.geometry import align_shapes

    align = jax.jit(align_shapes, static_argnums=3)
    shapes = data.sample_valid_lamp49(key, n)
    aligned, _ = align(shapes, space.mean, space.alignment_weights, True)
    t_aligned, _ = align(truth, space.mean, space.alignment_weights, True)
    b = jax.vmap(space.to_params)(aligned)
    c = jax.vmap(space.to_params)(t_aligned)
    dist, _ = eval.nearest_neighbours(b, c)
    return float(jnp.percentile(dist, 90.0))


def evaluate(key, model, test, truth, space, n_samples: int) -> tuple[float, float]:
    """`(accuracy error D̂ %, specificity error)` of one model."""
    acc = float(eval.accuracy(model, test).percent)
    spec = float(eval.specificity(key, model, truth, space=space, n_samples=n_samples).error)
    return acc, spec


def ratio_interval(num, den, n_boot: int = 2000, seed: int = 0):
    """The ratio of the means of paired per-set values `num / den` and its 95% percentile
    bootstrap interval over the sets (None with fewer than two sets)."""
    num, den = np.asarray(num, np.float64), np.asarray(den, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):   # a zero mean gives inf or NaN
        ratio = float(num.mean() / den.mean())
        if num.size < 2:
            return ratio, None
        pick = np.random.default_rng(seed).integers(0, num.size, (n_boot, num.size))
        boots = num[pick].mean(axis=1) / den[pick].mean(axis=1)
    return ratio, (float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975)))


def paired(a, b):
    """The mean of `a - b` over sets and its 95% interval (None with fewer than two sets)."""
    m, lo, hi = _claims.paired_interval(a, b)
    return m, ((lo, hi) if np.size(a) > 1 else None)


def tradeoff(acc, spec, ks, overlaps) -> dict:
    """What the thesis says of Fig 4.12, in numbers, from the accuracy and specificity errors
    `(sets, overlaps, ks)`: the accuracy minimum per overlap, the specificity gain up to and
    past 30 patches (O = 1.5), and the overlap trade-off averaged over k >= 20."""
    acc_m, spec_m = np.asarray(acc).mean(0), np.asarray(spec).mean(0)
    k_arr = np.asarray(ks)
    minima = {}
    for i, o in enumerate(overlaps):
        j = int(np.argmin(acc_m[i]))
        minima[o] = {"k_min": int(k_arr[j]), "acc_min": float(acc_m[i, j]),
                     "acc_at_max_k": float(acc_m[i, -1]), "acc_at_min_k": float(acc_m[i, 0]),
                     "rises_after": bool(j < len(ks) - 1 and acc_m[i, -1] > acc_m[i, j])}
    # specificity: gain past 30 patches against the gain up to 30 (at O = 1.5)
    i15 = list(overlaps).index(1.5)
    j30 = int(np.argmin(np.abs(k_arr - 30)))
    s15 = spec_m[i15]
    gain_to_30 = float(s15[0] - s15[j30])
    gain_past_30 = float(s15[j30] - s15[-1])
    # overlap trade-off, averaged over k >= 20: O = 1.5 is the knee if going from the smallest
    # overlap to 1.5 buys more accuracy than going on from 1.5 to the largest, while it costs
    # less specificity than going on does
    big = k_arr >= 20
    acc_o, spec_o = acc_m[:, big].mean(1), spec_m[:, big].mean(1)
    out = {
        "minima": minima, "i15": i15, "j30": j30, "big": big,
        "gain_to_30": gain_to_30, "gain_past_30": gain_past_30,
        "acc_o": acc_o, "spec_o": spec_o,
        "acc_gain_to_15": float(acc_o[0] - acc_o[i15]),
        "acc_gain_past_15": float(acc_o[i15] - acc_o[-1]),
        "spec_cost_to_15": float(spec_o[i15] - spec_o[0]),
        "spec_cost_past_15": float(spec_o[-1] - spec_o[i15]),
    }
    out["accuracy_minimum_then_rise"] = all(15 <= m["k_min"] <= 50 and m["rises_after"]
                                            for m in minima.values())
    out["specificity_falls"] = gain_to_30 > 0
    out["little_gain_past_30"] = bool(gain_to_30 > 0 and gain_past_30 < 0.25 * gain_to_30)
    out["more_overlap_more_accurate"] = bool(acc_o[-1] < acc_o[0])
    out["more_overlap_less_specific"] = bool(spec_o[-1] > spec_o[0])
    out["overlap_1_5_knee"] = bool(out["acc_gain_to_15"] > out["acc_gain_past_15"]
                                   and out["spec_cost_to_15"] < out["spec_cost_past_15"])
    return out


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's claims of Fig 4.12 from the errors `(sets, overlaps, ks)` (`accuracy`,
    percent; `specificity`) at `ks` and `overlaps`, with the criteria of `tradeoff` and the
    module docstring; intervals are over training sets. A --quick run (two k, one training
    set) tests none of them."""
    ks, overlaps = list(results["ks"]), list(results["overlaps"])
    acc = np.asarray(results["accuracy"], np.float64)
    spec = np.asarray(results["specificity"], np.float64)
    t = tradeoff(acc, spec, ks, overlaps)
    i15, j30, big = t["i15"], t["j30"], t["big"]
    sets = f"mean over {acc.shape[0]} training set(s)"
    m15 = t["minima"][1.5]
    at = ", ".join(f"O={o}: k={m['k_min']}" for o, m in t["minima"].items())
    out = [_claims.claim(
        "HPDM accuracy error falls to a minimum near 30 patches, then rises", "k ≈ 30",
        m15["k_min"], held=t["accuracy_minimum_then_rise"], tested=not quick,
        note=f"k at the minimum for O = 1.5; held if for every overlap the minimum is at "
             f"k = 15-50 and the error at k = {ks[-1]} is above it ({at})")]
    gain, iv = paired(spec[:, i15, 0], spec[:, i15, j30])
    out.append(_claims.claim(
        "HPDM specificity error falls with the number of patches", "falls", gain,
        held=t["specificity_falls"], interval=iv, tested=not quick,
        note=f"O = 1.5, fall from k = {ks[0]} to k = {ks[j30]}; {sets}"))
    share, iv = ratio_interval(spec[:, i15, j30] - spec[:, i15, -1],
                               spec[:, i15, 0] - spec[:, i15, j30])
    if j30 == len(ks) - 1:   # no k past 30
        share, iv = float("nan"), None
    out.append(_claims.claim(
        "little gain in HPDM specificity past 30 patches", "little past 30", share,
        held=t["little_gain_past_30"], interval=iv, tested=not quick,
        note=f"O = 1.5, the fall from k = {ks[j30]} to {ks[-1]} as a share of the fall from "
             f"k = {ks[0]} to {ks[j30]}; held under 0.25; {sets}"))
    acc_o, spec_o = acc[:, :, big].mean(2), spec[:, :, big].mean(2)   # (sets, overlaps)
    o_lo, o_hi = overlaps[0], overlaps[-1]
    gain, iv = paired(acc_o[:, 0], acc_o[:, -1])
    out.append(_claims.claim(
        "more overlap gives a more accurate HPDM", "more accurate", gain,
        held=t["more_overlap_more_accurate"], interval=iv, tested=not quick,
        note=f"accuracy error (percent) at O = {o_lo} less that at O = {o_hi}, means over "
             f"k >= 20; {sets}"))
    cost, iv = paired(spec_o[:, -1], spec_o[:, 0])
    out.append(_claims.claim(
        "more overlap gives a less specific HPDM", "less specific", cost,
        held=t["more_overlap_less_specific"], interval=iv, tested=not quick,
        note=f"specificity error at O = {o_hi} less that at O = {o_lo}, means over k >= 20; "
             f"{sets}"))
    # the knee: (to 1.5) - (past 1.5) accuracy gain, (past 1.5) - (to 1.5) specificity cost
    knee_acc = (acc_o[:, 0] - acc_o[:, i15]) - (acc_o[:, i15] - acc_o[:, -1])
    knee_spec = (spec_o[:, -1] - spec_o[:, i15]) - (spec_o[:, i15] - spec_o[:, 0])
    out.append(_claims.claim(
        "overlap 1.5 is the best trade-off: it buys more accuracy than larger overlaps add",
        "O = 1.5", float(knee_acc.mean()), held=t["acc_gain_to_15"] > t["acc_gain_past_15"],
        interval=paired(knee_acc, np.zeros_like(knee_acc))[1], tested=not quick,
        note=f"accuracy gain (percent) from O = {o_lo} to 1.5 less the gain from 1.5 to "
             f"{o_hi}, means over k >= 20; held above 0; {sets}"))
    out.append(_claims.claim(
        "overlap 1.5 is the best trade-off: it costs less specificity than larger overlaps "
        "do", "O = 1.5", float(knee_spec.mean()),
        held=t["spec_cost_to_15"] < t["spec_cost_past_15"],
        interval=paired(knee_spec, np.zeros_like(knee_spec))[1], tested=not quick,
        note=f"specificity cost from 1.5 to O = {o_hi} less the cost from {o_lo} to 1.5, "
             f"means over k >= 20; held above 0; {sets}"))
    return out


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sz = sizes(args.quick)
    ks = (20, 30) if args.quick else KS
    overlaps = (1.0, 1.5, 3.0) if args.quick else OVERLAPS
    key = jax.random.key(args.seed)
    k_ref, k_spec, k_floor, k_sets = jax.random.split(key, 4)
    test, truth = reference_sets(k_ref, sz["n_test"], sz["n_truth"])
    acc = np.zeros((sz["n_sets"], len(overlaps), len(ks)))
    spec = np.zeros_like(acc)
    dims = {}
    t_start = time.perf_counter()
    floors, n_modes = [], []
    for s, k_set in enumerate(jax.random.split(k_sets, sz["n_sets"])):
        k_train, k_fit = jax.random.split(k_set)
        train = data.lamp49(k_train, sz["n_train"]).shapes
        space = models.PDM.fit(train, GLOBAL_VARIANCE)
        n_modes.append(space.n_params)
        floors.append(specificity_floor(k_floor, space, truth))
        for j, k in enumerate(ks):
            for i, o in enumerate(overlaps):
                # the same key for every overlap: one k-means clustering, only the local
                # PCAs' neighbourhoods change with O
                hpdm = models.HPDM.fit(k_fit, train, k, o, variance=GLOBAL_VARIANCE)
                acc[s, i, j], spec[s, i, j] = evaluate(k_spec, hpdm, test, truth, space,
                                                       sz["n_samples"])
                if s == 0:
                    dims[f"k={k},O={o}"] = np.bincount(np.asarray(hpdm.patches.dims),
                                                       minlength=space.n_params + 1).tolist()
    run_s = time.perf_counter() - t_start

    acc_m, acc_sd = acc.mean(0), acc.std(0)
    spec_m, spec_sd = spec.mean(0), spec.std(0)
    pm = "±" if sz["n_sets"] > 1 else ""

    def cell(m, sd):
        return f"{m:.3f}{pm}{sd:.3f}" if pm else f"{m:.3f}"

    print(f"lamp49 HPDM, {sz['n_train']} training shapes, global PCA {n_modes[0]} modes, "
          f"mean{' ± s.d.' if pm else ''} over {sz['n_sets']} training set(s)")
    print("accuracy error D̂ (%)")
    print(_common.table([[f"O={o}"] + [cell(acc_m[i, j], acc_sd[i, j]) for j in range(len(ks))]
                         for i, o in enumerate(overlaps)], ["overlap"] + [f"k={k}" for k in ks]))
    print("specificity error (90th percentile, global PCA units)")
    print(_common.table([[f"O={o}"] + [cell(spec_m[i, j], spec_sd[i, j])
                                       for j in range(len(ks))]
                         for i, o in enumerate(overlaps)], ["overlap"] + [f"k={k}" for k in ks]))
    floor = float(np.mean(floors))
    print(f"specificity floor (fresh valid shapes vs the same ground truth): {floor:.3f}; "
          f"run time {run_s:.0f} s")

    t = tradeoff(acc, spec, ks, overlaps)
    minima = t["minima"]
    rows = [[f"O={o}", m["k_min"], f"{m['acc_min']:.3f}", f"{m['acc_at_min_k']:.3f}",
             f"{m['acc_at_max_k']:.3f}"] for o, m in minima.items()]
    print(_common.table(rows, ["overlap", "k at accuracy minimum", "min D̂ %",
                               f"D̂ % at k={ks[0]}", f"D̂ % at k={ks[-1]}"]))
    rows = [[f"O={o}", f"{t['acc_o'][i]:.3f}", f"{t['spec_o'][i]:.3f}"]
            for i, o in enumerate(overlaps)]
    print("overlap trade-off, means over k >= 20")
    print(_common.table(rows, ["overlap", "mean D̂ %", "mean specificity"]))
    print(f"O={overlaps[0]} -> 1.5: accuracy gain {t['acc_gain_to_15']:+.3f} %, specificity "
          f"cost {t['spec_cost_to_15']:+.3f}; 1.5 -> O={overlaps[-1]}: accuracy gain "
          f"{t['acc_gain_past_15']:+.3f} %, specificity cost {t['spec_cost_past_15']:+.3f}")
    claim_list = _claims.report(claims(
        {"ks": ks, "overlaps": overlaps, "accuracy": acc, "specificity": spec}, args.quick))

    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from jaxshape.viz import save_figure

        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
        for i, o in enumerate(overlaps):
            axes[0].errorbar(ks, acc_m[i], yerr=acc_sd[i], marker="o", ms=3, capsize=2,
                             label=f"O = {o}")
            axes[1].errorbar(ks, spec_m[i], yerr=spec_sd[i], marker="o", ms=3, capsize=2,
                             label=f"O = {o}")
        axes[1].axhline(floor, color="grey", ls=":", lw=1, label="floor (valid shapes)")
        axes[0].set_ylabel("accuracy error D̂ (%)")
        axes[1].set_ylabel("specificity error")
        for ax in axes:
            ax.set_xlabel("number of patches k")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle("Fig 4.12: lamp HPDM, accuracy (left) and specificity (right)", fontsize=10)
        fig.tight_layout()
        save_figure(fig, args.plot)

    _common.write_json(args.json, {
        "experiment": "fig4_12",
        "params": {**sz, "ks": list(ks), "overlaps": list(overlaps), "seed": args.seed,
                   "quick": args.quick, "global_variance": GLOBAL_VARIANCE,
                   "global_modes": n_modes, "local_variance": 0.9, "radius": 2.0,
                   "method": "nearest", "patch_learner": "kmeans", "specificity_extent_sd": 3.0,
                   "data": "synthetic lamp49 (thesis: synthetic lamp, outline not given)"},
        "accuracy_percent": {"mean": acc_m.tolist(), "sd": acc_sd.tolist(), "all": acc.tolist()},
        "specificity": {"mean": spec_m.tolist(), "sd": spec_sd.tolist(), "all": spec.tolist()},
        "specificity_floor": floor, "specificity_floor_per_set": floors,
        "accuracy_minimum": {str(o): m for o, m in minima.items()},
        "specificity_gain_to_30": t["gain_to_30"],
        "specificity_gain_past_30": t["gain_past_30"],
        "overlap_tradeoff": {"mean_accuracy_k_ge_20": t["acc_o"].tolist(),
                             "mean_specificity_k_ge_20": t["spec_o"].tolist(),
                             "accuracy_gain_to_1_5": t["acc_gain_to_15"],
                             "accuracy_gain_past_1_5": t["acc_gain_past_15"],
                             "specificity_cost_to_1_5": t["spec_cost_to_15"],
                             "specificity_cost_past_1_5": t["spec_cost_past_15"]},
        "patch_dims_histogram_first_set": dims,
        "run_s": run_s,
        "claims": claim_list, "quick": args.quick,
        "outcome": "\n".join(_claims.line(c) for c in claim_list),
        "held": {k: bool(t[k]) for k in ("accuracy_minimum_then_rise", "specificity_falls",
                                         "little_gain_past_30", "more_overlap_more_accurate",
                                         "more_overlap_less_specific", "overlap_1_5_knee")},
        "thesis": "accuracy error falls to a minimum near 30 patches then rises; specificity "
                  "error falls with k, little gain past 30; O = 1.5 the best trade-off",
    })


if __name__ == "__main__":
    main()
