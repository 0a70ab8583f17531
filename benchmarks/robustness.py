"""Robustness: bad inputs rejected with a clear error, faults survived, frames
tracked without NaN.

1. **Bad inputs.** Every case of `_bad_inputs.py` (one public entry point called with one
   thing wrong, command line included) is tried; a case counts as rejected clearly when it
   raises `ValueError` naming the argument with what was expected and what came (the command
   line: exit code 1 and a message naming the option).
2. **Faults.** A 16-landmark ellipse PDM tracks a rendered ellipse (96 x 128 frames) through
   four hostile sequences of 80 frames: blank frames, saturated frames, a bar occluding half
   the object, and the object leaving through one edge and coming back through the other.
   Trackers: CONDENSATION as the thesis has it, CONDENSATION with `reseed=0.05,
   confine=True` (5% of the particles drawn afresh over the frame each frame, the population
   kept in the frame), the hybrid tracker with the same options, and ASM tracking. Per run:
   frames with a non-finite estimate, and whether the tracker is back on the object (the
   median centre error over the last 10 frames under 3 px).
3. **Long run.** The four sequences repeated, streamed through `track.run_stream` (chunks of
   the sequence length) with the reseeding tracker: frames with a non-finite estimate, and
   the estimate's extent (it must stay in the frame).

Usage: python benchmarks/robustness.py [--quick] [--json PATH] [--plot PATH]
"""

from __future__ import annotations

import collections
import time

import _bad_inputs
import _common
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import fit, geometry, image, models, track

SIZE = (96, 128)
T = 80
N_LANDMARKS = 16
HOME = (60.0, 48.0)


def ellipse_pdm():
    th = np.linspace(0, 2 * np.pi, N_LANDMARKS, endpoint=False)
    axes = np.random.default_rng(0).uniform(8, 13, (30, 2))
    shapes = np.stack([np.stack([a * np.cos(th), -b * np.sin(th)], -1) for a, b in axes])
    pdm = models.PDM.fit(shapes.astype(np.float32), n_modes=2)
    target = np.stack([12.0 * np.cos(th), -9.0 * np.sin(th)], -1).astype(np.float32)
    return pdm, pdm.to_params(jnp.asarray(target))


def scenarios(pdm, b):
    """`{name: (frames (T, H, W), truth centre x (T,), visible (T,))}`."""
    outline = pdm.from_params(b)

    def render(x, t, bar=False):
        pose = geometry.Similarity2D.create((float(x), HOME[1]), 1.0, 0.1)
        f = np.asarray(image.render_shape(jax.random.key(t), pose.apply(outline), SIZE,
                                          noise=0.02))
        if bar:
            f[:, int(x):int(x) + 20] = 0.5  # a grey bar over the object's right half
        return f

    still = np.full(T, HOME[0])
    out = {}
    frames = np.stack([render(x, t) for t, x in enumerate(still)])
    blank, sat = frames.copy(), frames.copy()
    blank[30:45] = 0.0
    sat[30:45] = 1.0
    gone = np.ones(T, bool)
    gone[30:45] = False
    out["blank frames"] = (blank, still, gone)
    out["saturated frames"] = (sat, still, gone)
    out["occlusion"] = (np.stack([render(x, t, bar=30 <= t < 50) for t, x in enumerate(still)]),
                        still, np.ones(T, bool))
    xs = np.concatenate([np.full(5, 60.0), np.linspace(60, 160, 26), np.full(15, 300.0),
                         np.linspace(-20, 30, 11), np.full(T - 57, 30.0)])
    visible = (xs > 5) & (xs < SIZE[1] - 5)
    out["exit and re-entry"] = (np.stack([render(x, t) for t, x in enumerate(xs)]), xs,
                                visible)
    return out


def trackers(pdm, n_particles):
    dyn = track.FokkerPlanck.untrained(pdm, pose_sd=(1.5, 1.5, 0.02, 0.03))
    measure = image.ContourMeasure(smooth=0.0)
    plain = track.CondensationOptions(likelihood="exponential")
    robust = track.CondensationOptions(likelihood="exponential", reseed=0.05, confine=True,
                                       scale_range=(0.8, 1.25))
    return {
        "CONDENSATION": track.Condensation(pdm, dyn, n_particles, measure=measure,
                                           options=plain),
        "CONDENSATION + reseed": track.Condensation(pdm, dyn, n_particles, measure=measure,
                                                    options=robust),
        "hybrid + reseed": track.hybrid_tracker(pdm, dyn, max(n_particles // 4, 8), budget=16,
                                                measure=measure, options=robust),
        "ASM": None,
    }


def start_population(trk):
    """Every tracker starts near the object's first position, at about its size."""
    return trk.init(jax.random.key(1), HOME, 3.0, scale=(0.9, 1.1), angle=(0.0, 0.2))


def run_tracker(trk, pdm, b, frames, key):
    """The estimated centre `(T, 2)` per frame; `trk=None` is ASM tracking."""
    if trk is None:
        start = geometry.Similarity2D.create(HOME, 1.0, 0.1)
        res = fit.asm_track(pdm, frames, start, b, n_iter=10)
        return np.asarray(res.pose.translation)
    return np.asarray(trk.run(key, frames, start_population(trk)).modal_state[:, :2])


def main():
    p = _common.parser(__doc__.splitlines()[0])
    args = p.parse_args()
    n_particles = 64 if args.quick else 256
    n_long = 320 if args.quick else 4000
    t_start = time.perf_counter()

    # 1. bad inputs
    verdicts = _bad_inputs.run_all()
    per_layer = collections.OrderedDict()
    for case, ok, message in verdicts:
        row = per_layer.setdefault(case.layer, {"tried": 0, "rejected_clearly": 0,
                                                "failures": []})
        row["tried"] += 1
        row["rejected_clearly"] += int(ok)
        if not ok:
            row["failures"].append(f"{case.entry}({case.argument}): {message[:200]}")
    n_bad = sum(r["tried"] for r in per_layer.values())
    n_clear = sum(r["rejected_clearly"] for r in per_layer.values())
    print("Bad inputs (one public entry point, one thing wrong)")
    print(_common.table([[layer, r["tried"], r["rejected_clearly"]] for layer, r in
                         per_layer.items()] + [["all", n_bad, n_clear]],
                        ["layer", "tried", "rejected clearly"]))
    for r in per_layer.values():
        for failure in r["failures"]:
            print("  not clear:", failure)

    # 2. faults
    pdm, b = ellipse_pdm()
    scenes = scenarios(pdm, b)
    trks = trackers(pdm, n_particles)
    faults, curves = {}, {}
    key = jax.random.key(args.seed)
    for scene, (frames, xs, visible) in scenes.items():
        for name, trk in trks.items():
            xy = run_tracker(trk, pdm, b, frames, key)
            err = np.hypot(xy[:, 0] - xs, xy[:, 1] - HOME[1])
            non_finite = int(np.sum(~np.all(np.isfinite(xy), axis=1)))
            back = bool(np.median(err[-10:]) < 3.0) and non_finite == 0
            faults[f"{scene} / {name}"] = {"scene": scene, "tracker": name,
                                           "frames": int(len(xs)), "non_finite": non_finite,
                                           "recovered": back,
                                           "final_error_px": float(np.median(err[-10:]))}
            curves[(scene, name)] = np.where(visible, err, np.nan)
    print("\nFaults (80 frames each; 'back' = median centre error < 3 px over the last 10)")
    names = list(trks)

    def cell(f):
        return (f"{'back' if f['recovered'] else 'lost'} ({f['final_error_px']:.1f} px, "
                f"{f['non_finite']} NaN)")

    print(_common.table([[scene] + [cell(faults[f"{scene} / {n}"]) for n in names]
                         for scene in scenes], ["sequence"] + names))

    # 3. a long run over the hostile sequences, streamed
    chunks = [scenes[s][0] for s in scenes]
    truth = np.concatenate([scenes[s][1] for s in scenes])
    seen = np.concatenate([scenes[s][2] for s in scenes])
    n_chunks = max(1, n_long // T)
    robust = trks["CONDENSATION + reseed"]
    t0 = time.perf_counter()
    long = track.run_stream(robust, jax.random.key(args.seed + 1),
                            (chunks[i % len(chunks)] for i in range(n_chunks)),
                            start_population(robust))
    long_s = time.perf_counter() - t0
    xy = np.asarray(long.modal_state[:, :2])
    reps = -(-n_chunks // len(chunks))
    want = np.tile(truth, reps)[: len(xy)]
    vis = np.tile(seen, reps)[: len(xy)]
    err = np.hypot(xy[:, 0] - want, xy[:, 1] - HOME[1])
    long_result = {
        "frames": int(len(xy)), "non_finite": int(np.sum(~np.isfinite(np.asarray(
            long.modal_state)))),
        "x_range": [float(xy[:, 0].min()), float(xy[:, 0].max())],
        "y_range": [float(xy[:, 1].min()), float(xy[:, 1].max())],
        "visible_within_3px": float(np.mean(err[vis] < 3.0)), "seconds": long_s,
    }
    print(f"\nLong run: {long_result['frames']} frames of the four sequences in turn "
          f"(CONDENSATION + reseed, {n_particles} particles): {long_result['non_finite']} "
          f"non-finite values; estimate x in [{long_result['x_range'][0]:.0f}, "
          f"{long_result['x_range'][1]:.0f}], y in [{long_result['y_range'][0]:.0f}, "
          f"{long_result['y_range'][1]:.0f}] (frame {SIZE[1]} x {SIZE[0]}); "
          f"{long_result['visible_within_3px']:.2f} of visible frames within 3 px; "
          f"{1e3 * long_s / len(xy):.1f} ms/frame")

    runs_nan_free = sum(f["non_finite"] == 0 for f in faults.values())
    recovered = {n: sum(faults[f"{s} / {n}"]["recovered"] for s in scenes) for n in names}
    held = {
        "every_bad_input_rejected_clearly": n_clear == n_bad,
        "no_fault_run_has_nan": runs_nan_free == len(faults),
        "reseeding_recovers_from_every_fault": recovered["CONDENSATION + reseed"] == len(scenes),
        "long_run_finite_and_in_frame": long_result["non_finite"] == 0
        and 0 <= long_result["x_range"][0] and long_result["x_range"][1] <= SIZE[1] - 1
        and 0 <= long_result["y_range"][0] and long_result["y_range"][1] <= SIZE[0] - 1,
    }
    outcome = (f"outcome: {n_clear}/{n_bad} bad inputs rejected clearly; "
               f"{runs_nan_free}/{len(faults)} fault runs without NaN; back on the object "
               f"after the fault in " + ", ".join(f"{n} {recovered[n]}/{len(scenes)}"
                                                  for n in names)
               + f"; {long_result['frames']}-frame hostile run: {long_result['non_finite']} "
               f"non-finite values")
    print(outcome)

    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from jaxshape.viz import save_figure

        fig, axes = plt.subplots(1, len(scenes), figsize=(3.2 * len(scenes), 2.8), sharey=True)
        for ax, scene in zip(axes, scenes):
            for n in names:
                ax.plot(np.minimum(curves[(scene, n)], 60), label=n, lw=1)
            ax.set_title(scene, fontsize=9)
            ax.set_xlabel("frame")
        axes[0].set_ylabel("centre error (px, object visible)")
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        save_figure(fig, args.plot)
    _common.write_json(args.json, {
        "experiment": "robustness",
        "params": {"quick": args.quick, "seed": args.seed, "n_particles": n_particles,
                   "frames_per_sequence": T, "long_run_frames": n_long, "size": SIZE},
        "bad_inputs": {"per_layer": per_layer, "tried": n_bad, "rejected_clearly": n_clear},
        "faults": faults, "long_run": long_result, "held": held, "outcome": outcome,
        "seconds": time.perf_counter() - t_start,
    })


if __name__ == "__main__":
    main()
