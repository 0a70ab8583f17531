r"""The contour fitness function (Heap 1998, §2.2.4 and §5.4, footnote 2), shared by the ASM,
CONDENSATION and the hybrid tracker, and a smooth variant for gradient-based refinement.

The thesis describes the fitness only in words: it "examines image pixels along a line
normal to the contour at each control point and returns a score proportional to the number,
proximity and strength of edges found" (§2.2.4; §5.4 fn. 2), deferring details to its
reference [32]. Our exact reading, with `S` the edge-strength image (`edge_image`: gradient
magnitude saturated to `[0, 1]`, 1 = "full strength"):

$$F(\mathbf{X}) = \frac{1}{N} \sum_{i=1}^{N} \max_{k} \; S^+(\mathbf{X}_i + d_k \mathbf{n}_i)
\, g(d_k), \qquad g(d) = e^{-d^2 / 2\sigma^2}, \quad d_k = \left(k - \tfrac{K-1}{2}\right)
\Delta,$$

`k = 0..K-1` (`K = n_samples` samples at `spacing` Δ, reaching `L = (K-1)Δ/2` either side of
the landmark), `n_i` the unit normal at landmark `i` (`jaxshape.geometry.contour_normals`),
`S^+ = max(S, 0)` bilinearly interpolated and clamped at the image border. Each normal
contributes its best edge, its strength discounted by a Gaussian of its distance from the
landmark (*strength* and *proximity*); a normal with no edge contributes 0, so the sum grows
with the *number* of normals that find one. Dividing by `N` makes `F = 1` exactly when a
full-strength edge lies under every landmark (for odd `K`, which samples `d = 0`), and 0 on
a blank image. Taking the best edge per normal, rather than summing every edge along it,
keeps background clutter from outscoring the object's own boundary.

Speed. XLA on CPU (jax 0.10) hands floating-point reductions to a YNNPACK fusion that stops
the gathers fusing with them, so a plain `max(axis=-1)` over the samples costs about ten
times as much (`benchmarks/perf_fitness.py`). Here the maximum runs on the samples' int32
bit patterns — for non-negative floats the same order, so the same result, and an integer
reduction XLA fuses with the gathers; the reduction's initial value 0 is what gives `S^+`.
Each bilinear sample reads its four texels from a `PackedImage` with one windowed gather,
and the image is padded (by `2L + 2`) so only each landmark — not each of its `K` samples —
needs clamping to the image (and shifting into the padded frame): a landmark off the image
is first moved to within `L` of it along the offending axis, which leaves every sample's
clamped value unchanged. A landmark with a NaN or infinite coordinate gets a NaN score by
OR-ing a NaN's bits into its maximum while still an integer, which costs nothing and keeps
the check out of the (unfused) final mean. Measured by `benchmarks/perf_fitness.py`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float

from .._validation import ArrayIn, as_float_array, check_finite, check_positive_float, is_tracer
from ..geometry import contour_normals
from ..geometry.internal import check_parts
from ._profiles import (
    PackedImage,
    as_packed,
    check_image,
    check_profile_args,
    half_length,
    margin_for,
    sample_padded,
    within_reach,
)

_NAN_BITS = 0x7FC00000  # a quiet NaN's bit pattern


def _samples(packed: PackedImage, shapes: Array, sigma, closed: bool, n_samples: int, spacing,
             parts=None):
    """`S(X_i + d_k n_i) g(d_k)`, shape `(B, N, K)`, for shapes `(B, N, 2)`; and a `(B, N)`
    term that is 0 for a finite landmark and NaN otherwise."""
    x, y = shapes[..., 0], shapes[..., 1]
    # OR-ed into each landmark's score bits, this makes a shape with a NaN or infinite
    # landmark score NaN (clamping alone would turn an infinite one into a finite score).
    poison = jnp.where(jnp.isfinite(x) & jnp.isfinite(y), 0, _NAN_BITS)
    normals = contour_normals(shapes, closed, parts)
    nx, ny = normals[..., 0], normals[..., 1]
    offsets = (np.arange(n_samples, dtype=np.float32) - (n_samples - 1) / 2) * np.float32(spacing)
    d = jnp.asarray(offsets)
    proximity = jnp.exp(-0.5 * jnp.square(d / sigma))
    # Clamp (and shift into the padded frame) the landmark, not the samples, where the margin
    # allows (see the module docstring).
    x, y, clamp = within_reach(packed, x, y, n_samples, spacing)
    px = x[..., None] + d * nx[..., None]
    py = y[..., None] + d * ny[..., None]
    return sample_padded(packed, px, py, clamp=clamp) * proximity, poison


def _max_nonnegative(values: Array, poison: Array) -> Array:
    """`max(max_k values, 0)` over the last axis, as an int32 reduction (see the module
    docstring): non-negative float32s order like their bit patterns. `poison` (int32 bits,
    0 or a NaN's) is OR-ed in while still in the integer domain, so that XLA keeps it in the
    same fused loop rather than in the (unfused) reduction that follows."""
    bits = lax.bitcast_convert_type(values, jnp.int32)
    return lax.bitcast_convert_type(jnp.max(bits, axis=-1, initial=0) | poison, jnp.float32)


def _fitness_impl(edges, shapes, sigma, temperature, *, closed, n_samples, spacing, smooth,
                  parts=None):
    packed = as_packed(edges, margin_for(n_samples, spacing))
    batch_shape = shapes.shape[:-2]
    flat = shapes.reshape((-1,) + shapes.shape[-2:]).astype(jnp.float32)
    values, poison = _samples(packed, flat, sigma, closed, n_samples, spacing, parts)
    if smooth:
        values = jnp.maximum(values, 0.0)
        weights = jax.nn.softmax(values / temperature, axis=-1)
        best = jnp.sum(weights * values, axis=-1)
        best = jnp.where(poison == 0, best, jnp.nan)
    else:
        best = _max_nonnegative(values, poison)
    return jnp.mean(best, axis=-1).reshape(batch_shape)


def compiled_fitness(closed: bool, n_samples: int, spacing: float, smooth: bool, parts=None):
    """The jitted fitness for one set of static options: `f(edges, shapes, sigma,
    temperature)`. One function object per option set, so calls with the same options hit
    one compilation cache (and dispatch without keyword arguments, the fast path)."""
    return _compiled(bool(closed), int(n_samples), float(spacing), bool(smooth), parts)


@functools.cache
def _compiled(closed, n_samples, spacing, smooth, parts):
    return jax.jit(functools.partial(
        _fitness_impl, closed=closed, n_samples=n_samples, spacing=spacing, smooth=smooth,
        parts=parts,
    ))


def _check_shapes(shapes):
    """Shapes `(..., N, 2)` as a float JAX array. The finiteness of JAX arrays is checked on
    the result instead (`_run`): a separate pass over them would cost more than it saves."""
    if not isinstance(shapes, jax.Array):
        shapes = as_float_array(shapes, "shapes")
        check_finite(shapes, "shapes")
    elif not jnp.issubdtype(shapes.dtype, jnp.floating):
        shapes = shapes.astype(jnp.float32)
    if shapes.ndim < 2 or shapes.shape[-1] != 2:
        raise ValueError(
            f"shapes: expected shapes of shape (N, 2) or (..., N, 2), got {tuple(shapes.shape)}"
        )
    if shapes.shape[-2] < 1:
        raise ValueError(f"shapes: expected at least one landmark, got {tuple(shapes.shape)}")
    return shapes


def _run(edges, shapes, closed, n_samples, spacing, sigma, temperature, smooth, parts=None):
    edges = check_image(edges, "edges")
    shapes = _check_shapes(shapes)
    if not closed and shapes.shape[-2] < 2:
        raise ValueError(
            f"shapes: an open contour needs at least 2 landmarks, got {tuple(shapes.shape)}"
        )
    parts = check_parts(parts, shapes.shape[-2])
    n_samples, spacing = check_profile_args(n_samples, spacing)
    if is_tracer(spacing):
        raise ValueError("spacing: expected a Python number (it sets array sizes), got a tracer")
    if sigma is None:
        sigma = half_length(n_samples, spacing) / 2
    elif not is_tracer(sigma):
        sigma = check_positive_float(sigma, "sigma")
    if not is_tracer(temperature):
        temperature = check_positive_float(temperature, "temperature")
    fn = compiled_fitness(bool(closed), n_samples, float(spacing), smooth, parts)
    out = fn(edges, shapes, sigma, temperature)
    if isinstance(shapes, jax.Array) and not is_tracer(out):
        # The image was checked finite, so a NaN score means a non-finite landmark.
        if not np.all(np.isfinite(np.asarray(out))):
            raise ValueError(
                "shapes: expected finite values, got NaN or infinite entries (the fitness of "
                "some shape came out NaN)"
            )
    return out


def fitness(
    edges: ArrayIn,
    shapes: ArrayIn,
    *,
    closed: bool = True,
    n_samples: int = 21,
    spacing: float = 1.0,
    sigma: float | Array | None = None,
    parts=None,
) -> Float[Array, "*batch"]:
    r"""The contour fitness of one shape or of many (Heap 1998, §2.2.4; §5.4, footnote 2).

    $F(\mathbf{X}) = \frac{1}{N}\sum_i \max_k S^+(\mathbf{X}_i + d_k\mathbf{n}_i)\,
    e^{-d_k^2/2\sigma^2}$: for each landmark, the strongest edge along its normal within
    `±L = ±(K-1)/2 * spacing` px, weighted by a Gaussian of its distance from the landmark,
    averaged over landmarks; 1 = a full-strength edge exactly under every landmark, 0 = no
    edge near any. The module docstring gives the definition in full and our reading of the
    thesis. Compiles once per (number of shapes, landmarks, image size) and options; `sigma`
    may change freely. jit- and vmap-able. Inside `jit` a shape with a NaN or infinite
    landmark scores NaN; called eagerly, such input raises `ValueError` (checked on the
    result, which makes the call wait for it).

    **Arguments:**
    - `edges`: the edge-strength image `S`, `(H, W)` (from `edge_image`), or it packed with
      `pack_image` (pack once per frame when scoring many populations on one image).
    - `shapes`: `(N, 2)` one shape, or `(..., N, 2)` a population (e.g. `(P, N, 2)`).
    - `closed`: whether the contours are closed (for the normals at the ends).
    - `parts`: optional static `(start, stop)` landmark ranges, each a contour of its own
      (`jaxshape.geometry.contour_normals`), e.g. a lamp drawn as four outlines.
    - `n_samples`: `K`, samples per normal (static; odd, so that `d = 0` is sampled).
    - `spacing`: distance between samples in px (static).
    - `sigma`: the proximity weight's standard deviation in px; default `L / 2`, so an edge at
      the end of the normal counts `e^{-2} ≈ 0.14` of one under the landmark.

    **Returns:** the fitness, shape `shapes.shape[:-2]` (a scalar for one shape).
    """
    return _run(edges, shapes, closed, n_samples, spacing, sigma, 1.0, smooth=False, parts=parts)


def smooth_fitness(
    edges: ArrayIn,
    shapes: ArrayIn,
    *,
    closed: bool = True,
    n_samples: int = 21,
    spacing: float = 1.0,
    sigma: float | Array | None = None,
    temperature: float | Array = 0.05,
    parts=None,
) -> Float[Array, "*batch"]:
    r"""A differentiable fitness for gradient-based refinement: `fitness` with the maximum
    along each normal replaced by a soft-max.

    $F_\tau(\mathbf{X}) = \frac{1}{N}\sum_i \sum_k w_{ik} v_{ik}$,
    $v_{ik} = S^+(\mathbf{X}_i + d_k\mathbf{n}_i)\, e^{-d_k^2/2\sigma^2}$,
    $w_{ik} = \mathrm{softmax}_k(v_{ik} / \tau)$: a weighted mean of each normal's samples
    that tends to `fitness` as `temperature` τ → 0 and never exceeds it. Its gradient with
    respect to the landmarks (through the sample positions and the normals) is what
    `jax.grad` gives; it is continuous except where a sample crosses a pixel boundary (the
    bilinear surface has creases there). Same arguments as `fitness` (including `parts`), plus
    `temperature`.
    """
    return _run(edges, shapes, closed, n_samples, spacing, sigma, temperature, smooth=True,
                parts=parts)
