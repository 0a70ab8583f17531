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
is least compact. Several training sets (seeds) give a spread. The outcome lines count
"removes 58.5%" as held within 0.7-1.3x of it, and "most compact" as capturing at least as
much as every non-hybrid model at each of modes 1-4.

Usage: python benchmarks/fig3_6.py [--quick] [--json PATH] [--plot PATH] [--measure sd]
"""

from __future__ import annotations

import _claims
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


HAND_MADE_NAME = "Hybrid PDM (Fig 3.1 mapping)"
COMPACTER_NAME = "Hybrid PDM (compacter)"
THESIS_REMOVED = 58.5  # percent of the deviation removed by the hybrid's reparameterisation


def _margin(curves, name, others, modes):
    """The least, over `modes`, of the mean margin of `name`'s curve over the best of
    `others` at that mode, with the paired 95% interval over training sets at that mode."""
    best = None
    for m in modes:
        at_m = {o: curves[o][:, m].mean() for o in others}
        rival = max(at_m, key=at_m.get)
        diff, lo, hi = _claims.paired_interval(curves[name][:, m], curves[rival][:, m])
        if best is None or diff < best[0]:
            best = (diff, lo, hi, m, rival)
    return best


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's claims of Fig 3.6 from the per-training-set curves (`curves`: model ->
    (sets, modes + 1) cumulative proportions) and totals (`totals`: model -> per-set
    eigenvalue sums). Each training set is the thesis's size (30 examples), so a --quick run
    (fewer sets) tests them too, with wider intervals."""
    curves = {k: np.asarray(v, np.float64) for k, v in results["curves"].items()}
    totals = {k: np.asarray(v, np.float64) for k, v in results["totals"].items()}
    n_sets = len(totals["Standard PDM"])
    over = f"mean over {n_sets} training sets, 95% interval over them"
    out = []
    for text, thesis, name, rival in (
            ("PRPDM improves with degree: cubic captures at least the quadratic's share at "
             "1-3 modes", "cubic > quadratic", "Cubic PRPDM", "Quadratic PRPDM"),
            ("quadratic PRPDM captures at least the standard PDM's share at 1-3 modes",
             "PDM least compact", "Quadratic PRPDM", "Standard PDM")):
        diff, lo, hi, m, _ = _margin(curves, name, [rival], range(1, 4))
        out.append(_claims.claim(
            text, thesis, diff, held=diff >= -1e-9, interval=(lo, hi),
            note=f"least margin in proportion captured, at mode {m}; {over}"))
    for ref, label in (("Standard PDM", "standard PDM's"),
                       ("Standard PDM, base-aligned", "base-aligned standard PDM's")):
        removed = 100.0 * (1.0 - totals[HAND_MADE_NAME] / totals[ref])
        m, lo, hi = _claims.mean_interval(removed)
        out.append(_claims.claim(
            f"hybrid PDM's reparameterisation (Fig 3.1 mapping) removes about 58.5% of the "
            f"{label} total variance", f"{THESIS_REMOVED}%", m,
            held=0.7 * THESIS_REMOVED <= m <= 1.3 * THESIS_REMOVED, interval=(lo, hi),
            note=f"percent; held within 0.7-1.3x of 58.5%; {over}"))
    others = [k for k in curves if not k.startswith("Hybrid")]
    for name, label in ((HAND_MADE_NAME, "Fig 3.1 mapping"), (COMPACTER_NAME,
                                                               "compacter's mapping")):
        diff, lo, hi, m, rival = _margin(curves, name, others, range(1, 5))
        out.append(_claims.claim(
            f"hybrid PDM ({label}) most compact at 1-4 modes", "most compact up to mode 4",
            diff, held=diff >= -1e-9, interval=(lo, hi),
            note=f"least margin over the best non-hybrid model, at mode {m} ({rival}); "
                 f"{over}"))
    return out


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
    curves = {name: np.asarray([r[name] for r in runs]) for name in MODELS}
    mean = {name: c.mean(axis=0) for name, c in curves.items()}
    spread = {name: c.std(axis=0) for name, c in curves.items()}
    pdm_tot = np.asarray(totals["Standard PDM"])
    base_tot = np.asarray(totals["Standard PDM, base-aligned"])
    removed = {}
    for name in (HAND_MADE_NAME, COMPACTER_NAME):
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
    claim_list = _claims.report(claims({"curves": curves, "totals": totals}, args.quick))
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
        "curves_per_set": {k: v.tolist() for k, v in curves.items()},
        "claims": claim_list, "quick": args.quick,
        "outcome": "\n".join(_claims.line(c) for c in claim_list),
        "thesis": "PRPDM improves with degree; standard PDM lowest at every stage; hybrid "
                  "reparameterisation removes 58.5% of the deviation",
    })


if __name__ == "__main__":
    main()
