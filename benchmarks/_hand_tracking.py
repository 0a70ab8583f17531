"""The hand-tracking set-up shared by the Chapter 5 benchmarks (fig5_5, fig5_6, fig5_8).

Training (§5.4): a continuous rendered hand sequence (`jaxshape.data.hand_training_sequence`,
smooth and sudden gesture changes), put through the automatic pipeline (silhouette -> 100
equally spaced landmarks, `data.hand_shape_set`), an HPDM of 20 patches on those shapes
(global PCA 95% of the variance, overlap 1.5, nearest-patch constraint), and the Markov
transition matrix from the same frames' consecutive pairs (eqs 5.1-5.2).

Test: an unseen sequence from another key. Its ground truth is the renderer's outline
(`HandSequence.contours`); a tracked frame's error is the symmetric mean contour distance
(`jaxshape.eval.contour_distance`, px), which does not count landmarks sliding along the
boundary. The floor of that error is the model's own: the true silhouette's landmarks fitted
by the model (`fit_points`) and scored the same way ("oracle").
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import data, eval, models, track

N_LANDMARKS = 100
K_PATCHES = 20
VARIANCE = 0.95
OVERLAP = 1.5


def train(key, n_frames: int, k: int = K_PATCHES) -> dict:
    """The training sequence, its automatic shapes, the HPDM and the shape-parameter
    sequences (runs of consecutive valid frames) the dynamics learn from."""
    k_seq, k_fit = jax.random.split(key)
    t0 = time.perf_counter()
    seq = data.hand_training_sequence(k_seq, n_frames)
    hs = data.hand_shape_set(seq, N_LANDMARKS)
    t1 = time.perf_counter()
    hpdm = models.HPDM.fit(k_fit, hs.shapes, k, OVERLAP, variance=VARIANCE)
    t2 = time.perf_counter()
    b = np.asarray(jax.vmap(lambda x: hpdm.to_params(hpdm.align(x)[0]))(jnp.asarray(hs.shapes)))
    breaks = np.flatnonzero(np.diff(hs.frame_index) != 1) + 1
    runs = [r for r in np.split(b, breaks) if len(r) >= 4]
    return {"hpdm": hpdm, "shapes": hs.shapes, "b": b, "b_sequences": runs,
            "n_shapes": int(len(hs.shapes)), "seconds_data": t1 - t0, "seconds_fit": t2 - t1}


def test_sequence(key, n_frames: int, *, kind: str = "test", step: int = 1) -> dict:
    """An unseen sequence: `kind="test"` the §5.4 one (a sudden change about every 30
    frames), `"typical"` a continuous gesture walk (§5.5's 'typical hand movement');
    `step=8` the 8x-speed version (every eighth frame)."""
    make = data.hand_test_sequence if kind == "test" else data.hand_training_sequence
    seq = make(key, n_frames, step=step)
    frames = np.asarray(seq.frames, np.float32) / 255.0
    sil = data.hand_shape_set(seq, N_LANDMARKS).silhouettes
    return {"seq": seq, "frames": frames, "silhouettes": sil, "changes": np.asarray(seq.changes)}


def true_states(hpdm, sil) -> np.ndarray:
    """`(T, d)` the model state that best fits each frame's true silhouette landmarks
    (NaN rows where the silhouette failed)."""
    shapes = np.nan_to_num(np.asarray(sil.landmarks, np.float32))

    def one(x):
        b, pose = hpdm.fit_points(x)
        return track.state_vector(pose, b)

    s = np.array(jax.jit(jax.vmap(one))(jnp.asarray(shapes)))
    s[~np.asarray(sil.valid)] = np.nan
    return s


def errors(shapes, seq, closed: bool = False) -> np.ndarray:
    """Per-frame contour distance (px) of tracked shapes `(T, N, 2)` to the true outlines."""
    h = seq.frames.shape[1]
    return np.array([eval.contour_distance(s, c, closed=closed, height=h)
                     for s, c in zip(np.asarray(shapes), seq.contours)])


def initial_population(hpdm, s0, n: int) -> track.Particles:
    """`n` particles at the first frame's true state (every tracker starts from the truth)."""
    s = jnp.broadcast_to(jnp.asarray(s0, jnp.float32), (n, s0.shape[-1]))
    patch = jax.vmap(hpdm.membership)(s[:, track.POSE_DIM:]).astype(jnp.int32)
    return track.particles(s, patch)


def summary(errs, fitness, changes, threshold: float) -> dict:
    rec = eval.recovery_frames(errs, changes, threshold)
    return {"median_error_px": float(np.nanmedian(errs)),
            "mean_error_px": float(np.nanmean(errs)),
            "tracked_fraction": eval.tracked_fraction(errs, threshold),
            "mean_fitness": float(np.nanmean(fitness)),
            "recovery_frames": [None if np.isnan(r) else int(r) for r in rec],
            "recovered_fraction": float(np.mean(np.isfinite(rec))) if len(rec) else None,
            "median_recovery_frames": float(np.nanmedian(rec)) if np.isfinite(rec).any()
            else None}
