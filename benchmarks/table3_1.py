"""Table 3.1 (Heap 1998, §3.4.1): the cost of generating one model instance.

The thesis counted machine cycles on a MIPS R4400: hybrid PDM ≈ 1.03x the standard PDM,
quadratic and cubic PRPDM ≈ 6x. We time `from_params` for each model fitted to the
10-landmark lamp (the hybrid with the hand-made mapping of Fig 3.1 and with the mapping the
'compacter' finds), three ways, all in one run so the ratios to the PDM are comparable:

- `call`: one jitted call for one instance (includes dispatch, which dominates);
- `in_loop`: per instance, 1,000 instances generated one after another inside one compiled
  `lax.scan` (the arithmetic, without dispatch);
- `batch`: per instance, a `jit(vmap)` batch of 10,000 (1,000 with --quick).

The outcome lines judge the `in_loop` ratios (the thesis counted instances generated one
after another), each held within 0.7-1.3x of the thesis's.

Usage: python benchmarks/table3_1.py [--quick] [--json PATH] [--plot PATH]
"""

from __future__ import annotations

import _claims
import _common
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data, models

#: Table 3.1's cost of one instance relative to the standard PDM (MIPS R4400 cycle counts)
THESIS = {"Standard PDM": 1.0, "Quadratic PRPDM": 6.15, "Cubic PRPDM": 6.57, "Hybrid PDM": 1.03}


def claims(results: dict, quick: bool) -> list[dict]:
    """Table 3.1's claims from the measured costs (`results`: model -> `in_loop_ratio`,
    `batch_ratio`, as `main` builds them): each model's cost per instance, generated one
    after another in a compiled loop (the thesis's sequential count), relative to the
    standard PDM, counted as held within 0.7-1.3x of the thesis's ratio. A --quick run times
    too few instances and repeats on a shared machine to test a ratio to within 30%."""
    out = []
    for name, text in (("Hybrid PDM", "hybrid PDM instance costs about the standard PDM's"),
                       ("Quadratic PRPDM", "quadratic PRPDM instance costs about 6x the "
                                           "standard PDM's"),
                       ("Cubic PRPDM", "cubic PRPDM instance costs about 6.5x the standard "
                                       "PDM's")):
        r, want = results[name], THESIS[name]
        ratio = r["in_loop_ratio"]
        out.append(_claims.claim(
            text, f"{want:.2f}x", ratio, held=0.7 * want <= ratio <= 1.3 * want,
            tested=not quick,
            note=f"per instance in a compiled loop; held within 0.7-1.3x of {want:.2f}x; "
                 f"batched (jit(vmap)) {r['batch_ratio']:.2f}x"))
    return out


def fit_models(key, n_modes: int):
    train = data.lamp10(key, n_examples=30, noise=1.0)
    return {
        "Standard PDM": models.PDM.fit(train.shapes, n_modes=n_modes),
        "Quadratic PRPDM": models.PolynomialPDM.fit(train.shapes, degree=2, n_levels=n_modes),
        "Cubic PRPDM": models.PolynomialPDM.fit(train.shapes, degree=3, n_levels=n_modes),
        "Hybrid PDM": models.HybridPDM.fit(
            train.shapes, models.HybridMapping.create(10, data.LAMP10_MAPPING), n_modes=n_modes),
        "Hybrid PDM (compacter)": models.HybridPDM.fit(
            train.shapes, models.pivots.compacter(train.shapes).mapping, n_modes=n_modes),
    }


def measure(model, key, batch: int, loop: int, repeats: int) -> dict:
    b = jax.random.normal(key, (batch, model.n_params)) * model.param_sd
    single = jax.jit(lambda m, row: m.from_params(row))

    @jax.jit
    def in_loop(m, bs):
        def step(acc, row):
            # the carry makes each instance depend on the last, so none can be skipped
            return acc + m.from_params(row + acc[0, 0] * 0.0), None

        out, _ = jax.lax.scan(step, jnp.zeros_like(m.mean), bs)
        return out

    batched = jax.jit(lambda m, bs: jax.vmap(m.from_params)(bs))
    call = _common.time_call(single, model, b[0], repeats=repeats, inner=200)
    seq = _common.time_call(in_loop, model, b[:loop], repeats=repeats)
    vec = _common.time_call(batched, model, b, repeats=repeats)
    return {
        "call_us": call["median_s"] * 1e6,
        "in_loop_us": seq["median_s"] / loop * 1e6,
        "batch_us": vec["median_s"] / batch * 1e6,
        "compile_s": vec["first_call_s"],
    }


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    batch, n_loop, repeats = (1_000, 200, 5) if args.quick else (10_000, 1_000, 9)
    key = jax.random.key(args.seed)
    fitted = fit_models(key, n_modes=4)
    results = {}
    for name, model in fitted.items():
        results[name] = measure(model, jax.random.fold_in(key, 1), batch, n_loop, repeats)
    base = results["Standard PDM"]
    rows = []
    for name, r in results.items():
        for k in ("call", "in_loop", "batch"):
            r[f"{k}_ratio"] = r[f"{k}_us"] / base[f"{k}_us"]
        rows.append([name, f"{r['call_us']:.2f}", f"{r['in_loop_us']:.4f}", f"{r['batch_us']:.4f}",
                     f"{r['call_ratio']:.2f}", f"{r['in_loop_ratio']:.2f}",
                     f"{r['batch_ratio']:.2f}"])
    print(_common.table(rows, ["model", "call µs", "in-loop µs", "batch µs", "call x",
                               "in-loop x", "batch x"]))
    claim_list = _claims.report(claims(results, args.quick))
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from jaxshape.viz import save_figure

        fig, ax = plt.subplots(figsize=(5, 3))
        names = list(results)
        x = np.arange(len(names))
        for i, k in enumerate(("call", "in_loop", "batch")):
            ax.bar(x + (i - 1) * 0.25, [results[n][f"{k}_ratio"] for n in names], 0.25, label=k)
        ax.set_xticks(x, names, fontsize=8)
        ax.set_ylabel("cost / standard PDM")
        ax.axhline(1.0, color="k", lw=0.5)
        ax.legend(fontsize=8)
        fig.tight_layout()
        save_figure(fig, args.plot)
    _common.write_json(args.json, {
        "experiment": "table3_1", "params": {"batch": batch, "loop": n_loop, "repeats": repeats,
                                             "n_modes": 4, "seed": args.seed, "quick": args.quick},
        "results": results, "claims": claim_list, "quick": args.quick,
        "outcome": "\n".join(_claims.line(c) for c in claim_list),
        "thesis": THESIS,
    })


if __name__ == "__main__":
    main()
