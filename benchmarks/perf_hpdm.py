"""HPDM speed: constraint throughput and fit time (the HPDM issue's performance goals).

- Constraint throughput in shapes per second for k = 80 patches in a t = 16 global PCA
  space, a batch of 100,000 points (10,000 with --quick), through `constrain_many`
  (chunked) and one plain `vmap`, for each method: nearest patch with
  the hypercuboid limiter (eqs 4.3-4.4), Gaussian combination (eqs 4.5-4.6), exact nearest
  point of the nearest patch's hyperellipsoid, and of the whole union of hyperellipsoids.
  Goals: nearest >= 1,000,000 shapes/s on a 2-core CPU, exact within 5x of it.
- HPDM fit time for E = 1000 shapes of N = 100 landmarks, k = 80 (warm; the first call's
  compile time reported separately). Goal: under 2 s warm.

Shapes: the 49-landmark lamp of §4.4.1 resampled to 100 points along its landmark polyline.
Usage: python benchmarks/perf_hpdm.py [--quick] [--json PATH]
"""

from __future__ import annotations

import time

import _common
import jax

from jaxshape import data, geometry, models

METHODS = ("nearest", "gaussian", "exact", "exact_union")


def lamp_shapes(key, n):
    shapes = data.lamp49(key, n_examples=n).shapes
    return jax.jit(jax.vmap(lambda s: geometry.resample_polyline(s, 100, closed=True)))(shapes)


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    batch = 10_000 if args.quick else 100_000
    key = jax.random.key(args.seed)
    k_data, k_fit, k_pts = jax.random.split(key, 3)
    shapes = lamp_shapes(k_data, 1000)

    def fit():
        return models.HPDM.fit(k_fit, shapes, k=80, n_modes=16)

    t0 = time.perf_counter()
    hpdm = fit()
    jax.block_until_ready(hpdm.patches.origin)
    first = time.perf_counter() - t0
    fits = []
    for _ in range(3 if args.quick else 5):
        t0 = time.perf_counter()
        jax.block_until_ready(fit().patches.origin)
        fits.append(time.perf_counter() - t0)
    fit_warm = sorted(fits)[len(fits) // 2]

    b = jax.random.normal(k_pts, (batch, 16)) * hpdm.param_sd * 2.0
    results = {}
    for method in METHODS:
        model = hpdm.with_method(method)
        chunked = jax.jit(lambda m, x: m.constrain_many(x))
        flat = jax.jit(lambda m, x: jax.vmap(m.constrain)(x))
        t = _common.time_call(chunked, model, b, repeats=5 if args.quick else 9)
        v = _common.time_call(flat, model, b, repeats=3 if args.quick else 5)
        results[method] = {"shapes_per_s": batch / t["median_s"], "median_s": t["median_s"],
                           "compile_s": t["first_call_s"],
                           "one_vmap_shapes_per_s": batch / v["median_s"]}
    base = results["nearest"]["shapes_per_s"]
    rows = [[m, f"{r['shapes_per_s']:,.0f}", f"{r['one_vmap_shapes_per_s']:,.0f}",
             f"{base / r['shapes_per_s']:.2f}", f"{r['compile_s']:.2f}"]
            for m, r in results.items()]
    print(f"HPDM k=80, t=16, max patch dimension {int(hpdm.patches.dims.max())}, batch {batch}")
    print("shapes/s: `model.constrain_many` (chunks of 2048 via lax.map), and one vmap over "
          "the whole batch")
    print(_common.table(rows, ["method", "shapes/s (chunked)", "shapes/s (one vmap)",
                               "x slower than nearest", "compile s"]))
    print(f"fit E=1000 N=100 k=80: {fit_warm:.2f} s warm (first call {first:.2f} s)")
    exact_ratio = base / results["exact"]["shapes_per_s"]
    outcome = (f"outcome: nearest-patch constraint {base:,.0f} shapes/s (goal >= 1,000,000), "
               f"exact projection {exact_ratio:.1f}x slower (goal <= 5x), fit {fit_warm:.2f} s "
               f"warm (goal < 2 s)")
    print(outcome)
    _common.write_json(args.json, {
        "experiment": "perf_hpdm",
        "params": {"batch": batch, "k": 80, "t": 16, "E": 1000, "N": 100, "seed": args.seed,
                   "quick": args.quick},
        "constraint": results, "fit_warm_s": fit_warm, "fit_first_call_s": first,
        "outcome": outcome,
    })


if __name__ == "__main__":
    main()
