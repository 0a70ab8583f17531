"""`jaxshape demo`: the main job on built-in data, the thesis's Chapters 4-5 end to end.

1. Render a continuous training video of a hand making gestures, with smooth and sudden
   changes (`data.hand_training_sequence`, seeded), and extract its training shapes
   automatically: silhouette, boundary, 100 equally spaced landmarks (§4.4.4).
2. Fit an HPDM (global PCA keeping 95% of the variance, then k-means local PCA patches with
   overlap 1.5; §4.3) and the Markov patch-to-patch dynamics from the consecutive frames
   (eqs 5.1-5.2).
3. Render an unseen test video (another key; a sudden shape change about every 30 frames,
   §5.4) and track it with ASM, Fokker-Planck CONDENSATION, Markov CONDENSATION and the
   hybrid tracker, all from the state fitted to the first frame's silhouette.
4. Score every frame against the renderer's true outline (the symmetric contour distance,
   `eval.contour_distance`) and write to `out`: `tracked.mp4` (the four trackers side by
   side), `test.mp4` (the raw test video, for `jaxshape track`), `shape_space.png`,
   `transition_matrix.png`, `tracking.png`, `hpdm.npz`, `dynamics.npz`, `report.md` and
   `report.json`.
"""

from __future__ import annotations

import json
import os
import time

from tqdm.auto import tqdm

THRESHOLD_PX = 3.0
LABELS = {"asm": "ASM", "fokker-planck": "Fokker-Planck CONDENSATION",
          "markov": "Markov CONDENSATION", "hybrid": "hybrid (CONDENSATION + ASM)"}
FILES = ("report.md", "report.json", "tracked.mp4", "test.mp4", "shape_space.png",
         "transition_matrix.png", "tracking.png", "hpdm.npz", "dynamics.npz")


def sizes(quick: bool) -> dict:
    """The demo's sizes: the full run (about 2 minutes on 2 CPU cores) or `quick` (tests)."""
    if quick:
        return {"n_train": 240, "n_test": 40, "k": 12, "n_particles": 32,
                "hybrid_particles": 16, "hybrid_budget": 8}
    return {"n_train": 800, "n_test": 200, "k": 20, "n_particles": 300,
            "hybrid_particles": 50, "hybrid_budget": 50}


def _fmt(x, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _tiles(frames, records, contours_ok):
    """The four trackers' annotated frames, 2x2, each labelled."""
    import cv2
    import numpy as np

    from .image import annotate

    names = list(records)
    for t, frame in enumerate(frames):
        tiles = []
        for name in names:
            img = annotate(frame, records[name].shapes[t] if contours_ok[name][t] else None)
            cv2.putText(img, f"{LABELS[name]}  {t}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                        (255, 255, 0), 1, cv2.LINE_AA)
            tiles.append(img)
        yield np.concatenate([np.concatenate(tiles[:2], 1), np.concatenate(tiles[2:], 1)], 0)


def run_demo(out: str = "jaxshape-demo", seed: int = 0, quick: bool = False) -> dict:
    """Run the demo (module docstring) and write its files to `out`. Returns the report."""
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    if os.path.exists(out) and not os.path.isdir(out):
        raise ValueError(f"out: expected a folder, got the file {out!r}")

    import jax
    import jax.numpy as jnp
    import numpy as np

    from . import data, eval, io, pipeline, track, viz
    from .image import write_video
    from .io.internal import atomic_write

    t_start = time.perf_counter()
    sz = sizes(quick)
    k_train, k_fit, k_test, k_track = jax.random.split(jax.random.key(seed), 4)
    timings = {}
    steps = tqdm(total=6, desc="jaxshape demo", unit="step")

    def done(name, t0):
        timings[name] = time.perf_counter() - t0
        steps.update()

    t0 = time.perf_counter()
    steps.set_postfix_str("rendering the training video")
    train_seq = data.hand_training_sequence(k_train, sz["n_train"])
    train_set = data.hand_shape_set(train_seq, pipeline.N_LANDMARKS, progress=True)
    done("training data", t0)

    t0 = time.perf_counter()
    steps.set_postfix_str("fitting the HPDM and the Markov dynamics")
    hpdm = pipeline.fit_hpdm(k_fit, train_set.shapes, sz["k"])
    every = pipeline.parameter_runs(hpdm, train_set.shapes, train_set.frame_index, 1)
    runs = [r for r in every if len(r) >= 4]
    markov = pipeline.fit_markov(hpdm, train_set.shapes, train_set.frame_index)
    done("models", t0)

    t0 = time.perf_counter()
    steps.set_postfix_str("rendering the test video")
    test_seq = data.hand_test_sequence(k_test, sz["n_test"])
    test_sil = data.hand_shape_set(test_seq, pipeline.N_LANDMARKS, progress=True).silhouettes
    if not bool(test_sil.valid[0]):
        raise RuntimeError("the first test frame's silhouette was not found")  # pragma: no cover
    s0 = pipeline.initial_state(hpdm, test_sil.landmarks[0])
    frames = jnp.asarray(test_seq.frames, jnp.float32) / 255.0
    done("test data", t0)

    records, results = {}, {}
    keys = dict(zip(pipeline.TRACKERS, jax.random.split(k_track, len(pipeline.TRACKERS))))
    for name in pipeline.TRACKERS:
        steps.set_postfix_str(f"tracking: {LABELS[name]}")
        hybrid = name == "hybrid"
        rec = pipeline.run_tracker(
            name, keys[name], hpdm, frames, s0, markov,
            n_particles=sz["hybrid_particles" if hybrid else "n_particles"],
            budget=sz["hybrid_budget"])
        records[name] = rec
        errs = eval.contour_errors(rec.shapes, test_seq.contours, height=frames.shape[1])
        s = eval.tracking_summary(errs, rec.fitness, test_seq.changes, THRESHOLD_PX)
        s.update({"seconds": rec.seconds, "ms_per_frame": 1e3 * rec.seconds / sz["n_test"],
                  "error_px": [None if not np.isfinite(e) else float(e) for e in errs],
                  "fitness": [float(f) for f in rec.fitness]})
        results[name] = s
    steps.update()

    # the model's own floor: each frame's true silhouette fitted by the HPDM
    valid = np.asarray(test_sil.valid)
    fitted = jax.jit(jax.vmap(lambda x: track.shapes_of(
        hpdm, track.state_vector(*hpdm.fit_points(x)[::-1])[None])[0]))(
        jnp.asarray(np.nan_to_num(test_sil.landmarks), jnp.float32))
    floor = eval.contour_errors(np.where(valid[:, None, None], np.asarray(fitted), np.nan),
                                test_seq.contours, height=frames.shape[1])

    t0 = time.perf_counter()
    steps.set_postfix_str("writing videos, figures and models")
    os.makedirs(out, exist_ok=True)
    finite = {n: np.all(np.isfinite(r.shapes), axis=(1, 2)) for n, r in records.items()}
    write_video(os.path.join(out, "tracked.mp4"), _tiles(test_seq.frames, records, finite),
                fps=25.0)
    write_video(os.path.join(out, "test.mp4"), test_seq.frames, fps=25.0)
    viz.plot_shape_space(hpdm, np.concatenate(every), os.path.join(out, "shape_space.png"))
    viz.plot_transition_matrix(markov.transition, os.path.join(out, "transition_matrix.png"))
    viz.plot_tracking({LABELS[n]: r for n, r in results.items()},
                      os.path.join(out, "tracking.png"), test_seq.changes, THRESHOLD_PX)
    io.save(os.path.join(out, "hpdm.npz"), hpdm)
    io.save(os.path.join(out, "dynamics.npz"), markov)
    done("writing", t0)

    report = {
        "experiment": "Heap (1998) Chapters 4-5: automatic training data, an HPDM and Markov "
        "dynamics, and four trackers on an unseen hand sequence with sudden shape changes",
        "data": f"rendered hand videos (jaxshape.data, seed {seed}): {sz['n_train']} training "
        f"frames, {sz['n_test']} test frames (320x240) with sudden changes at frames "
        f"{[int(c) for c in test_seq.changes]}",
        "seed": seed, "quick": quick, "sizes": sz, "threshold_px": THRESHOLD_PX,
        "training": {"frames": sz["n_train"], "shapes": int(len(train_set.shapes)),
                     "shape_parameters": int(hpdm.n_params), "patches": int(hpdm.k),
                     "training_runs": len(runs)},
        "trackers": results,
        "model_floor_median_px": float(np.nanmedian(floor)),
        "timings_seconds": timings,
        "seconds": time.perf_counter() - t_start,
        "jax_backend": jax.default_backend(),
        "files": list(FILES),
    }
    lines = [
        "# jaxshape demo", "", report["experiment"] + ".", "", "Data: " + report["data"] + ".",
        "", f"Training: {report['training']['shapes']} automatically extracted shapes "
        f"(100 landmarks), an HPDM of {hpdm.k} patches in {hpdm.n_params} global modes, "
        f"Markov dynamics from {len(runs)} runs of consecutive frames.", "",
        f"| tracker | frames within {THRESHOLD_PX:g} px | median error (px) | mean fitness "
        "| changes recovered | ms / frame (compile included) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in results.items():
        lines.append(f"| {LABELS[name]} | {_fmt(r['tracked_fraction'])} | "
                     f"{_fmt(r['median_error_px'])} | {_fmt(r['mean_fitness'], 3)} | "
                     f"{_fmt(r['recovered_fraction'])} | {_fmt(r['ms_per_frame'], 1)} |")
    lines += [
        "", f"Model floor (each frame's true silhouette fitted by the HPDM): median "
        f"{report['model_floor_median_px']:.2f} px. Error: the symmetric contour distance to "
        "the renderer's true outline. Every tracker starts from the HPDM fitted to the first "
        "frame's silhouette.", "",
        "Files: `tracked.mp4` (the four trackers), `test.mp4` (the raw test video), "
        "`shape_space.png`, `transition_matrix.png`, `tracking.png` (per-frame fitness and "
        "error), `hpdm.npz` and `dynamics.npz` (for `jaxshape track`).", "",
        "Timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in timings.items())
        + "; trackers: " + ", ".join(f"{LABELS[n]} {r['seconds']:.1f}"
                                      for n, r in results.items()) + ".", "",
        f"Finished in {report['seconds']:.1f} s on {report['jax_backend']}.", "",
    ]
    with atomic_write(os.path.join(out, "report.json"), "w") as f:
        json.dump(report, f, indent=2)
    with atomic_write(os.path.join(out, "report.md"), "w") as f:
        f.write("\n".join(lines))
    steps.update()
    steps.close()
    print("\n".join(lines))
    print(f"wrote {', '.join(FILES)} to {out}/")
    return report
