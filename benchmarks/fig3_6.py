"""Fig 3.6 (Heap 1998, §3.4.1): how much of the variation each model captures per mode.

On the 10-landmark anglepoise lamp (30 examples, 1 px landmark noise; the thesis used 30
photographs of a real lamp, which we do not have, so the synthetic lamp of
`jaxshape.data.lamp10` stands in), the cumulative proportion of the total deviation captured
against the number of modes, for the standard PDM, the quadratic and cubic PRPDM and the
hybrid PDM (the hand-made mapping of Fig 3.1, `LAMP10_MAPPING`, and the one the 'compacter'
finds), each measured against the standard PDM's total (eigenvalue sum; `--measure sd` uses
square roots). A hybrid curve starts at the share of the deviation its reparameterisation
removed (negative if it added some). Because that share depends on the alignment, the
standard PDM is also fitted aligned on the lamp's base (the hybrid's default alignment,
on its Cartesian landmarks). The thesis: the hybrid's reparameterisation removes 58.5% of the
deviation and it is most compact up to mode 4; PRPDM improves with degree; the standard PDM
is least compact. Several training sets (seeds) give a spread.

Usage: python benchmarks/fig3_6.py [--quick] [--json PATH] [--plot PATH] [--measure sd]
"""

from __future__ import annotations

import _common
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data, eval, models

HAND_MADE = models.HybridMapping.create(10, data.LAMP10_MAPPING)
BASE = jnp.asarray([1.0, 1.0, 1.0] + [0.0] * 7)


def _compacter_hybrid(s):
    return models.HybridPDM.fit(s, models.pivots.compacter(s).mapping, 1.0)


MODELS = {
    "Standard PDM": lambda s: models.PDM.fit(s, 1.0),
    "Standard PDM, base-aligned": lambda s: models.PDM.fit(s, 1.0, weights=BASE),
    "Quadratic PRPDM": lambda s: models.PolynomialPDM.fit(s, degree=2, n_levels=6),
    "Cubic PRPDM": lambda s: models.PolynomialPDM.fit(s, degree=3, n_levels=6),
    "Hybrid PDM (Fig 3.1 mapping)": lambda s: models.HybridPDM.fit(s, HAND_MADE, 1.0),
    "Hybrid PDM (compacter)": _compacter_hybrid,
}


def curves_for(key, measure: str, n_show: int) -> tuple[dict, dict]:
    train = data.lamp10(key, n_examples=30, noise=1.0)
    fitted = {name: make(train.shapes) for name, make in MODELS.items()}
    ref = fitted["Standard PDM"]
    curves = {name: eval.variance_captured(m, ref, measure=measure)[: n_show + 1]
              for name, m in fitted.items()}
    totals = {name: float(eval.deviation_spectrum(m).sum()) for name, m in fitted.items()}
    return curves, totals


def main():
    p = _common.parser(__doc__.splitlines()[0])
    p.add_argument("--measure", choices=("variance", "sd"), default="variance")
    args = p.parse_args()
    n_sets = 3 if args.quick else 20
    n_show = 6
    keys = jax.random.split(jax.random.key(args.seed), n_sets)
    results = [curves_for(k, args.measure, n_show) for k in keys]
    runs = [r[0] for r in results]
    totals = {name: [r[1][name] for r in results] for name in MODELS}
    mean = {name: np.mean([r[name] for r in runs], axis=0) for name in MODELS}
    spread = {name: np.std([r[name] for r in runs], axis=0) for name in MODELS}
    pdm_tot = np.asarray(totals["Standard PDM"])
    base_tot = np.asarray(totals["Standard PDM, base-aligned"])
    removed = {}
    for name in ("Hybrid PDM (Fig 3.1 mapping)", "Hybrid PDM (compacter)"):
        hyb = np.asarray(totals[name])
        removed[name] = {"vs_standard_pdm": float(np.mean(1 - hyb / pdm_tot)),
                         "vs_base_aligned_pdm": float(np.mean(1 - hyb / base_tot))}
    rows = [[name] + [f"{mean[name][m]:.3f}±{spread[name][m]:.3f}" for m in range(1, n_show + 1)]
            for name in MODELS]
    print(f"cumulative proportion of total {args.measure} captured, mean ± s.d. over "
          f"{n_sets} training sets")
    print(_common.table(rows, ["model"] + [f"{m} modes" for m in range(1, n_show + 1)]))
    for name, r in removed.items():
        print(f"{name}: reparameterisation removes {100 * r['vs_standard_pdm']:.1f}% of the "
              f"standard PDM's total variance, {100 * r['vs_base_aligned_pdm']:.1f}% of the "
              f"base-aligned PDM's")
    q, c, pdm = mean["Quadratic PRPDM"], mean["Cubic PRPDM"], mean["Standard PDM"]
    held = bool(np.all(c[1:4] >= q[1:4] - 1e-9) and np.all(q[1:4] >= pdm[1:4] - 1e-9))
    others = [v for k, v in mean.items() if not k.startswith("Hybrid")]

    def best_modes(curve):
        return [m for m in range(1, 5) if curve[m] >= max(v[m] for v in others) - 1e-9]

    parts = []
    for name, short in (("Hybrid PDM (Fig 3.1 mapping)", "hand-made"),
                        ("Hybrid PDM (compacter)", "compacter")):
        rem = removed[name]
        parts.append(f"{short} hybrid removes {100 * rem['vs_standard_pdm']:.0f}% of the "
                     f"standard PDM's deviation ({100 * rem['vs_base_aligned_pdm']:.0f}% of the "
                     f"base-aligned PDM's), most compact at modes "
                     f"{best_modes(mean[name]) or 'none'} of 1-4")
    outcome = (f"outcome: PRPDM improves with degree and beats the PDM at 1-3 modes: "
               f"{'held' if held else 'did not hold'}; " + "; ".join(parts)
               + " (thesis: 58.5% removed, hybrid most compact up to mode 4)")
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
        "totals": totals, "removed_by_reparameterisation": removed,
        "outcome": outcome, "prpdm_outcome_held": held,
        "thesis": "PRPDM improves with degree; standard PDM lowest at every stage; hybrid "
                  "reparameterisation removes 58.5% of the deviation",
    })


if __name__ == "__main__":
    main()
