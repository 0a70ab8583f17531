"""The hand-tracking set-up shared by the Chapter 5 benchmarks (fig5_5, fig5_6, fig5_8).

Training (§5.4, the steps of `jaxshape.pipeline`): a continuous rendered hand sequence
(`jaxshape.data.hand_training_sequence`, smooth and sudden gesture changes), put through
the automatic pipeline (silhouette -> 100 equally spaced landmarks, `data.hand_shape_set`),
an HPDM of 20 patches on those shapes (global PCA 95% of the variance, overlap 1.5,
nearest-patch constraint), and the Markov transition matrix from the same frames'
consecutive pairs (eqs 5.1-5.2).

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

from jaxshape import data, eval, pipeline, track

N_LANDMARKS = pipeline.N_LANDMARKS
K_PATCHES = pipeline.K_PATCHES


def train(key, n_frames: int, k: int = K_PATCHES) -> dict:
    """The training sequence, its automatic shapes, the HPDM and the sequences (runs of
    consecutive valid frames) the dynamics learn from: shape parameters (`b_sequences`)
    and whole states, pose included (`s_sequences`)."""
    k_seq, k_fit = jax.random.split(key)
    t0 = time.perf_counter()
    seq = data.hand_training_sequence(k_seq, n_frames)
    hs = data.hand_shape_set(seq, N_LANDMARKS)
    t1 = time.perf_counter()
    hpdm = pipeline.fit_hpdm(k_fit, hs.shapes, k)
    t2 = time.perf_counter()
    every = pipeline.parameter_runs(hpdm, hs.shapes, hs.frame_index, min_length=1)
    b = np.concatenate(every)
    runs = [r for r in every if len(r) >= 4]
    states = pipeline.state_runs(hpdm, hs.shapes, hs.frame_index, min_length=4)
    return {"hpdm": hpdm, "shapes": hs.shapes, "frame_index": hs.frame_index, "b": b,
            "b_sequences": runs, "s_sequences": states,
            "n_shapes": int(len(hs.shapes)), "seconds_data": t1 - t0, "seconds_fit": t2 - t1}


def test_sequence(key, n_frames: int, *, kind: str = "test", step: int = 1,
                  jump: float = 1.0) -> dict:
    """An unseen sequence: `kind="test"` the §5.4 one (a sudden change about every 30
    frames; `jump` < 1 makes each that fraction of the full discontinuity), `"typical"` a
    continuous gesture walk (§5.5's 'typical hand movement'); `step=8` the 8x-speed
    version (every eighth frame)."""
    if kind == "test":
        seq = data.hand_test_sequence(key, n_frames, step=step, jump=jump)
    else:
        seq = data.hand_training_sequence(key, n_frames, step=step)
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


def floor_errors(hpdm, s_true, seq) -> np.ndarray:
    """Per-frame contour error (px) of the true states' instances: the model's own floor."""
    oracle = track.shapes_of(hpdm, jnp.asarray(np.nan_to_num(s_true)))
    return errors(np.asarray(oracle), seq)


def errors(shapes, seq, closed: bool = False) -> np.ndarray:
    """Per-frame contour distance (px) of tracked shapes `(T, N, 2)` to the true outlines."""
    return eval.contour_errors(shapes, seq.contours, closed=closed, height=seq.frames.shape[1])


# every tracker starts from the first frame's true state
initial_population = pipeline.initial_population
summary = eval.tracking_summary
