"""Fig 4.13 (Heap 1998, §4.4.1): lamp accuracy and specificity against the number of patches
k for the linear PDM, the HPDM (O = 1.5), the constraint surface and the nearest training
example.

Data and measures as `fig4_12.py`: the synthetic 49-landmark lamp (`jaxshape.data.lamp49`;
the thesis's outline is not given, ours is), 500 noise-free training shapes, a global PCA of
99.9% (the lamp's 6 non-null modes), accuracy error D̂ on 500 fresh valid shapes,
specificity error on 10,000 uniform random points of the global PCA space (±3 s.d.) against
5,000 fresh valid shapes, all measured in the linear PDM's space. The constraint surface
(Bregler & Omohundro, eq 2.5) is built in the same global PCA space with the same k, the
same overlap and its default cut-off ratio 0.1 (a patch keeps the axes with at least a
tenth of its largest eigenvalue; the thesis gives no value). The linear PDM limits each
parameter to ±3 s.d. (its small accuracy error, ~0.05%, is that limit clipping the few valid
shapes whose parameters lie beyond it; with no limit it is ~1e-5%); the nearest-example
'model' replaces a shape by its nearest training shape and does not depend on k (its very low
specificity error only says that it returns training shapes, which are valid).

The thesis: the linear PDM has zero accuracy error; HPDM and constraint surface are under 1%
past 30 patches and both beat the nearest training example; at k = 20 the HPDM's specificity
error is about half the constraint surface's and a quarter of the linear PDM's (counted as
held for ratios in 0.35-0.65 and 0.15-0.35).

Beyond the thesis, beside the original HPDM (k-means patches, nearest-patch hypercuboid
limiter, eqs 4.3-4.4): the same patches with the exact hyperellipsoid projection (which the
thesis thought too slow, Fig 4.5a) and with the Gaussian-influence combination (eqs
4.5-4.6), and EM-fitted Gaussian-mixture patches (Cootes & Taylor 1999, named in §4.6) with
the nearest-patch limiter. Several training sets give mean ± s.d.; also the specificity
floor (fresh valid shapes measured the same way) and the run time.

Usage: python benchmarks/fig4_13.py [--quick] [--json PATH] [--plot PATH] [--seed S]
"""

from __future__ import annotations

import time

import _claims
import _common
import jax
import numpy as np
from fig4_12 import (
    GLOBAL_VARIANCE,
    KS,
    evaluate,
    ratio_interval,
    reference_sets,
    sizes,
    specificity_floor,
)

from jaxshape import data, models

OVERLAP = 1.5
THESIS = "HPDM (thesis: k-means, nearest)"
PER_K = (THESIS, "HPDM, exact hyperellipsoid", "HPDM, Gaussian combination",
         "HPDM, GMM patches (EM)", "constraint surface")
FIXED = ("linear PDM", "nearest training example")


def per_k_models(key, train, k: int) -> dict:
    hpdm = models.HPDM.fit(key, train, k, OVERLAP, variance=GLOBAL_VARIANCE)
    cs = models.ConstraintSurface.fit(key, train, k, OVERLAP, space="pca",
                                      variance=GLOBAL_VARIANCE)
    return {
        THESIS: hpdm,
        "HPDM, exact hyperellipsoid": hpdm.with_method("exact"),
        "HPDM, Gaussian combination": hpdm.with_method("gaussian"),
        "HPDM, GMM patches (EM)": models.HPDM.fit(key, train, k, OVERLAP,
                                                  variance=GLOBAL_VARIANCE, patch_learner="gmm"),
        "constraint surface": cs,
    }


CS = "constraint surface"
PDM_NAME, NEAREST = FIXED


def findings(results: dict) -> dict:
    """The numbers the thesis's claims of Fig 4.13 are about, from the errors per model
    (`accuracy`, percent, and `specificity`: model -> (sets, len(ks)), or (sets, 1) for the
    models that do not depend on k), and whether each criterion is met."""
    ks = np.asarray(results["ks"])
    acc = {m: np.asarray(v, np.float64) for m, v in results["accuracy"].items()}
    spec = {m: np.asarray(v, np.float64) for m, v in results["specificity"].items()}
    j20 = int(np.argmin(np.abs(ks - 20)))
    past30 = ks >= 30
    nn_acc = float(acc[NEAREST].mean())
    summary = {}
    for name in (m for m in PER_K if m in acc):
        a = acc[name].mean(0)
        summary[name] = {
            "max_accuracy_k_ge_30": float(a[past30].max()) if past30.any() else float("nan"),
            "beats_nearest_example_at_k": [int(k) for k, v in zip(ks, a) if v < nn_acc],
            "specificity_k20": float(spec[name].mean(0)[j20]),
        }
    hp, cs = summary[THESIS], summary[CS]
    ratio_cs = hp["specificity_k20"] / cs["specificity_k20"]
    ratio_pdm = hp["specificity_k20"] / float(spec[PDM_NAME].mean())
    held = {
        "specificity_ratios": bool(0.35 <= ratio_cs <= 0.65 and 0.15 <= ratio_pdm <= 0.35),
        "linear_pdm_accuracy_zero": bool(acc[PDM_NAME].mean() < 0.1),
        "under_1_percent_past_30": bool(hp["max_accuracy_k_ge_30"] < 1.0
                                        and cs["max_accuracy_k_ge_30"] < 1.0),
        "both_beat_nearest_example": bool(len(hp["beats_nearest_example_at_k"]) == len(ks)
                                          and len(cs["beats_nearest_example_at_k"]) == len(ks)),
    }
    return {"summary": summary, "j20": j20, "ratio_cs": ratio_cs, "ratio_pdm": ratio_pdm,
            "held": held}


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's claims of Fig 4.13 from the errors per model at `ks` (as `findings` takes
    them), with the criteria of the module docstring; intervals are over training sets. A
    --quick run (300 training shapes, one set, k = 20 and 30, a smaller ground truth and
    fewer random points) tests only the linear PDM's accuracy, which depends on none of
    these."""
    ks = list(results["ks"])
    acc = {m: np.asarray(v, np.float64) for m, v in results["accuracy"].items()}
    spec = {m: np.asarray(v, np.float64) for m, v in results["specificity"].items()}
    f = findings(results)
    j20, n_sets = f["j20"], acc[PDM_NAME].shape[0]
    sets = f"mean over {n_sets} training set(s)"

    def interval(values):
        _, lo, hi = _claims.mean_interval(values)
        return (lo, hi) if np.size(values) > 1 else None

    out = [_claims.claim(
        "linear PDM accuracy error is zero", "0%", float(acc[PDM_NAME].mean()),
        held=f["held"]["linear_pdm_accuracy_zero"], interval=interval(acc[PDM_NAME][:, 0]),
        note=f"percent; held under 0.1% (its ±3 s.d. limit clips a few valid shapes); {sets}"
             + ("; tested at --quick size: a linear model's coverage needs neither more "
                "shapes nor other k" if quick else ""))]
    past30 = [j for j, k in enumerate(ks) if k >= 30]
    for name, label in ((THESIS, "HPDM"), (CS, "constraint surface")):
        a = acc[name]
        j = max(past30, key=lambda j, a=a: a[:, j].mean()) if past30 else None
        worst = float(a[:, j].mean()) if j is not None else float("nan")
        out.append(_claims.claim(
            f"{label} accuracy error under 1% past 30 patches", "< 1%", worst,
            held=worst < 1.0, interval=interval(a[:, j]) if j is not None else None,
            tested=not quick,
            note=f"percent, the largest for k >= 30 (at k = {ks[j] if j is not None else '-'}); "
                 f"{sets}"))
    nearest = acc[NEAREST][:, 0]
    for name, label in ((THESIS, "HPDM"), (CS, "constraint surface")):
        a = acc[name]
        j = max(range(len(ks)), key=lambda j, a=a: a[:, j].mean())
        d, lo, hi = _claims.paired_interval(a[:, j], nearest)
        out.append(_claims.claim(
            f"{label} beats the nearest training example's accuracy at every k",
            "beats it", d, held=d < 0, interval=(lo, hi) if n_sets > 1 else None,
            tested=not quick,
            note=f"percent, its worst accuracy error (k = {ks[j]}) less the nearest "
                 f"example's; {sets}"))
    h20 = spec[THESIS][:, j20]
    for rival, label, thesis, lo, hi in ((CS, "the constraint surface's", "~0.5x", 0.35, 0.65),
                                         (PDM_NAME, "the linear PDM's", "~0.25x", 0.15, 0.35)):
        other = spec[rival][:, j20 if rival in PER_K else 0]
        ratio, iv = ratio_interval(h20, other)
        out.append(_claims.claim(
            f"HPDM specificity error at k=20 about {'half' if rival == CS else 'a quarter of'} "
            f"{label}", thesis, ratio, held=lo <= ratio <= hi, interval=iv, tested=not quick,
            note=f"k = {ks[j20]}; held for {lo}-{hi}; ratio of the means over {n_sets} "
                 f"training set(s)"))
    return out


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sz = sizes(args.quick)
    ks = (20, 30) if args.quick else KS
    key = jax.random.key(args.seed)
    k_ref, k_spec, k_floor, k_sets = jax.random.split(key, 4)
    test, truth = reference_sets(k_ref, sz["n_test"], sz["n_truth"])
    n_sets = sz["n_sets"]
    acc = {m: np.zeros((n_sets, len(ks))) for m in PER_K}
    spec = {m: np.zeros((n_sets, len(ks))) for m in PER_K}
    acc.update({m: np.zeros((n_sets, 1)) for m in FIXED})
    spec.update({m: np.zeros((n_sets, 1)) for m in FIXED})
    cs_dims, floors, n_modes = {}, [], []
    t_start = time.perf_counter()
    for s, k_set in enumerate(jax.random.split(k_sets, n_sets)):
        k_train, k_fit = jax.random.split(k_set)
        train = data.lamp49(k_train, sz["n_train"]).shapes
        space = models.PDM.fit(train, GLOBAL_VARIANCE)
        n_modes.append(space.n_params)
        floors.append(specificity_floor(k_floor, space, truth))
        fixed = {"linear PDM": space, "nearest training example": models.NearestExample.fit(train)}
        for name, model in fixed.items():
            acc[name][s, 0], spec[name][s, 0] = evaluate(k_spec, model, test, truth, space,
                                                         sz["n_samples"])
        for j, k in enumerate(ks):
            for name, model in per_k_models(k_fit, train, k).items():
                acc[name][s, j], spec[name][s, j] = evaluate(k_spec, model, test, truth, space,
                                                             sz["n_samples"])
                if name == "constraint surface" and s == 0:
                    cs_dims[k] = np.bincount(np.asarray(model.patches.dims),
                                             minlength=space.n_params + 1).tolist()
    run_s = time.perf_counter() - t_start

    names = PER_K + FIXED
    acc_m = {m: acc[m].mean(0) for m in names}
    acc_sd = {m: acc[m].std(0) for m in names}
    spec_m = {m: spec[m].mean(0) for m in names}
    spec_sd = {m: spec[m].std(0) for m in names}
    pm = n_sets > 1

    def cells(m_, sd_, name):
        vals = m_[name] if name in PER_K else np.repeat(m_[name], len(ks))
        sds = sd_[name] if name in PER_K else np.repeat(sd_[name], len(ks))
        return [f"{v:.3f}±{d:.3f}" if pm else f"{v:.3f}" for v, d in zip(vals, sds)]

    print(f"lamp49, {sz['n_train']} training shapes, global PCA {n_modes[0]} modes, O={OVERLAP}, "
          f"mean{' ± s.d.' if pm else ''} over {n_sets} training set(s)")
    header = ["model"] + [f"k={k}" for k in ks]
    print("accuracy error D̂ (%)")
    print(_common.table([[m] + cells(acc_m, acc_sd, m) for m in names], header))
    print("specificity error (90th percentile, global PCA units)")
    print(_common.table([[m] + cells(spec_m, spec_sd, m) for m in names], header))
    floor = float(np.mean(floors))
    print(f"constraint surface patch dimensions (count of patches per dimension 0..t, first "
          f"set): {cs_dims}")
    print(f"specificity floor (fresh valid shapes vs the same ground truth): {floor:.3f}; "
          f"run time {run_s:.0f} s")

    f = findings({"ks": ks, "accuracy": acc, "specificity": spec})
    summary = f["summary"]
    rows = [[m, f"{v['max_accuracy_k_ge_30']:.3f}", f"{v['specificity_k20']:.2f}",
             ",".join(map(str, v["beats_nearest_example_at_k"])) or "none"]
            for m, v in summary.items()]
    print(_common.table(rows, ["model", "max D̂ % for k >= 30",
                               f"specificity at k={ks[f['j20']]}",
                               "k where D̂ < nearest example's"]))
    print(f"HPDM specificity at k={ks[f['j20']]}: {f['ratio_cs']:.2f}x constraint surface, "
          f"{f['ratio_pdm']:.2f}x linear PDM")
    claim_list = _claims.report(claims({"ks": ks, "accuracy": acc, "specificity": spec},
                                       args.quick))

    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from jaxshape.viz import save_figure

        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for ax, m_, sd_ in ((axes[0], acc_m, acc_sd), (axes[1], spec_m, spec_sd)):
            for name in PER_K:
                ax.errorbar(ks, m_[name], yerr=sd_[name], marker="o", ms=3, capsize=2,
                            label=name, lw=2.0 if name == THESIS else 1.0)
            for name, ls in zip(FIXED, ("--", "-.")):
                ax.axhline(float(m_[name][0]), color="k", ls=ls, lw=1, label=name)
            ax.set_xlabel("number of patches k")
            ax.grid(alpha=0.3)
        axes[1].axhline(floor, color="grey", ls=":", lw=1, label="floor (valid shapes)")
        axes[0].set_ylabel("accuracy error D̂ (%)")
        axes[1].set_ylabel("specificity error")
        axes[1].set_yscale("log")
        axes[1].legend(fontsize=7)
        fig.suptitle("Fig 4.13: lamp models, accuracy (left) and specificity (right)",
                     fontsize=10)
        fig.tight_layout()
        save_figure(fig, args.plot)

    _common.write_json(args.json, {
        "experiment": "fig4_13",
        "params": {**sz, "ks": list(ks), "overlap": OVERLAP, "seed": args.seed,
                   "quick": args.quick, "global_variance": GLOBAL_VARIANCE,
                   "global_modes": n_modes, "local_variance": 0.9, "radius": 2.0,
                   "constraint_surface": {"space": "pca", "cutoff_ratio": 0.1},
                   "linear_pdm_limit": "box, 3 s.d.", "specificity_extent_sd": 3.0,
                   "data": "synthetic lamp49 (thesis: synthetic lamp, outline not given)"},
        "accuracy_percent": {m: {"mean": acc_m[m].tolist(), "sd": acc_sd[m].tolist()}
                             for m in names},
        "specificity": {m: {"mean": spec_m[m].tolist(), "sd": spec_sd[m].tolist()}
                        for m in names},
        "constraint_surface_patch_dims_first_set": {str(k): v for k, v in cs_dims.items()},
        "specificity_floor": floor,
        "summary": summary,
        "ratio_hpdm_to_constraint_surface_k20": f["ratio_cs"],
        "ratio_hpdm_to_linear_pdm_k20": f["ratio_pdm"],
        "run_s": run_s,
        "claims": claim_list, "quick": args.quick,
        "outcome": "\n".join(_claims.line(c) for c in claim_list),
        "held": f["held"],
        "thesis": "linear PDM accuracy 0; HPDM and CS < 1% past 30 patches; both beat nearest "
                  "example; at k=20 HPDM specificity ~1/2 of CS, ~1/4 of linear PDM",
    })


if __name__ == "__main__":
    main()
