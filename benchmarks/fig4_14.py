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

import _common
import jax
import numpy as np
from fig4_12 import GLOBAL_VARIANCE, evaluate, reference_sets, sizes

from jaxshape import data, models

ES = (25, 50, 100, 150, 200, 300, 500)
K = 20
OVERLAP = 1.5


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sz = sizes(args.quick)
    es = (25, 100, 200) if args.quick else ES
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

    e_arr = np.asarray(es)
    j100 = int(np.argmin(np.abs(e_arr - 100)))
    gain_to_100 = float(acc_m[0] - acc_m[j100])
    gain_past_100 = float(acc_m[j100] - acc_m[-1])
    improves = bool(acc_m[-1] < acc_m[0])
    n_drops = int(np.sum(np.diff(acc_m) < 0))
    levels = bool(gain_to_100 > 0 and gain_past_100 < 0.25 * gain_to_100)
    big = e_arr >= 200
    under_1 = bool(big.any() and np.all(acc_m[big] < 1.0))
    outcome = (
        f"outcome: accuracy error {acc_m[0]:.2f}% at E={es[0]} -> {acc_m[j100]:.2f}% at "
        f"E={es[j100]} -> {acc_m[-1]:.2f}% at E={es[-1]} (falls at {n_drops} of {len(es) - 1} "
        f"steps): improves with E {'held' if improves else 'did not hold'}; levels out near "
        f"E=100 {'held' if levels else 'did not hold'} (gain past 100 is "
        f"{100 * gain_past_100 / gain_to_100 if gain_to_100 else float('nan'):.0f}% of the gain "
        f"up to 100); below 1% for E >= 200 {'held' if under_1 else 'did not hold'} (max "
        f"{float(acc_m[big].max()) if big.any() else float('nan'):.2f}%); specificity error "
        f"{spec_m[0]:.1f} at E={es[0]}, {spec_m[-1]:.1f} at E={es[-1]}")
    print(outcome)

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
        "accuracy_gain_to_100": gain_to_100, "accuracy_gain_past_100": gain_past_100,
        "run_s": run_s,
        "outcome": outcome,
        "held": {"improves_with_E": improves, "levels_near_100": levels,
                 "under_1_percent_from_200": under_1},
        "thesis": "accuracy improves with E, levels out near E=100, below 1% by E=200",
    })


if __name__ == "__main__":
    main()
