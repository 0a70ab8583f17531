"""Model accuracy and specificity (Heap 1998, §4.4.1, eqs 4.8-4.10) and variance captured
(§3.4.1, Fig 3.6)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_key, check_points, check_positive_float, check_positive_int
from ..geometry import align_shapes
from ..models import PDM, AbstractShapeModel
from ._nearest import nearest_neighbours


class Accuracy(eqx.Module):
    """`percent` is D̂ (eq. 4.9); `displacement` is D (eq. 4.8, model-frame units);
    `model_size` the mean height of the test shapes; `per_shape` each shape's mean landmark
    displacement."""

    percent: Float[Array, ""]
    displacement: Float[Array, ""]
    model_size: Float[Array, ""]
    per_shape: Float[Array, " L"]


class Specificity(eqx.Module):
    """`error` is the `percentile`-th percentile of the distances `t_e` (eq. 4.10) from
    constrained random points to the nearest ground-truth shape, in global PCA space;
    `distances` are all the `t_e`; `constrained` the constrained points `b'_e`."""

    error: Float[Array, ""]
    distances: Float[Array, " L"]
    constrained: Float[Array, "L t"]


def _height(shapes):
    y = shapes[..., 1]
    return jnp.max(y, axis=-1) - jnp.min(y, axis=-1)


ALIGN_MODES = ("mean", "fit", "none")


def accuracy(model: AbstractShapeModel, test_shapes: ArrayIn, *, align: str = "mean") -> Accuracy:
    """Model accuracy: how far constraining moves *valid* unseen shapes (§4.4.1).

    Each test shape is put into the model frame ("ensure they are correctly aligned"),
    constrained (`model.project`) and its mean landmark displacement taken (eq. 4.8); D̂
    expresses the average as a percentage of the average model size, the height
    `max_i y_i - min_i y_i` of the aligned test shapes (eq. 4.9).

    **Arguments:**
    - `align`: how test shapes enter the model frame. `"mean"` (default): aligned onto the
      model's mean with the model's alignment weights and projected into its tangent space,
      exactly as `geometry.procrustes` placed the training shapes; `"fit"`: the pose of
      `model.fit_points` (iterated align-project-constrain); `"none"`: taken as aligned.
    """
    test_shapes = check_points(
        test_shapes, "test_shapes", rank=3, dims=(model.n_dims,), n_landmarks=model.n_landmarks
    )
    if align not in ALIGN_MODES:
        raise ValueError(f"align: expected one of {ALIGN_MODES}, got {align!r}")
    return _accuracy(model, test_shapes, align)


@eqx.filter_jit
def _accuracy(model, shapes, align):
    if align == "mean":
        shapes, _ = align_shapes(shapes, model.mean, model.alignment_weights, True)
    elif align == "fit":
        poses = jax.vmap(lambda x: model.fit_points(x)[1])(shapes)
        shapes = jax.vmap(lambda p, x: p.inverse().apply(x))(poses, shapes)
    projected = jax.vmap(model.project)(shapes)
    per_shape = jnp.mean(jnp.linalg.norm(projected - shapes, axis=-1), axis=-1)
    d = jnp.mean(per_shape)
    size = jnp.mean(_height(shapes))
    return Accuracy(100.0 * d / size, d, size, per_shape)


_align_tangent = jax.jit(lambda x, mean, w: align_shapes(x, mean, w, True))


def global_space(model: AbstractShapeModel) -> PDM:
    """The global PCA space a model's specificity is measured in: the model itself for a
    PDM, else the linear PDM it is built on (the protocol's `model.linear_space`)."""
    space = model.linear_space
    if space is not None:
        return space
    raise ValueError(
        f"model: {type(model).__name__} has no global PCA space; pass space=PDM.fit(...)"
    )


def specificity(
    key,
    model: AbstractShapeModel,
    truth: ArrayIn,
    *,
    space: PDM | None = None,
    n_samples: int = 10_000,
    extent: float = 3.0,
    percentile: float = 90.0,
    align: bool = True,
    chunk_size: int = 1024,
) -> Specificity:
    """Model specificity error (§4.4.1, eq. 4.10): how far constrained random shapes lie
    from the nearest valid shape.

    1. Draw `n_samples` *entirely random* points `b_e` of the global PCA space, uniformly in
       the box `±extent √λ_j` of its modes (the thesis does not say how; this box covers
       the linear PDM's own valid region).
    2. Map each to a shape, constrain it under `model` (`model.project`; first aligned into
       the model's own frame, and back, when the model was aligned differently from the
       space, e.g. a hybrid PDM aligned on its Cartesian landmarks), map back: `b'_e`.
    3. Project the ground-truth shapes (aligned onto the space's mean) into the same space:
       `c_j`; `t_e = min_j |b'_e - c_j|` over all of them in one chunked pass.
    4. The error is the `percentile`-th percentile of `t_e` (90th, to avoid outliers).

    **Arguments:**
    - `key`: a `jax.random` key.
    - `model`: any shape model with the same landmarks as `space`.
    - `truth`: `(K, N, d)` valid shapes standing for the ground-truth valid shape region.
    - `space`: the global PCA space (default `global_space(model)`).
    - `align`: align the truth onto the space's mean (tangent projection, as in training).
    """
    key = check_key(key)
    space = global_space(model) if space is None else space
    truth = check_points(
        truth, "truth", rank=3, dims=(space.n_dims,), n_landmarks=space.n_landmarks
    )
    if model.n_landmarks != space.n_landmarks:
        raise ValueError(
            f"model: has {model.n_landmarks} landmarks but the space has {space.n_landmarks}"
        )
    n_samples = check_positive_int(n_samples, "n_samples")
    extent = check_positive_float(extent, "extent")
    percentile = check_positive_float(percentile, "percentile", allow_zero=True)
    if percentile > 100:
        raise ValueError(f"percentile: expected a value in [0, 100], got {percentile}")
    if align:
        truth, _ = _align_tangent(truth, space.mean, space.alignment_weights)
    return _specificity(key, model, space, truth, n_samples, extent, percentile, chunk_size)


def same_frame(model: AbstractShapeModel, space: AbstractShapeModel) -> bool:
    """Whether two models put shapes into the same frame (same mean, same alignment
    weights), decided eagerly so the compiled code has no branch."""
    if model is space:
        return True
    wm, ws = model.alignment_weights, space.alignment_weights
    if (wm is None) != (ws is None) or (wm is not None and not np.allclose(wm, ws)):
        return False
    return bool(np.allclose(np.asarray(model.mean), np.asarray(space.mean), atol=1e-4))


def project_in_model_frame(model: AbstractShapeModel, x):
    """The nearest valid shape to `x` under `model` when `x` is in another frame: `x` is
    aligned into the model's frame (`model.align`), projected, and mapped back."""
    y, pose = model.align(x)
    return pose.inverse().apply(model.project(y))


@eqx.filter_jit
def _specificity_run(key, model, space, truth, n_samples, extent, chunk_size, in_frame):
    # one compiled function at module level: calls with the same sizes reuse it
    project = model.project if in_frame else (lambda x: project_in_model_frame(model, x))
    u = jax.random.uniform(key, (n_samples, space.n_params), minval=-1.0, maxval=1.0)
    b = u * extent * space.sd
    shapes = jax.vmap(space.from_params)(b)
    batch = min(chunk_size, n_samples)
    constrained = jax.lax.map(lambda x: space.to_params(project(x)), shapes, batch_size=batch)
    c = jax.vmap(space.to_params)(truth)
    dist, _ = nearest_neighbours(constrained, c, chunk_size)
    return dist, constrained


def _specificity(key, model, space, truth, n_samples, extent, percentile, chunk_size):
    dist, constrained = _specificity_run(key, model, space, truth, n_samples, extent,
                                         int(chunk_size), same_frame(model, space))
    return Specificity(jnp.percentile(dist, percentile), dist, constrained)


def deviation_spectrum(model: AbstractShapeModel) -> np.ndarray:
    """The variance each of a model's parameters explains, largest first, as NumPy.

    The linear PDM's eigenvalues (all of them, not only the retained modes); for a PRPDM the
    variance each regression level removes followed by the residual's eigenvalues. Models
    with their own reparameterised space (the hybrid PDM) give theirs: the protocol's
    `model.variance_spectrum`.
    """
    eig = model.variance_spectrum
    if eig is None:
        raise ValueError(f"model: {type(model).__name__} exposes no variance spectrum")
    return np.asarray(eig, np.float64)


def variance_captured(
    model: AbstractShapeModel,
    reference: AbstractShapeModel | None = None,
    *,
    measure: str = "variance",
) -> np.ndarray:
    """Cumulative proportion of the total deviation captured against the number of modes
    (Heap 1998, Fig 3.6).

    Entry `m` (for `m = 0 .. K`) is `1 - Σ_j f(λ_j)/Σ_j f(λ_j^ref) + Σ_{j<=m} f(λ_j)/Σ_j f(λ_j^ref)`
    with `λ` the model's `deviation_spectrum`, `λ^ref` the reference's (default: the model
    itself) and `f` the identity (`measure="variance"`, default) or `sqrt` (`measure="sd"`).
    So every curve ends at 1, and a reparameterised model measured against the linear PDM
    starts above zero by the share of the deviation its reparameterisation removed: the
    thesis reads this share off "a lower value for the sum-of-eigenvalues" (58.5% for its lamp
    hybrid PDM), which is why the default compares eigenvalue sums. With `"sd"`, spectra of
    the same data that are not a PCA of it (a PRPDM's) no longer share one total.
    """
    if measure not in ("sd", "variance"):
        raise ValueError(f"measure: expected 'sd' or 'variance', got {measure!r}")
    f = np.sqrt if measure == "sd" else (lambda v: v)
    own = f(np.clip(deviation_spectrum(model), 0, None))
    ref = own if reference is None else f(np.clip(deviation_spectrum(reference), 0, None))
    total = ref.sum()
    start = 1.0 - own.sum() / total
    return start + np.concatenate([[0.0], np.cumsum(own)]) / total


def maximally_non_valid(space: PDM, spec: Specificity, n: int = 5):
    """The `n` constrained random shapes farthest from every ground-truth shape (§4.4.4,
    Fig 4.23: "maximally non-valid" shapes): the worst the model lets through. Returns
    `(shapes (n, N, d), distances (n,))`, worst first."""
    n = check_positive_int(n, "n")
    order = jnp.argsort(-spec.distances)[:n]
    return jax.vmap(space.from_params)(spec.constrained[order]), spec.distances[order]
