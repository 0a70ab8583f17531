"""Set-up shared by fig6_8 and fig6_12: a 3D PDM of the voxel hand, ground-truth motion,
rendered silhouette frames, and the errors of a 3D track (Heap 1998, §6.3-6.5).

The model is a 3D PDM of the template mesh on the generator's hands (`hand3d_vertices` of
every `HAND3D_POSES` pose: the meshes fig6_3 fits, with the fitting error taken out so that
tracking is measured on its own), five modes as in §6.2.7. A sequence is a ground-truth
pose `(u_t, s_t, R_t)` and shape `b_t` per frame; its frames are the posed model's
silhouettes (`render_sequence`), bright on dark, with mild blur and noise. The tracker
measures them with `MEASURE`: 21 samples 1 px apart along each projected normal, looking for
intensity falling outwards, on the unsmoothed frames.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxshape.data import HAND3D_POSES, hand3d_template, hand3d_vertices
from jaxshape.geometry import rotation_matrix_3d
from jaxshape.image import ContourMeasure
from jaxshape.mesh import (
    Track3DState,
    View,
    posed_trajectory,
    render_sequence,
    track3d,
)
from jaxshape.models import PDM

N_MODES = 5
#: The edge search of the 3D tracker on these frames: a bright hand on a dark background.
MEASURE = ContourMeasure(21, 1.0, smooth=0.0, polarity=-1)


class Truth(NamedTuple):
    """Ground-truth motion, leading axis `T` (a `Track3DResult`-like record)."""

    translation: np.ndarray
    scale: np.ndarray
    rotation: np.ndarray
    b: np.ndarray


def hand_model(frequency: int):
    """The template and a 3D PDM of it over every generator pose, centred on the origin."""
    template = hand3d_template(frequency)
    shapes = np.stack([np.asarray(hand3d_vertices(template, pose))
                       for pose in HAND3D_POSES.values()])
    shapes -= shapes.mean(axis=1, keepdims=True)
    return template, PDM.fit(shapes, n_modes=N_MODES)


def motion(n_frames: int, *, shift=(0.0, 0.0, 0.0), turn_deg=0.0, scale=0.0,
           roll_deg=0.0, pitch_deg=0.0, mode_sd=0.0, model=None, start=0.0) -> Truth:
    """A smooth motion over `n_frames`: translation amplitudes `shift` (world units, a
    circle in x-y and a swing in z), in-plane rotation `turn_deg`, relative scale change
    `scale`, out-of-plane rotations about the hand's long axis (`roll_deg`, y) and across it
    (`pitch_deg`, x), shape mode 1 swinging by `mode_sd` standard deviations. Every
    quantity starts at its frame-0 value and moves as `sin(π t / T)` (out and back) or a
    full circle for the translation."""
    t = np.arange(n_frames) / max(n_frames - 1, 1)
    ramp = np.sin(np.pi * t)
    ang = 2 * np.pi * t
    u = np.stack([shift[0] * np.sin(ang), shift[1] * (1 - np.cos(ang)), shift[2] * ramp], 1)
    s = 1.0 + scale * ramp
    rot = np.stack([
        np.asarray(rotation_matrix_3d([1.0, 0.0, 0.0], np.deg2rad(pitch_deg * r + start)))
        @ np.asarray(rotation_matrix_3d([0.0, 1.0, 0.0], np.deg2rad(roll_deg * r)))
        @ np.asarray(rotation_matrix_3d([0.0, 0.0, 1.0], np.deg2rad(turn_deg * r)))
        for r in ramp])
    t_modes = N_MODES if model is None else model.n_params
    b = np.zeros((n_frames, t_modes), np.float32)
    if mode_sd and model is not None:
        b[:, 0] = mode_sd * np.sqrt(float(model.variances[0])) * ramp
    return Truth(u.astype(np.float32), s.astype(np.float32), rot.astype(np.float32), b)


def frames_of(model, topology, truth: Truth, views, shape, *, seed=0, noise=0.02,
              clutter=0) -> np.ndarray:
    """The rendered silhouettes of the true motion."""
    pts = posed_trajectory(model, truth)
    return render_sequence(jax.random.key(seed), np.asarray(pts), topology, views, shape,
                           noise=noise, clutter=clutter, blur=1.0)


def run(model, topology, frames, truth: Truth, views, options, measure=MEASURE):
    """Track from the true frame-0 state (the thesis starts tracking once the hand is under
    the model, §6.4); returns the result, the warm frames per second and the compile time."""
    init = Track3DState.create(truth.translation[0], float(truth.scale[0]), truth.rotation[0],
                               truth.b[0])
    t0 = time.perf_counter()
    result = jax.block_until_ready(track3d(model, topology, frames, init, views, options,
                                           measure=measure))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = jax.block_until_ready(track3d(model, topology, frames, init, views, options,
                                           measure=measure))
    warm = time.perf_counter() - t0
    return result, len(frames) / warm, max(first - warm, 0.0)


def errors(model, result, truth: Truth, view: View) -> dict:
    """Mean and worst errors of a track: the posed vertices in 3D (world units) and in the
    image (px), the translation in the image plane, the rotation (deg), the scale ratio,
    and the shape alone (the unposed model shapes' vertex distance)."""
    got = np.asarray(posed_trajectory(model, result))
    want = np.asarray(posed_trajectory(model, truth))
    d3 = np.linalg.norm(got - want, axis=-1).mean(axis=1)
    proj = jax.vmap(view.project)
    d2 = np.linalg.norm(np.asarray(proj(jnp.asarray(got))) - np.asarray(proj(jnp.asarray(want))),
                        axis=-1).mean(axis=1)
    rel = np.einsum("tij,tkj->tik", np.asarray(result.rotation), truth.rotation)
    rot = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    shape_got = np.asarray(jax.vmap(model.from_params)(result.b))
    shape_want = np.asarray(jax.vmap(model.from_params)(jnp.asarray(truth.b)))
    dshape = np.linalg.norm(shape_got - shape_want, axis=-1).mean(axis=1)
    uv = np.asarray(jax.vmap(view.project_vectors)(result.translation - truth.translation))
    scale_err = np.abs(np.asarray(result.scale) / truth.scale - 1)
    return {
        "vertex_3d_mean": float(d3.mean()), "vertex_3d_max": float(d3.max()),
        "vertex_2d_px_mean": float(d2.mean()), "vertex_2d_px_max": float(d2.max()),
        "translation_px_mean": float(np.linalg.norm(uv, axis=-1).mean()),
        "depth_error_mean": float(np.abs(np.asarray(result.translation)[:, 2]
                                         - truth.translation[:, 2]).mean()),
        "rotation_deg_mean": float(rot.mean()), "rotation_deg_max": float(rot.max()),
        "scale_error_mean": float(scale_err.mean()), "scale_error_max": float(scale_err.max()),
        "shape_mean": float(dshape.mean()),
        "evidence_vertices_mean": float(np.asarray(result.n_evidence).mean()),
    }


def bar_plot(path: str, labels: list[str], values: list[float], ylabel: str) -> None:
    """A bar per run, saved to `path` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.bar(range(len(values)), values)
    ax.set_xticks(range(len(values)), labels, fontsize=6)
    ax.set_ylabel(ylabel)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")
