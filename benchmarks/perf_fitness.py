"""Contour fitness speed: evaluations per second, JAX beside NumPy (the fitness issue's goals).

Workload: P shapes (P = 150, 1,000, 10,000, 100,000) of N = 100 landmarks, K = 21 bilinear
samples along each normal, on a 320x240 edge-strength image: the 49-landmark lamp of §4.4.1
resampled to 100 points, rendered (`image.render_shape`, blur 1 px, noise 0.02, 8 clutter
items), and a CONDENSATION-like population of it (translation s.d. 8 px, rotation s.d. 5°,
scale s.d. 5%). Rows:

- `jaxshape.image.fitness` called from Python as a user would (input checks, packing the
  image, one compiled call), and the same inside a user's `jax.jit` (a tracker's step).
- The same fitness in NumPy, vectorised over shapes and processed in chunks of 32 shapes
  (cache-sized, the fastest chunk measured for this workload), 4 gathers per sample.
- This machine's random-gather limit: float32 gathers per second from the 320x240 image
  (4M random indices), measured in the same run, and the time a 4-gather bilinear
  fitness would need at that rate.
- A straightforward `jit(vmap(per-shape fitness))` (4 gathers, `max`/`mean` reductions) at
  P = 10,000, to show the XLA-on-CPU trap: a float reduction that stops the gathers fusing.
- The same measurements in a subprocess with
  `XLA_FLAGS=--xla_cpu_experimental_ynn_fusion_type=-reduce` (must be set before JAX starts).

Goals: P = 10,000 in <= 40 ms as installed (no flag), >= 8x the chunked NumPy in the same run.
Usage: python benchmarks/perf_fitness.py [--quick] [--json PATH] [--plot PATH]
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import tempfile
import time

import _common
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data, geometry, image

SIZE = (240, 320)
N_LANDMARKS = 100
N_SAMPLES = 21
FLAG = "--xla_cpu_experimental_ynn_fusion_type=-reduce"


# ---------------------------------------------------------------------------------------
# The NumPy reference: the same fitness (see jaxshape/image/_fitness.py), written as a
# careful NumPy user would: vectorised over a chunk of shapes, chunks sized for the cache.


def numpy_normals(shapes: np.ndarray, closed: bool = True) -> np.ndarray:
    """`jaxshape.geometry.contour_normals` for a batch `(B, N, 2)`, in NumPy."""
    if closed:
        t = np.roll(shapes, -1, axis=-2) - np.roll(shapes, 1, axis=-2)
    else:
        t = np.concatenate(
            [shapes[:, 1:2] - shapes[:, :1], shapes[:, 2:] - shapes[:, :-2],
             shapes[:, -1:] - shapes[:, -2:-1]], axis=1)
    n = np.stack([t[..., 1], -t[..., 0]], axis=-1)
    length = np.sqrt(np.sum(n * n, axis=-1, keepdims=True))
    return np.where(length > 0, n / np.where(length > 0, length, 1), 0).astype(shapes.dtype)


def numpy_fitness(edges, shapes, *, closed=True, n_samples=21, spacing=1.0, sigma=None,
                  chunk=32) -> np.ndarray:
    """The contour fitness in NumPy: for each landmark the largest of `max(S, 0) * g(d_k)`
    over `K` bilinear samples (clamped at the border) along its normal, averaged over
    landmarks. `shapes` `(P, N, 2)`; returns `(P,)` float32."""
    edges = np.ascontiguousarray(edges, dtype=np.float32)
    shapes = np.asarray(shapes, dtype=np.float32)
    height, width = edges.shape
    flat = edges.ravel()
    d = ((np.arange(n_samples) - (n_samples - 1) / 2) * spacing).astype(np.float32)
    if sigma is None:
        sigma = (n_samples - 1) / 2 * spacing / 2
    g = np.exp(-0.5 * (d / np.float32(sigma)) ** 2).astype(np.float32)
    out = np.empty(shapes.shape[0], np.float32)
    for start in range(0, shapes.shape[0], chunk):
        s = shapes[start:start + chunk]
        n = numpy_normals(s, closed)
        px = np.clip(s[..., 0, None] + d * n[..., 0, None], 0, width - 1)
        py = np.clip(s[..., 1, None] + d * n[..., 1, None], 0, height - 1)
        x0 = np.floor(px)
        y0 = np.floor(py)
        fx = px - x0
        fy = py - y0
        xi = x0.astype(np.intp)
        yi = y0.astype(np.intp)
        x1 = np.minimum(xi + 1, width - 1)
        row0 = yi * width
        row1 = np.minimum(yi + 1, height - 1) * width
        a = flat[row0 + xi]
        b = flat[row0 + x1]
        top = a + fx * (b - a)
        c = flat[row1 + xi]
        bottom = c + fx * (flat[row1 + x1] - c)
        v = np.maximum(top + fy * (bottom - top), 0) * g
        out[start:start + chunk] = v.max(axis=-1).mean(axis=-1)
    return out


# ---------------------------------------------------------------------------------------
# The workload.


def workload(key, n_shapes: int):
    """The edge image and a population of `n_shapes` lamp contours on it."""
    k_lamp, k_img, k_pop = jax.random.split(key, 3)
    lamp = data.lamp49(k_lamp, n_examples=1).shapes[0]
    contour = np.asarray(geometry.resample_polyline(lamp, N_LANDMARKS, closed=True))
    lo, hi = contour.min(0), contour.max(0)
    scale = 0.8 * min(SIZE[1] / (hi - lo)[0], SIZE[0] / (hi - lo)[1])
    centre = np.array([SIZE[1] / 2, SIZE[0] / 2])
    truth = ((contour - (lo + hi) / 2) * scale + centre).astype(np.float32)
    img = image.render_shape(k_img, truth, SIZE, blur=1.0, noise=0.02, clutter=8)
    edges = image.edge_image(img)
    rng = np.random.default_rng(int(jax.random.randint(k_pop, (), 0, 2**31 - 1)))
    shift = rng.normal(0, 8, (n_shapes, 1, 2))
    angle = np.deg2rad(rng.normal(0, 5, n_shapes))
    s = 1 + rng.normal(0, 0.05, n_shapes)
    c, si = np.cos(angle) * s, np.sin(angle) * s
    rot = np.stack([np.stack([c, -si], -1), np.stack([si, c], -1)], -2)  # (P, 2, 2)
    local = truth - centre
    pop = np.einsum("pij,nj->pni", rot, local) + centre + shift
    return edges, jnp.asarray(pop.astype(np.float32)), truth


def naive_fitness(edges, shapes):
    """The straightforward formulation: jit(vmap) of a per-shape fitness, 4 gathers per
    sample and `max` / `mean` reductions (the trap: the reduction does not fuse with the
    gathers)."""
    height, width = edges.shape
    d = (jnp.arange(N_SAMPLES, dtype=jnp.float32) - (N_SAMPLES - 1) / 2)
    g = jnp.exp(-0.5 * (d / 5.0) ** 2)
    flat = edges.reshape(-1)

    def one(shape):
        n = geometry.contour_normals(shape, True)
        p = shape[:, None, :] + d[:, None] * n[:, None, :]
        px = jnp.clip(p[..., 0], 0, width - 1)
        py = jnp.clip(p[..., 1], 0, height - 1)
        x0, y0 = jnp.floor(px), jnp.floor(py)
        fx, fy = px - x0, py - y0
        xi, yi = x0.astype(jnp.int32), y0.astype(jnp.int32)
        x1, y1 = jnp.minimum(xi + 1, width - 1), jnp.minimum(yi + 1, height - 1)
        a, b = flat[yi * width + xi], flat[yi * width + x1]
        c, e = flat[y1 * width + xi], flat[y1 * width + x1]
        top, bottom = a + fx * (b - a), c + fx * (e - c)
        v = jnp.maximum(top + fy * (bottom - top), 0) * g
        return jnp.mean(jnp.max(v, axis=-1))

    return jax.vmap(one)(shapes)


def gather_limit(edges, n: int = 1 << 22, repeats: int = 9) -> float:
    """Random float32 gathers per second from the image (unsigned indices: no wrap-around
    select), the output written to memory."""
    flat = jnp.asarray(edges).reshape(-1)
    idx = jnp.asarray(np.random.default_rng(0).integers(0, flat.size, n).astype(np.uint32))
    take = jax.jit(lambda f, i: f[i])
    t = _common.time_call(take, flat, idx, repeats=repeats)
    return n / t["min_s"]


def time_numpy(fn, *args, repeats: int) -> dict:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args)
        samples.append(time.perf_counter() - t0)
    samples.sort()
    return {"median_s": samples[len(samples) // 2], "min_s": samples[0], "repeats": repeats}


def measure_jax(sizes, key, quick: bool) -> dict:
    """JAX-side numbers (run here, and again in the flagged subprocess)."""
    out = {"sizes": {}, "xla_flags": os.environ.get("XLA_FLAGS", "")}
    in_jit = jax.jit(lambda e, s: image.fitness(e, s))
    for p in sizes:
        edges, shapes, _ = workload(key, p)
        reps = 5 if (quick or p >= 100_000) else 9
        pub = _common.time_call(image.fitness, edges, shapes, repeats=reps)
        jit = _common.time_call(in_jit, edges, shapes, repeats=reps)
        out["sizes"][str(p)] = {
            "public_median_s": pub["median_s"], "public_min_s": pub["min_s"],
            "in_jit_median_s": jit["median_s"], "in_jit_min_s": jit["min_s"],
            "compile_s": max(pub["first_call_s"] - pub["median_s"], 0.0),
        }
    edges, shapes, _ = workload(key, 10_000)
    naive = jax.jit(naive_fitness)
    t = _common.time_call(naive, edges, shapes, repeats=3 if quick else 5)
    hlo = naive.lower(edges, shapes).compile().as_text()
    hlo_ours = in_jit.lower(edges, shapes).compile().as_text()
    out["naive_10000"] = {"median_s": t["median_s"], "min_s": t["min_s"],
                          "ynn_fusions": hlo.count("__ynn_fusion")}
    out["ours_ynn_fusions"] = hlo_ours.count("__ynn_fusion")
    out["gathers_per_s"] = gather_limit(edges)
    return out


def child_main(path: str, sizes, seed: int, quick: bool) -> None:
    res = measure_jax(sizes, jax.random.key(seed), quick)
    with open(path, "w") as f:
        json.dump(res, f)


def run_flagged(sizes, seed: int, quick: bool) -> dict | None:
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + FLAG).strip()
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "flagged.json")
        cmd = [sys.executable, os.path.abspath(__file__), "--child", path,
               "--sizes", ",".join(map(str, sizes)), "--seed", str(seed)]
        if quick:
            cmd.append("--quick")
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            print(f"flagged subprocess failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
            return None
        with open(path) as f:
            return json.load(f)


def measure_asm(key, n_modes: int = 16) -> dict:
    """One jitted ASM iteration, and a whole 20-iteration search in one compiled call, for
    one shape of 100 landmarks and `n_modes` modes on a 320x240 image (warm latencies); the
    same search through the checked `fit.asm`; and where an iteration's time goes."""
    from jaxshape import fit, models
    from jaxshape.geometry import Similarity2D

    measure = image.ContourMeasure(N_SAMPLES)

    theta = jnp.linspace(0, 2 * jnp.pi, N_LANDMARKS, endpoint=False)
    k1, k2 = jax.random.split(key)
    coef = 0.04 * jax.random.normal(k1, (400, 2 * n_modes))
    harm = jnp.arange(2, n_modes + 2)
    radius = 1 + coef[:, :n_modes] @ jnp.cos(harm[:, None] * theta) + coef[:, n_modes:] @ (
        jnp.sin(harm[:, None] * theta))
    shapes = 70 * jnp.stack([radius * jnp.cos(theta), -radius * jnp.sin(theta)], -1)
    pdm = models.PDM.fit(shapes, n_modes=n_modes)
    pose = Similarity2D.create((160.0, 120.0), 1.0, 0.0)
    img = image.render_shape(k2, pose.apply(pdm.from_params(0.5 * pdm.sd)), SIZE)
    prepared = measure.prepare(img)
    start = Similarity2D.create((163.0, 118.0), 1.0, 0.03)
    b0 = jnp.zeros(n_modes)
    out = {"n_landmarks": N_LANDMARKS, "n_modes": n_modes, "n_samples": N_SAMPLES}
    jitted = jax.jit(fit.asm_search)  # the measure and options: static, leafless pytrees

    def search(opts):
        return lambda model, prepared, pose, b: jitted(model, measure, prepared, pose, b, opts)

    for label, n_iter in (("one_iteration", 1), ("search_20_iterations", 20)):
        opts = fit.ASMOptions(n_iter=n_iter, tol=0.0)  # tol 0: exactly n_iter iterations
        # The model and image are arguments (not baked-in constants); the pose and b too.
        out[label] = _common.time_call(search(opts), pdm, prepared, start, b0, repeats=9,
                                       inner=200)
    # The same search without the fitness history (`ASMOptions(history=False)`, as asm_track
    # runs it): only the last instance is scored.
    out["search_20_iterations_no_history"] = _common.time_call(
        search(fit.ASMOptions(n_iter=20, tol=0.0, history=False)),
        pdm, prepared, start, b0, repeats=9, inner=200)
    checked = functools.partial(fit.asm, measure=measure, n_iter=20, tol=0.0)
    out["asm_20_iterations_checked"] = _common.time_call(checked, pdm, prepared, start, b0,
                                                         repeats=9, inner=100)
    out["kernels_per_iteration"] = _kernels_per_iteration(pdm, measure, prepared, start, b0)
    out["parts_per_iteration_s"] = _asm_parts(pdm, prepared, start)
    out["population_edges_s"] = _population_edges(pdm, prepared, start)
    return out


def _population_edges(pdm, prepared, start, n: int = 50) -> dict:
    """The strongest edge along every normal of `n` instances in one `jit(vmap)` (the hybrid
    tracker's ASM iteration over its particles), the profiles read by one windowed gather a
    sample against two row-pair gathers (`image.sample_padded`'s `shared`), side by side."""
    from jaxshape.geometry import contour_normals
    from jaxshape.image._evidence import edges_from_profiles
    from jaxshape.image._profiles import profiles_along

    shifts = jnp.linspace(-4.0, 4.0, n)[:, None, None] * jnp.asarray([1.0, 0.5])
    X = start.apply(pdm.mean)[None] + shifts

    def edges(shared):
        def one(x):
            normals = contour_normals(x, True, None)
            profile = profiles_along(prepared.grey[0], x, normals, N_SAMPLES, 1.0,
                                     shared=shared)
            return edges_from_profiles(profile, normals, jnp.float32(1.0), jnp.float32(0.0),
                                       polarity=0).movement
        return jax.jit(jax.vmap(one))

    return {name: _common.time_call(edges(shared), X, repeats=7, inner=5)["median_s"]
            for name, shared in (("window", False), ("row_pairs", True))}


def _kernels_per_iteration(pdm, measure, prepared, start, b0) -> int:
    """Fused kernels in the optimised HLO of the ASM loop body (each one is a separate
    launch on the CPU runtime, whose fixed cost dominates a single-shape search)."""
    from jaxshape import fit

    opts = fit.ASMOptions(n_iter=20, tol=0.0)
    text = jax.jit(fit.asm_search).lower(
        pdm, measure, prepared, start, b0, opts).compile().as_text()
    bodies = [c for c in text.split("\n\n") if "while/body" in c and "ROOT %tuple" in c]
    return max((c.count(" fusion(") + c.count(" dot(") for c in bodies), default=0)


def _asm_parts(pdm, prepared, start) -> dict:
    """Per-iteration cost of the pieces of an ASM iteration, each run 20 times in one
    compiled `fori_loop` (so dispatch is amortised, as inside the search)."""
    from jax import lax

    from jaxshape.geometry import contour_normals
    from jaxshape.image._evidence import edges_from_profiles
    from jaxshape.image._fitness import compiled_fitness
    from jaxshape.image._profiles import profiles_along

    fit_fn = compiled_fitness(True, N_SAMPLES, 1.0, False, None)
    X0 = start.apply(pdm.mean)
    # The image is an argument of each loop (as in the search), not a baked-in constant.
    im = (prepared.grey[0], prepared.edges[0])

    def profiles(X, grey):
        # (K, N), sampled as the search samples them
        return profiles_along(grey, X, contour_normals(X, True, None), N_SAMPLES, 1.0)

    # The profiles come from the loop's carry, as in the search: here the start's own,
    # sampled once (profiles along a constant ramp would tie every change).
    profile0 = profiles(X0, im[0])

    def movement(X, im):
        return edges_from_profiles(profile0 + (X[:, 0] - X0[:, 0]),
                                   contour_normals(X, True, None), jnp.float32(1.0),
                                   jnp.float32(0.0), polarity=0).movement

    def mean_row(v):
        return jnp.broadcast_to(jnp.mean(v, axis=0)[:, None], (N_LANDMARKS, 2))

    parts = {
        "empty loop": lambda X, im: jnp.zeros_like(X),
        "normals": lambda X, im: contour_normals(X, True, None),
        "normals and profiles": lambda X, im: mean_row(profiles(X, im[0])),
        "strongest edge of each profile": movement,
        "shape: project, constrain, instance": lambda X, im: pdm.from_params(
            pdm.constrain(pdm.to_params(X))),
        "fitness of one instance (the search scores them after its loop)": lambda X, im: (
            jnp.broadcast_to(fit_fn(im[1], X, jnp.float32(5.0), 1.0), X.shape)),
    }
    out = {}
    for name, step in parts.items():
        def loop(X, im, step=step):
            return lax.fori_loop(0, 20, lambda i, X: X + 1e-3 * step(X, im), X)

        out[name] = _common.time_call(jax.jit(loop), X0, im, repeats=7,
                                      inner=50)["median_s"] / 20
    batch = jnp.broadcast_to(X0, (20,) + X0.shape)
    out["fitness of 20 instances in one call, per instance"] = _common.time_call(
        fit_fn, im[1], batch, jnp.float32(5.0), 1.0, repeats=7, inner=50)["median_s"] / 20
    return out


def ms(s: float) -> str:
    return f"{1e3 * s:.2f}"


def main():
    p = _common.parser(__doc__.splitlines()[0])
    p.add_argument("--child", metavar="PATH", help=argparse_hidden())
    p.add_argument("--sizes", help="comma-separated population sizes")
    args = p.parse_args()
    sizes = ([int(s) for s in args.sizes.split(",")] if args.sizes
             else [150, 1_000, 10_000] if args.quick else [150, 1_000, 10_000, 100_000])
    if args.child:
        child_main(args.child, sizes, args.seed, args.quick)
        return
    key = jax.random.key(args.seed)

    edges, shapes, _ = workload(key, 512)
    agree = float(np.max(np.abs(np.asarray(image.fitness(edges, shapes))
                                - numpy_fitness(np.asarray(edges), np.asarray(shapes)))))

    here = measure_jax(sizes, key, args.quick)
    numpy_rows = {}
    for n in sizes:
        edges, shapes, _ = workload(key, n)
        e_np, s_np = np.asarray(edges), np.asarray(shapes)
        reps = 1 if n >= 100_000 else 3 if (args.quick or n >= 10_000) else 7
        numpy_rows[n] = time_numpy(numpy_fitness, e_np, s_np, repeats=reps)
    flagged = run_flagged(sizes, args.seed, args.quick)

    gps = here["gathers_per_s"]
    samples = N_LANDMARKS * N_SAMPLES
    rows = []
    for n in sizes:
        r = here["sizes"][str(n)]
        t_np = numpy_rows[n]["median_s"]
        rows.append([f"{n:,}", ms(r["public_median_s"]), ms(r["in_jit_median_s"]),
                     f"{n / r['public_median_s']:,.0f}", ms(t_np), f"{n / t_np:,.0f}",
                     f"{t_np / r['public_median_s']:.1f}", f"{r['compile_s']:.2f}",
                     ms(4 * n * samples / gps)])
    print(f"fitness: P shapes x {N_LANDMARKS} landmarks x {N_SAMPLES} samples on a "
          f"{SIZE[1]}x{SIZE[0]} edge image; medians of warm calls; jax {jax.__version__}, "
          f"{os.cpu_count()} CPUs, XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")
    print(_common.table(rows, [
        "shapes", "JAX ms", "JAX in jit ms", "JAX evals/s", "NumPy ms", "NumPy evals/s",
        "JAX / NumPy", "compile s", "4-gather bound ms"]))
    print(f"random-gather limit: {gps / 1e9:.2f} G float32 gathers/s "
          f"(a bilinear sample is 4 of them; here it is one windowed gather)")
    print(f"NumPy reference vs JAX on 512 shapes: max |difference| {agree:.1e}")
    nv = here["naive_10000"]
    print(f"straightforward jit(vmap) at 10,000 shapes, as installed: {ms(nv['median_s'])} ms "
          f"({nv['ynn_fusions']} YNN fusions in its optimised HLO; ours: "
          f"{here['ours_ynn_fusions']})")
    if flagged:
        frows = []
        for n in sizes:
            a, b = here["sizes"][str(n)], flagged["sizes"][str(n)]
            frows.append([f"{n:,}", ms(a["public_median_s"]), ms(b["public_median_s"]),
                          ms(b["in_jit_median_s"])])
        print(f"with XLA_FLAGS={FLAG} (subprocess):")
        print(_common.table(frows, ["shapes", "as installed ms", "flag ms", "flag in jit ms"]))
        fn = flagged["naive_10000"]
        print(f"straightforward jit(vmap) at 10,000 shapes with the flag: {ms(fn['median_s'])} ms; "
              f"gather limit there {flagged['gathers_per_s'] / 1e9:.2f} G/s")

    asm_t = measure_asm(key)
    print(f"ASM, one shape ({asm_t['n_landmarks']} landmarks, t = {asm_t['n_modes']}, "
          f"{asm_t['n_samples']} samples): one jitted iteration "
          f"{1e6 * asm_t['one_iteration']['median_s']:.0f} µs; a whole 20-iteration search in "
          f"one compiled call {1e3 * asm_t['search_20_iterations']['median_s']:.3f} ms "
          f"(goal <= 0.5 ms); through the checked fit.asm "
          f"{1e3 * asm_t['asm_20_iterations_checked']['median_s']:.3f} ms")
    print(f"  the same search without the fitness history (history=False, only the last "
          f"instance scored): {1e3 * asm_t['search_20_iterations_no_history']['median_s']:.3f} "
          f"ms")
    print(f"  {asm_t['kernels_per_iteration']} fused kernels per iteration of the compiled "
          f"loop; per-iteration cost of its pieces (each in a 20-step compiled loop):")
    for name, t in asm_t["parts_per_iteration_s"].items():
        print(f"    {name}: {1e6 * t:.1f} µs")
    pe = asm_t["population_edges_s"]
    print(f"  strongest edges of a population (50 instances in one jit(vmap)): windowed "
          f"gather {ms(pe['window'])} ms, two row-pair gathers {ms(pe['row_pairs'])} ms "
          f"({pe['window'] / pe['row_pairs']:.0f}x)")
    per_iter = (asm_t["search_20_iterations"]["median_s"]
                - asm_t["one_iteration"]["median_s"]) / 19
    print(f"  one iteration in the search: {1e6 * per_iter:.0f} µs (the 20-iteration call "
          f"less the 1-iteration call, over 19); fastest 20-iteration call "
          f"{1e3 * asm_t['search_20_iterations']['min_s']:.3f} ms")

    t10 = here["sizes"].get("10000")
    if t10 is not None:
        t_ms = 1e3 * t10["public_median_s"]
        ratio = numpy_rows[10_000]["median_s"] / t10["public_median_s"]
        outcome = (f"outcome: 10,000 shapes in {t_ms:.1f} ms as installed (goal <= 40 ms: "
                   f"{'met' if t_ms <= 40 else 'not met'}), {ratio:.1f}x the chunked NumPy "
                   f"(goal >= 8x: {'met' if ratio >= 8 else 'not met'}); gather limit "
                   f"{gps / 1e9:.2f} G/s, so a 4-gather fitness could not beat "
                   f"{1e3 * 4 * 10_000 * samples / gps:.1f} ms here")
    else:
        outcome = "outcome: 10,000 shapes not measured (--sizes)"
    print(outcome)

    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.loglog(sizes, [n / here["sizes"][str(n)]["public_median_s"] for n in sizes], "o-",
                  label="jaxshape (as installed)")
        if flagged:
            ax.loglog(sizes, [n / flagged["sizes"][str(n)]["public_median_s"] for n in sizes],
                      "s--", label="jaxshape (flag)")
        ax.loglog(sizes, [n / numpy_rows[n]["median_s"] for n in sizes], "^-",
                  label="NumPy, chunked")
        ax.set_xlabel("shapes per call")
        ax.set_ylabel("fitness evaluations / s")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")

    _common.write_json(args.json, {
        "experiment": "perf_fitness",
        "params": {"sizes": sizes, "n_landmarks": N_LANDMARKS, "n_samples": N_SAMPLES,
                   "image": SIZE, "seed": args.seed, "quick": args.quick},
        "jax": here, "numpy": {str(k): v for k, v in numpy_rows.items()},
        "flagged": flagged, "numpy_vs_jax_max_abs_diff": agree, "outcome": outcome,
        "asm": asm_t,
        "goals": {"ms_at_10000": 40, "ratio_vs_numpy": 8},
    })


def argparse_hidden():
    import argparse

    return argparse.SUPPRESS


if __name__ == "__main__":
    main()
