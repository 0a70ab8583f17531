"""ASM against optimistix refinement: capture range, iterations, time, final error.

Heap 1998 §2.2.3 (ASM), §6.3.2 (weighted / directional updates); refinement is beyond the
thesis. Two scenes:

- **lamp**: the 49-landmark lamp (`jaxshape.data.lamp49`, moderate articulation: a1 in
  60-120°, a2 in -120..-60°, a3 in -30..30°) drawn as four filled outlines on a dark
  background (blur 1 px, noise 0.02), 320x240; a PDM (98% variance) from 300 training
  shapes; the test shapes are unseen.
- **imm**: the IMM hand photos (`../shared/data/imm_hands`; red minus green, contrast
  stretched, halved to 400x300: `imm_frame`); for
  each of the 4 people, a PDM (95% variance) of the other 3 people's 30 hands, searched on
  that person's 10 photos (leave one person out). Errors are reported in full-size pixels.

Each search starts from the mean shape (`b = 0`) at the true pose displaced by a
translation of `d` px in a random direction, or turned by `±a` degrees. A start *converges*
when its final mean landmark error is within a margin (lamp 2 px, imm 6 px) of the model's
own best fit to the true landmarks (`model.fit_points`; the floor no search can beat: the
hand PDM from three people cannot draw the fourth's hand exactly). ASM runs 2 pyramid
levels on the lamp and 1 on the photos (a coarse level's longer reach finds the
neighbouring fingers), at most 30 iterations a level, stopping below 0.2 px of movement. The
capture range is the largest offset up to which every tested offset had >= 90% of starts
converge. All starts of one method and scene run in one compiled, vmapped call; the time
per start is that call's warm wall time divided by the number of starts.
"""

from __future__ import annotations

import math
import time

import _common
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data, fit, image, models
from jaxshape.geometry import Similarity2D

LAMP_PARTS = ((0, 9), (9, 21), (21, 33), (33, 49))
LAMP_RANGES = ((60.0, 120.0), (-120.0, -60.0), (-30.0, 30.0))

METHODS = {
    "asm": dict(kind="asm", weighting="none"),
    "asm_weighted": dict(kind="asm", weighting="weighted"),
    "asm_directional": dict(kind="asm", weighting="directional"),
    "refine_bfgs": dict(kind="refine", energy="fitness", solver="bfgs"),
    "refine_lm": dict(kind="refine", energy="least_squares", solver="levenberg_marquardt"),
}


def _starts(key, poses, offsets_px, offsets_deg, trials):
    """Displaced starting poses: for each offset, `trials` starts (cycling the scenes)."""
    rows = []
    k_dir, k_sign = jax.random.split(key)
    dirs = np.asarray(jax.random.uniform(k_dir, (len(offsets_px) + len(offsets_deg), trials),
                                         maxval=2 * math.pi))
    signs = np.where(np.asarray(jax.random.bernoulli(k_sign, 0.5, dirs.shape)), 1.0, -1.0)
    n = len(poses)
    for i, d in enumerate(offsets_px):
        for j in range(trials):
            rows.append(("px", d, j % n, d * math.cos(dirs[i, j]), d * math.sin(dirs[i, j]), 0.0))
    for i, a in enumerate(offsets_deg):
        for j in range(trials):
            rows.append(("deg", a, j % n, 0.0, 0.0, signs[len(offsets_px) + i, j] * a))
    return rows


def _batch_pose(rows, poses):
    t = np.stack([np.asarray(poses[r[2]].translation) + [r[3], r[4]] for r in rows])
    s = np.array([float(poses[r[2]].scale) for r in rows])
    a = np.array([float(poses[r[2]].angle) + math.radians(r[5]) for r in rows])
    return Similarity2D(jnp.asarray(t, jnp.float32), jnp.asarray(s, jnp.float32),
                        jnp.asarray(a, jnp.float32))


def _run_method(spec, model, frames, scene_of, starts, measure, unit, levels):
    """Final shapes `(S, N, 2)`, iterations `(S,)` and the warm time of one call for all.
    ASM and refinement measure the frames alike (`measure`: the scene's contour)."""
    b0 = jnp.zeros((starts.scale.shape[0], model.n_params), jnp.float32)
    if spec["kind"] == "asm":
        opts = fit.ASMOptions(n_iter=30, weighting=spec["weighting"], tol=0.2)
        prepared = [measure.prepare(f, levels) for f in frames]
        stacked = jax.tree.map(lambda *a: jnp.stack(a), *prepared)

        @eqx.filter_jit
        def call(m, imgs, idx, poses, b):
            def one(i, p, bb):
                img = jax.tree.map(lambda leaf: leaf[i], imgs)
                return fit.asm_search(m, measure, img, p, bb, opts)
            r = jax.vmap(one)(idx, poses, b)
            return r.shape, jnp.sum(r.n_iter, axis=-1)

        args = (model, stacked, jnp.asarray(scene_of), starts, b0)
    else:
        def call(m, frames_, idx, poses, b):
            shapes, steps = [], []
            for k in range(len(frames_)):
                sel = np.nonzero(np.asarray(idx) == k)[0]
                if sel.size == 0:
                    continue
                p = jax.tree.map(lambda leaf, sel=sel: leaf[sel], poses)
                r = fit.refine_many(m, frames_[k], p, b[sel], measure=measure,
                                    energy=spec["energy"], solver=spec["solver"], n_steps=100)
                shapes.append((sel, r.shape))
                steps.append((sel, r.n_steps))
            out = jnp.zeros((idx.shape[0],) + model.mean.shape)
            n = jnp.zeros(idx.shape[0], jnp.int32)
            for (sel, sh), (_, st) in zip(shapes, steps):
                out = out.at[sel].set(sh)
                n = n.at[sel].set(st)
            return out, n

        args = (model, frames, np.asarray(scene_of), starts, b0)
    timing = _common.time_call(call, *args, repeats=1)
    shapes, iters = call(*args)
    return np.asarray(shapes) * unit, np.asarray(iters), timing


def _capture(rows, ok, kind, offsets):
    rates = []
    for d in offsets:
        sel = [i for i, r in enumerate(rows) if r[0] == kind and r[1] == d]
        rates.append(float(np.mean(ok[sel])))
    reach = 0.0
    for d, rate in zip(offsets, rates):
        if rate < 0.9:
            break
        reach = d
    return rates, reach


def _floor(model, truth, unit):
    """Per scene image: the mean landmark error of the model's best fit to the truth."""
    out = []
    for X in truth:
        b, pose = model.fit_points(jnp.asarray(X, jnp.float32))
        out.append(float(np.mean(np.linalg.norm(np.asarray(model.instance(b, pose)) - X, axis=-1))))
    return np.asarray(out) * unit


def lamp_scene(key, quick):
    k_train, k_test, k_pose, k_img = jax.random.split(key, 4)
    train = data.lamp49(k_train, 300, angle_ranges=LAMP_RANGES).shapes
    pdm = models.PDM.fit(train, variance=0.98)
    n_test = 3 if quick else 8
    test = data.lamp49(k_test, n_test, angle_ranges=LAMP_RANGES).shapes
    angles = np.asarray(jax.random.normal(k_pose, (n_test,))) * math.radians(5)
    poses, frames, truth = [], [], []
    for i in range(n_test):
        x, _ = pdm.align(test[i])
        pose = Similarity2D.create((160.0, 150.0), 0.8, float(angles[i]))
        X = pose.apply(x)
        poses.append(pose)
        truth.append(np.asarray(X))
        frames.append(image.render_shape(jax.random.fold_in(k_img, i), X, (240, 320),
                                         blur=1.0, noise=0.02, parts=LAMP_PARTS))
    return dict(name="lamp", model=pdm, frames=frames, poses=poses, truth=np.stack(truth),
                measure=image.ContourMeasure(parts=LAMP_PARTS), unit=1.0, threshold=2.0,
                levels=2,
                floor=_floor(pdm, np.stack(truth), 1.0))


def imm_frame(path):
    """An IMM photo as the search sees it: red minus green (skin against the green-grey
    background; plain grey has too little contrast there), halved to 400x300, stretched so
    its 1st and 99th percentiles are 0 and 1."""
    import cv2

    rgb = cv2.cvtColor(cv2.imread(path), cv2.COLOR_BGR2RGB)
    chan = np.asarray(image.to_channel(rgb, "red_minus_green"), np.float32)
    chan = cv2.resize(chan, (400, 300), interpolation=cv2.INTER_AREA)
    lo, hi = np.percentile(chan, [1, 99])
    return np.clip((chan - lo) / max(hi - lo, 1e-6), 0.0, 1.0).astype(np.float32)


def imm_scenes(quick):
    from jaxshape.io import load_imm_hands

    hands = load_imm_hands()
    people = np.arange(40) // 10
    out = []
    for person in range(1 if quick else 4):
        train = hands.shapes[people != person] / 2
        pdm = models.PDM.fit(jnp.asarray(train, jnp.float32), variance=0.95)
        idx = np.nonzero(people == person)[0][: (3 if quick else 10)]
        frames, poses, truth = [], [], []
        for k in idx:
            frames.append(imm_frame(hands.image_paths[k]))
            X = jnp.asarray(hands.shapes[k] / 2, jnp.float32)
            _, pose = pdm.align(X)
            poses.append(pose.inverse())
            truth.append(np.asarray(X) * 2)
        out.append(dict(name=f"imm_person{person}", model=pdm, frames=frames, poses=poses,
                        truth=np.stack(truth), measure=image.ContourMeasure(closed=False),
                        unit=2.0,
                        threshold=6.0, levels=1, floor=_floor(pdm, np.stack(truth) / 2, 2.0)))
    return out


def run_scene(key, scene, methods, offsets_px, offsets_deg, trials):
    rows = _starts(key, scene["poses"], offsets_px, offsets_deg, trials)
    starts = _batch_pose(rows, scene["poses"])
    scene_of = np.array([r[2] for r in rows])
    truth = scene["truth"][scene_of]
    results = {}
    print(f"  {scene['name']}: best-fit floor {np.median(scene['floor']):.2f} px (median)")
    for name in methods:
        shapes, iters, timing = _run_method(
            METHODS[name], scene["model"], scene["frames"], scene_of, starts, scene["measure"],
            scene["unit"], scene["levels"])
        err = np.mean(np.linalg.norm(shapes - truth, axis=-1), axis=-1)
        ok = err < scene["floor"][scene_of] + scene["threshold"]
        px_rates, px_reach = _capture(rows, ok, "px", offsets_px)
        deg_rates, deg_reach = _capture(rows, ok, "deg", offsets_deg)
        zero = [i for i, r in enumerate(rows) if r[1] == 0 and r[0] == "px"]
        results[name] = {
            "capture_px": px_reach, "capture_deg": deg_reach,
            "rate_px": px_rates, "rate_deg": deg_rates,
            "median_error_converged": float(np.median(err[ok])) if ok.any() else None,
            "median_error_from_true_pose": float(np.median(err[zero])),
            "median_floor": float(np.median(scene["floor"])),
            "median_iterations": float(np.median(iters)),
            "time_per_start_ms": 1e3 * timing["median_s"] / len(rows),
            "first_call_s": timing["first_call_s"], "starts": len(rows),
        }
        r = results[name]
        print(f"  {scene['name']:13s} {name:16s} capture {r['capture_px']:4.0f} px "
              f"{r['capture_deg']:4.0f}°  error@0 {r['median_error_from_true_pose']:5.2f} px  "
              f"iters {r['median_iterations']:5.1f}  {r['time_per_start_ms']:7.2f} ms/start")
    return results


def main():
    p = _common.parser(__doc__.splitlines()[0])
    p.add_argument("--methods", nargs="+", choices=list(METHODS), help="a subset to run")
    args = p.parse_args()
    key = jax.random.key(args.seed)
    quick = args.quick
    offsets_px = [0, 4, 8] if quick else [0, 2, 4, 6, 8, 10, 12, 15, 20]
    offsets_deg = [5, 10] if quick else [5, 10, 15, 20, 25, 30]
    trials = 3 if quick else 16
    methods = [m for m in METHODS if m in (args.methods or METHODS)]
    t0 = time.perf_counter()
    out = {"offsets_px": offsets_px, "offsets_deg": offsets_deg, "trials": trials,
           "scenes": {}}
    k_lamp, k_starts = jax.random.split(key)
    scenes = [lamp_scene(k_lamp, quick)]
    try:
        scenes += imm_scenes(quick)
    except FileNotFoundError as e:
        print(f"  IMM hands skipped: {e}")
        out["imm_skipped"] = str(e)
    for scene in scenes:
        out["scenes"][scene["name"]] = run_scene(
            jax.random.fold_in(k_starts, len(out["scenes"])), scene, methods, offsets_px,
            offsets_deg, trials)
    names = [s for s in out["scenes"] if s.startswith("imm")]
    if names:
        out["imm_mean"] = {
            m: {k: float(np.mean([out["scenes"][s][m][k] for s in names]))
                for k in ("capture_px", "capture_deg", "median_error_from_true_pose",
                          "time_per_start_ms", "median_iterations")}
            for m in methods}
        print("  IMM, mean over the 4 left-out people:")
        for m, r in out["imm_mean"].items():
            print(f"    {m:16s} capture {r['capture_px']:5.1f} px {r['capture_deg']:5.1f}°  "
                  f"error@0 {r['median_error_from_true_pose']:5.2f} px  "
                  f"{r['time_per_start_ms']:7.2f} ms/start")
    out["total_s"] = time.perf_counter() - t0
    if args.plot:
        _plot(out, args.plot)
    _common.write_json(args.json, out)


def _plot(out, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxshape.viz import save_figure

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for name, r in out["scenes"]["lamp"].items():
        axes[0].plot(out["offsets_px"], r["rate_px"], marker="o", label=name)
        axes[1].plot(out["offsets_deg"], r["rate_deg"], marker="o", label=name)
    axes[0].set(xlabel="initial offset (px)", ylabel="fraction converged", title="lamp")
    axes[1].set(xlabel="initial rotation (degrees)", title="lamp")
    axes[0].axhline(0.9, color="grey", lw=0.5)
    axes[1].axhline(0.9, color="grey", lw=0.5)
    axes[1].legend(fontsize=8)
    save_figure(fig, path)


if __name__ == "__main__":
    main()
