"""Fig 4.14 (Heap 1998, §4.4.1): the lamp HPDM's accuracy against the training-set size E
(k = 20 patches, overlap O = 1.5).

Data and measures as `fig4_12.py`: the synthetic 49-landmark lamp (`jaxshape.data.lamp49`;
the thesis's outline is not given, ours is), noise-free; global PCA of 99.9% (the lamp's 6
non-null modes); accuracy error D̂ (eqs 4.8-4.9) on 500 fresh valid shapes. For each
training set the E shapes are the first E of one draw of 500 (nested sets, so the curve is
a learning curve); several draws give mean ± s.d.

The thesis: accuracy improves with E, levels out near E = 100 and is below 1% by E = 200
("levels out": here, the gain from E = 100 to the largest E is under a quarter of the gain
from the smallest E to 100).

Beyond the thesis: the specificity error (eq 4.10, 10,000 random points, 5,000 valid
shapes as ground truth) against E: the thesis says sparse data make the HPDM *too*
specific, excluding valid shapes; and the run time.

Usage: python benchmarks/fig4_14.py [--quick] [--json PATH] [--plot PATH] [--seed S]
"""

from __future__ import annotations

import time

import _claims
import _common
import jax
import numpy as np
from fig4_12 import GLOBAL_VARIANCE, evaluate, paired, ratio_interval, reference_sets, sizes

from jaxshape import data, models

ES = (25, 50, 100, 150, 200, 300, 500)
K = 20
OVERLAP = 1.5


def findings(results: dict) -> dict:
    """The numbers the thesis's claims of Fig 4.14 are about, from the accuracy errors
    `(sets, len(es))` (percent) at training-set sizes `es`, and whether each criterion
    (module docstring) is met."""
    es = np.asarray(results["es"])
    acc_m = np.asarray(results["accuracy"], np.float64).mean(0)
    j100 = int(np.argmin(np.abs(es - 100)))
    gain_to_100 = float(acc_m[0] - acc_m[j100])
    gain_past_100 = float(acc_m[j100] - acc_m[-1])
    big = es >= 200
    held = {"improves_with_E": bool(acc_m[-1] < acc_m[0]),
            "levels_near_100": bool(gain_to_100 > 0 and gain_past_100 < 0.25 * gain_to_100),
            "under_1_percent_from_200": bool(big.any() and np.all(acc_m[big] < 1.0))}
    return {"j100": j100, "gain_to_100": gain_to_100, "gain_past_100": gain_past_100,
            "n_drops": int(np.sum(np.diff(acc_m) < 0)), "held": held}


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's claims of Fig 4.14 from the accuracy errors `(sets, len(es))` (percent) at
    the training-set sizes `es`; intervals are over the nested training sets. A --quick run
    (E = 25, 100, 300 and one set) tests none of them."""
    es = list(results["es"])
    acc = np.asarray(results["accuracy"], np.float64)
    f = findings(results)
    j100, n_sets = f["j100"], acc.shape[0]
    sets = f"mean over {n_sets} nested training set(s)"
    d, iv = paired(acc[:, -1], acc[:, 0])
    out = [_claims.claim(
        "HPDM accuracy improves with the number of training examples E", "improves", d,
        held=f["held"]["improves_with_E"], interval=iv, tested=not quick,
        note=f"accuracy error (percent) at E = {es[-1]} less that at E = {es[0]}; {sets}")]
    share, iv = ratio_interval(acc[:, j100] - acc[:, -1], acc[:, 0] - acc[:, j100])
    out.append(_claims.claim(
        "HPDM accuracy levels out near E = 100", "levels out near 100", share,
        held=f["held"]["levels_near_100"], interval=iv, tested=not quick,
        note=f"the fall from E = {es[j100]} to {es[-1]} as a share of the fall from "
             f"E = {es[0]} to {es[j100]}; held under 0.25; {sets}"))
    big = [j for j, e in enumerate(es) if e >= 200]
    j = max(big, key=lambda j: acc[:, j].mean()) if big else None
    worst = float(acc[:, j].mean()) if j is not None else float("nan")
    iv = None
    if j is not None and n_sets > 1:
        iv = _claims.mean_interval(acc[:, j])[1:]
    out.append(_claims.claim(
        "HPDM accuracy error below 1% by E = 200", "< 1%", worst,
        held=f["held"]["under_1_percent_from_200"], interval=iv, tested=not quick,
        note=f"percent, the largest for E >= 200 (at E = {es[j] if j is not None else '-'}); "
             f"{sets}"))
    return out


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sz = sizes(args.quick)
    es = (25, 100, 300) if args.quick else ES
    n_sets = 1 if args.quick else 5
    key = jax.random.key(args.seed)
    k_ref, k_spec, k_sets = jax.random.split(key, 3)
    test, truth = reference_sets(k_ref, sz["n_test"], sz["n_truth"])
    acc = np.zeros((n_sets, len(es)))
    spec = np.zeros_like(acc)
    t_start = time.perf_counter()
    for s, k_set in enumerate(jax.random.split(k_sets, n_sets)):
        k_train, k_fit = jax.random.split(k_set)
        pool = data.lamp49(k_train, max(es)).shapes
        # one space for every E of this draw: the linear PDM of the largest set (the global
        # PCA of each HPDM is its own training set's, as the thesis builds it)
        space = models.PDM.fit(pool, GLOBAL_VARIANCE)
        for j, e in enumerate(es):
            hpdm = models.HPDM.fit(k_fit, pool[:e], K, OVERLAP, variance=GLOBAL_VARIANCE)
            acc[s, j], spec[s, j] = evaluate(k_spec, hpdm, test, truth, space, sz["n_samples"])
    run_s = time.perf_counter() - t_start

    acc_m, acc_sd = acc.mean(0), acc.std(0)
    spec_m, spec_sd = spec.mean(0), spec.std(0)
    pm = n_sets > 1

    def cell(v, d):
        return f"{v:.3f}±{d:.3f}" if pm else f"{v:.3f}"

    print(f"lamp49 HPDM, k={K}, O={OVERLAP}, mean{' ± s.d.' if pm else ''} over {n_sets} "
          f"nested training set(s)")
    rows = [[e, cell(acc_m[j], acc_sd[j]), cell(spec_m[j], spec_sd[j])] for j, e in enumerate(es)]
    print(_common.table(rows, ["E", "accuracy error D̂ %", "specificity error"]))
    print(f"run time {run_s:.0f} s")

    f = findings({"es": es, "accuracy": acc})
    print(f"accuracy error falls at {f['n_drops']} of {len(es) - 1} steps of E; specificity "
          f"error {spec_m[0]:.1f} at E={es[0]}, {spec_m[-1]:.1f} at E={es[-1]}")
    claim_list = _claims.report(claims({"es": es, "accuracy": acc}, args.quick))

    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from jaxshape.viz import save_figure

        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
        axes[0].errorbar(es, acc_m, yerr=acc_sd, marker="o", ms=3, capsize=2)
        axes[0].axhline(1.0, color="grey", ls=":", lw=1)
        axes[0].set_ylabel("accuracy error D̂ (%)")
        axes[0].set_title("Fig 4.14: accuracy", fontsize=9)
        axes[1].errorbar(es, spec_m, yerr=spec_sd, marker="o", ms=3, capsize=2, color="tab:red")
        axes[1].set_ylabel("specificity error")
        axes[1].set_title("beyond the thesis: specificity", fontsize=9)
        for ax in axes:
            ax.set_xlabel("number of training examples E")
            ax.grid(alpha=0.3)
        fig.suptitle(f"lamp HPDM, k={K}, O={OVERLAP}", fontsize=10)
        fig.tight_layout()
        save_figure(fig, args.plot)

    _common.write_json(args.json, {
        "experiment": "fig4_14",
        "params": {"n_test": sz["n_test"], "n_truth": sz["n_truth"],
                   "n_samples": sz["n_samples"], "n_sets": n_sets, "es": list(es), "k": K,
                   "overlap": OVERLAP, "seed": args.seed, "quick": args.quick,
                   "global_variance": GLOBAL_VARIANCE, "local_variance": 0.9, "radius": 2.0,
                   "method": "nearest", "nested_training_sets": True,
                   "data": "synthetic lamp49 (thesis: synthetic lamp, outline not given)"},
        "accuracy_percent": {"mean": acc_m.tolist(), "sd": acc_sd.tolist(), "all": acc.tolist()},
        "specificity": {"mean": spec_m.tolist(), "sd": spec_sd.tolist(), "all": spec.tolist()},
        "accuracy_gain_to_100": f["gain_to_100"], "accuracy_gain_past_100": f["gain_past_100"],
        "run_s": run_s,
        "claims": claim_list, "quick": args.quick,
        "outcome": "\n".join(_claims.line(c) for c in claim_list),
        "held": f["held"],
        "thesis": "accuracy improves with E, levels out near E=100, below 1% by E=200",
    })


if __name__ == "__main__":
    main()
