"""`jaxshape demo`: the main job on built-in data.

Today it reproduces the model comparison of Heap (1998) §3.4.1 on the synthetic 10-landmark
anglepoise lamp: a linear PDM, the quadratic and cubic polynomial regression PDMs and the
Cartesian-polar hybrid PDM (the hand-made mapping of Fig 3.1) are fitted to 30 noisy lamp
photographs' worth of landmarks; their modes of variation and variance
curves are drawn, and their accuracy and specificity measured on fresh valid lamps.
Later issues grow it into the full train-and-track job.
"""

from __future__ import annotations

import json
import os
import time

from tqdm.auto import tqdm


def _fmt(x: float) -> str:
    return f"{x:.3f}"


def run_demo(out: str = "jaxshape-demo", seed: int = 0, quick: bool = False) -> dict:
    """Run the demo and write `report.md`, `report.json`, `modes.png`, `variance.png` and one
    `.npz` per model to `out`. Returns the report as a dict."""
    import jax

    from . import data, eval, io, models, viz

    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()
    n_test, n_spec = (100, 500) if quick else (500, 5000)
    k_train, k_test, k_spec = jax.random.split(jax.random.key(seed), 3)
    steps = tqdm(total=6, desc="jaxshape demo", unit="step")

    train = data.lamp10(k_train, n_examples=30, noise=1.0)
    test = data.lamp10(k_test, n_examples=n_test, noise=0.0)
    steps.update()
    fitted = {
        "PDM": models.PDM.fit(train.shapes, n_modes=4),
        "quadratic PRPDM": models.PolynomialPDM.fit(train.shapes, degree=2, n_levels=4),
        "cubic PRPDM": models.PolynomialPDM.fit(train.shapes, degree=3, n_levels=4),
        "hybrid PDM": models.HybridPDM.fit(
            train.shapes, models.HybridMapping.create(10, data.LAMP10_MAPPING), n_modes=4),
    }
    steps.update()
    pdm = fitted["PDM"]
    rows = {}
    curves = {}
    for name, model in fitted.items():
        curve = eval.variance_captured(model, pdm)
        curves[name] = curve
        acc = eval.accuracy(model, test.shapes)
        spec = eval.specificity(k_spec, model, test.shapes, space=pdm, n_samples=n_spec)
        rows[name] = {
            "n_params": int(model.n_params),
            "variance_captured": [float(c) for c in curve[:6]],
            "accuracy_percent": float(acc.percent),
            "specificity_error": float(spec.error),
        }
    steps.update()
    viz.plot_modes(fitted, n_modes=4, edges=data.LAMP10_EDGES, path=os.path.join(out, "modes.png"))
    viz.plot_variance_curves(curves, path=os.path.join(out, "variance.png"))
    steps.update()
    for name, model in fitted.items():
        io.save(os.path.join(out, name.replace(" ", "_") + ".npz"), model)
    steps.update()

    report = {
        "experiment": "Heap (1998) §3.4.1: PDM vs polynomial regression and hybrid PDMs, "
        "10-landmark lamp",
        "data": "synthetic anglepoise lamp (jaxshape.data.lamp10), 30 training shapes with "
        f"1 px landmark noise; {n_test} fresh noise-free lamps as test and ground truth",
        "seed": seed,
        "quick": quick,
        "models": rows,
        "seconds": time.perf_counter() - t0,
        "jax_backend": jax.default_backend(),
    }
    lines = [
        "# jaxshape demo",
        "",
        report["experiment"] + ".",
        "",
        "Data: " + report["data"] + ".",
        "",
        "| model | parameters | variance captured by 1 / 2 / 3 modes | accuracy D̂ (%) "
        "| specificity error |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name, r in rows.items():
        v = r["variance_captured"]
        lines.append(
            f"| {name} | {r['n_params']} | {_fmt(v[1])} / {_fmt(v[2])} / {_fmt(v[3])} "
            f"| {_fmt(r['accuracy_percent'])} | {_fmt(r['specificity_error'])} |"
        )
    lines += [
        "",
        "Accuracy: eq. 4.8-4.9 on the test lamps; specificity: eq. 4.10, 90th percentile, in "
        "the linear PDM's parameter space. Figures: `modes.png` (modes at ±2 s.d., Figs "
        "3.3-3.5), `variance.png` (Fig 3.6).",
        "",
        f"Finished in {report['seconds']:.1f} s on {report['jax_backend']}.",
        "",
    ]
    with io.atomic_write(os.path.join(out, "report.json"), "w") as f:
        json.dump(report, f, indent=2)
    with io.atomic_write(os.path.join(out, "report.md"), "w") as f:
        f.write("\n".join(lines))
    steps.update()
    steps.close()
    print("\n".join(lines))
    print(f"wrote {out}/report.md, report.json, modes.png, variance.png and model files")
    return report
