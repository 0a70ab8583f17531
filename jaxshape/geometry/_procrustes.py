"""Weighted generalised Procrustes alignment of a shape set (Cootes et al. 1995).

Heap (1998) §2.2.1: "The examples are aligned (translated, rotated and scaled) using a
weighted least-squares algorithm". We follow Cootes, Taylor, Cooper & Graham, *Active Shape
Models - their training and application* (CVIU 61, 1995), §3:

1. start the mean from a reference example, centred and scaled to unit size; keep it as the
   orientation reference `x0`;
2. align every example to the current mean (weighted least squares similarity);
3. re-estimate the mean, then re-normalise it: align it to `x0` by rotation and translation
   only and rescale it to unit size (without this the mean would shrink or drift);
4. repeat until the mean moves by less than `tol`.

With `tangent=True` (the default) each aligned example is then projected into the tangent
space of the mean, `x <- x |x̄|² / (x · x̄)` (Cootes et al. 1995, the Appendix; *Statistical
Models of Appearance*, §4.1.1). At convergence the mean of the aligned examples then *is*
the mean `x̄`, so a model's mean and its alignment frame coincide: a training shape aligned
onto the model's mean again (`align_shapes(..., tangent=True)`) lands exactly where the
model saw it.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import (
    ArrayIn,
    check_points,
    check_positive_float,
    check_positive_int,
    check_weights,
    is_tracer,
)
from ._similarity import AbstractSimilarity, Similarity2D, Similarity3D, estimate_similarity


class ProcrustesResult(eqx.Module):
    """The output of `procrustes`.

    - `aligned`: `(E, N, d)` the examples in the common model frame.
    - `mean`: `(N, d)` their mean, centred at the origin.
    - `poses`: a batched similarity (leading axis E) mapping each *input* shape onto its
      aligned version: `aligned[e] = poses[e].apply(shapes[e])`.
    """

    aligned: Float[Array, "E N d"]
    mean: Float[Array, "N d"]
    poses: AbstractSimilarity


def centroid_size(shape: Float[Array, "N d"], weights: Float[Array, " N"] | None = None):
    """Weighted RMS distance of the landmarks from their weighted centroid."""
    w = jnp.ones(shape.shape[0], shape.dtype) if weights is None else weights.astype(shape.dtype)
    mu = jnp.sum(shape * w[:, None], axis=0) / jnp.sum(w)
    return jnp.sqrt(jnp.sum(w * jnp.sum((shape - mu) ** 2, axis=-1)) / jnp.sum(w))


def _centre_and_normalise(shape, w):
    mu = jnp.sum(shape * w[:, None], axis=0) / jnp.sum(w)
    centred = shape - mu
    size = centroid_size(centred, w)
    return centred / jnp.where(size > 0, size, 1.0)


def _rigid_part(pose):
    """The rotation-only part of a similarity (unit scale, no translation)."""
    if isinstance(pose, Similarity2D):
        return Similarity2D(jnp.zeros_like(pose.translation), jnp.ones_like(pose.scale), pose.angle)
    return Similarity3D(jnp.zeros_like(pose.translation), jnp.ones_like(pose.scale), pose.rotation)


def tangent_scale(
    aligned: Float[Array, "N d"],
    mean: Float[Array, "N d"],
    weights: Float[Array, " N"] | None = None,
) -> Float[Array, ""]:
    """The factor `|x̄|²_w / (x · x̄)_w` that projects an aligned shape into the mean's tangent
    space (both centred at the origin), with the landmark weights of the alignment in the
    inner products so that zero-weight landmarks do not set the scale."""
    w = jnp.ones(mean.shape[0], mean.dtype) if weights is None else weights.astype(mean.dtype)
    dot = jnp.sum(w[:, None] * aligned * mean)
    return jnp.sum(w[:, None] * mean * mean) / jnp.where(dot != 0, dot, 1.0)


def align_shapes(
    shapes: Float[Array, "E N d"],
    target: Float[Array, "N d"],
    weights: Float[Array, " N"] | None = None,
    tangent: bool = False,
) -> tuple[Float[Array, "E N d"], AbstractSimilarity]:
    """Align every shape onto one target shape by weighted least squares similarity, and with
    `tangent=True` project it into the target's tangent space (the target must be centred, as
    a model's mean is). Pure; not validated.

    **Returns:** `(aligned, poses)` with `aligned[e] = poses[e].apply(shapes[e])`.
    """

    def one(x):
        pose = estimate_similarity(x, target, weights)
        if tangent:  # scale about the origin: f (s R x + t)
            f = tangent_scale(pose.apply(x), target, weights)
            pose = eqx.tree_at(lambda q: (q.scale, q.translation), pose,
                               (pose.scale * f, pose.translation * f))
        return pose.apply(x), pose

    return jax.vmap(one)(shapes)


@eqx.filter_jit
def _gpa(shapes, w, reference, tol, max_iter, keep_scale, tangent):
    x0 = _centre_and_normalise(shapes[reference], w)

    def step(mean):
        aligned, _ = align_shapes(shapes, mean, w, tangent)
        new = jnp.mean(aligned, axis=0)
        new = _rigid_part(estimate_similarity(new, x0, w)).apply(new)
        return _centre_and_normalise(new, w)

    def cond(state):
        i, _, delta = state
        return (i < max_iter) & (delta > tol)

    def body(state):
        i, mean, _ = state
        new = step(mean)
        return i + 1, new, jnp.sqrt(jnp.mean(jnp.sum((new - mean) ** 2, axis=-1)))

    inf = jnp.asarray(jnp.inf, shapes.dtype)
    n_iter, mean, _ = jax.lax.while_loop(cond, body, (jnp.asarray(0), x0, inf))
    if keep_scale:
        mean = mean * jnp.mean(jax.vmap(centroid_size, in_axes=(0, None))(shapes, w))
    aligned, poses = align_shapes(shapes, mean, w, tangent)
    if tangent:  # at convergence this equals `mean`; take it exactly, to rounding
        mean = jnp.mean(aligned, axis=0)
    return aligned, mean, poses, n_iter


def procrustes(
    shapes: ArrayIn,
    weights: ArrayIn | None = None,
    *,
    scale: str = "mean",
    tangent: bool = True,
    reference: int = 0,
    tol: float = 1e-6,
    max_iter: int = 100,
) -> ProcrustesResult:
    """Generalised Procrustes alignment of a shape set, weighted per landmark.

    Cootes et al. (1995) §3 as Heap (1998) §2.2.1 uses it: examples are aligned to a mean that
    is re-estimated and re-normalised (orientation of the reference example, fixed size) until
    it converges. Works for 2D and 3D shapes; compiled once per input size.

    **Arguments:**
    - `shapes`: `(E, N, d)` landmark coordinates, `d` in {2, 3}, `E >= 2`.
    - `weights`: optional `(N,)` non-negative landmark weights, e.g. from `landmark_weights`.
    - `scale`: `"mean"` (default) gives the mean the average centroid size of the inputs, so
      the model frame stays in pixels; `"unit"` gives it unit centroid size (Cootes' choice).
    - `tangent`: project the aligned examples into the mean's tangent space (see above).
    - `reference`: index of the example whose orientation fixes the model frame.
    - `tol`: convergence threshold on the RMS movement of the unit-size mean.
    - `max_iter`: iteration cap.

    **Returns:** a `ProcrustesResult` `(aligned, mean, poses)`.
    """
    shapes = check_points(shapes, "shapes", rank=3)
    e, n, _ = shapes.shape
    if e < 2:
        raise ValueError(f"shapes: expected at least 2 examples to align, got {e}")
    w = jnp.ones(n, shapes.dtype) if weights is None else check_weights(weights, "weights", n)
    if scale not in ("mean", "unit"):
        raise ValueError(f"scale: expected 'mean' or 'unit', got {scale!r}")
    if isinstance(reference, bool) or not isinstance(reference, int) or not 0 <= reference < e:
        raise ValueError(f"reference: expected an example index in [0, {e}), got {reference!r}")
    tol = check_positive_float(tol, "tol")
    max_iter = check_positive_int(max_iter, "max_iter")
    _check_spread(shapes, w)
    aligned, mean, poses, _ = _gpa(shapes, w.astype(shapes.dtype), reference, tol, max_iter,
                                   scale == "mean", bool(tangent))
    return ProcrustesResult(aligned, mean, poses)


def _check_spread(shapes, w) -> None:
    """Reject examples whose (weighted) landmarks all sit at one point: such a shape has no
    size or orientation to align, and is almost always a failed annotation or extraction."""
    if is_tracer(shapes) or is_tracer(w):
        return
    x, wn = np.asarray(shapes, np.float64), np.asarray(w, np.float64)
    c = np.einsum("n,end->ed", wn, x) / wn.sum()
    size = np.sqrt(np.einsum("n,en->e", wn, ((x - c[:, None]) ** 2).sum(-1)))
    flat = np.flatnonzero(size <= 1e-9 * max(float(size.max()), 1e-30))
    if flat.size:
        raise ValueError(f"shapes: expected every example's landmarks to be spread out, got "
                         f"example(s) {flat[:10].tolist()} with all (weighted) landmarks at "
                         f"one point")


def landmark_weights(shapes: ArrayIn) -> Float[Array, " N"]:
    """Per-landmark alignment weights from the variance of inter-landmark distances.

    Cootes et al. (1995) eq. 3: `w_k = (Σ_l V_{R_kl})^{-1}`, where `V_{R_kl}` is the variance
    over the training set of the distance between landmarks `k` and `l`. Landmarks that move
    least relative to the others get the most weight. Normalised to mean 1; if no distance
    varies at all every weight is 1.
    """
    shapes = check_points(shapes, "shapes", rank=3)
    if shapes.shape[0] < 2:
        raise ValueError(f"shapes: expected at least 2 examples, got {shapes.shape[0]}")
    diff = shapes[:, :, None, :] - shapes[:, None, :, :]
    dist = jnp.sqrt(jnp.sum(diff * diff, axis=-1) + 1e-30)
    total = jnp.sum(jnp.var(dist, axis=0), axis=1)
    # variances at rounding level (relative to the squared size of the shapes) count as zero
    varies = total > 1e-9 * jnp.mean(dist * dist)
    inv = jnp.where(varies, 1.0 / jnp.where(varies, total, 1.0), 0.0)
    best = jnp.max(inv)
    # a landmark whose distances never vary is as trustworthy as the best one, not infinitely so
    inv = jnp.where(varies, inv, jnp.where(best > 0, best, 1.0))
    return inv / jnp.mean(inv)
