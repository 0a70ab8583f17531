"""Fig 3.6 (Heap 1998, §3.4.1): how much of the variation each model captures per mode.

On the 10-landmark anglepoise lamp (30 examples, 1 px landmark noise; the thesis used 30
photographs of a real lamp, which we do not have, so the synthetic lamp of
`jaxshape.data.lamp10` stands in), the cumulative proportion of the total deviation captured
against the number of modes, for the standard PDM and the quadratic and cubic PRPDM, each
measured against the standard PDM's total (eigenvalue sum; `--measure sd` uses square
roots). The thesis: PRPDM improves with degree and the standard PDM is least compact
(its hybrid PDM joins in the hybrid issue). Several training sets (seeds) give a spread.

Usage: python benchmarks/fig3_6.py [--quick] [--json PATH] [--plot PATH] [--measure sd]
"""

from __future__ import annotations

import _common
import jax
import numpy as np

from jaxshape import data, eval, models

MODELS = {
    "Standard PDM": lambda s: models.PDM.fit(s, 1.0),
    "Quadratic PRPDM": lambda s: models.PolynomialPDM.fit(s, degree=2, n_levels=6),
    "Cubic PRPDM": lambda s: models.PolynomialPDM.fit(s, degree=3, n_levels=6),
}


def curves_for(key, measure: str, n_show: int) -> dict:
    train = data.lamp10(key, n_examples=30, noise=1.0)
    fitted = {name: make(train.shapes) for name, make in MODELS.items()}
    ref = fitted["Standard PDM"]
    return {name: eval.variance_captured(m, ref, measure=measure)[: n_show + 1]
            for name, m in fitted.items()}


def main():
    p = _common.parser(__doc__.splitlines()[0])
    p.add_argument("--measure", choices=("variance", "sd"), default="variance")
    args = p.parse_args()
    n_sets = 3 if args.quick else 20
    n_show = 6
    keys = jax.random.split(jax.random.key(args.seed), n_sets)
    runs = [curves_for(k, args.measure, n_show) for k in keys]
    mean = {name: np.mean([r[name] for r in runs], axis=0) for name in MODELS}
    spread = {name: np.std([r[name] for r in runs], axis=0) for name in MODELS}
    rows = [[name] + [f"{mean[name][m]:.3f}±{spread[name][m]:.3f}" for m in range(1, n_show + 1)]
            for name in MODELS]
    print(f"cumulative proportion of total {args.measure} captured, mean ± s.d. over "
          f"{n_sets} training sets")
    print(_common.table(rows, ["model"] + [f"{m} modes" for m in range(1, n_show + 1)]))
    q, c, pdm = mean["Quadratic PRPDM"], mean["Cubic PRPDM"], mean["Standard PDM"]
    held = bool(np.all(c[1:4] >= q[1:4] - 1e-9) and np.all(q[1:4] >= pdm[1:4] - 1e-9))
    outcome = (f"outcome: at 1/2/3 modes PDM {pdm[1]:.3f}/{pdm[2]:.3f}/{pdm[3]:.3f}, quadratic "
               f"PRPDM {q[1]:.3f}/{q[2]:.3f}/{q[3]:.3f}, cubic {c[1]:.3f}/{c[2]:.3f}/{c[3]:.3f}: "
               f"'PRPDM improves with degree, PDM least compact' "
               f"{'held' if held else 'did not hold'} (thesis: held; hybrid not yet built)")
    print(outcome)
    if args.plot:
        from jaxshape.viz import plot_variance_curves

        plot_variance_curves(mean, path=args.plot, max_modes=n_show,
                             ylabel=f"proportion of total {args.measure} captured")
    _common.write_json(args.json, {
        "experiment": "fig3_6",
        "params": {"n_training_sets": n_sets, "n_examples": 30, "noise_px": 1.0,
                   "measure": args.measure, "seed": args.seed, "quick": args.quick},
        "mean": {k: v.tolist() for k, v in mean.items()},
        "sd": {k: v.tolist() for k, v in spread.items()},
        "outcome": outcome, "outcome_held": held,
        "thesis": "PRPDM improves with degree; standard PDM lowest at every stage; hybrid "
                  "reparameterisation removes 58.5% of the deviation",
    })


if __name__ == "__main__":
    main()
