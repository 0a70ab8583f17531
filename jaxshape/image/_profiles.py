"""Bilinear image sampling and grey-level profiles along contour normals (Heap 1998, §2.2.3).

One sampler serves profiles, edge evidence, the fitness function and the ASM search. It
reads the image *packed*: padded by replicating its border (`margin` pixels each side) and
flattened, so a bilinear sample's four texels, `(I[y, x], I[y, x+1])` and `(I[y+1, x],
I[y+1, x+1])`, lie in one window of `cols + 2` consecutive pixels, read by one gather (of
which XLA loads only the four), and samples near (or beyond) the edge need no neighbour
clamping. Sampling is "clamped at the border": a point outside the image takes the value of
the nearest border point, exactly as if its coordinates had been clamped to `[0, W-1] x [0,
H-1]`.

Why one plane and one window. On XLA CPU (jax 0.10) each gather's index arithmetic, and the
clamp XLA puts on every index, stays scalar even where the rest of the loop is vectorised,
so the number of gathers a sample counts: one window needs a quarter of the index work of
four scalar gathers (from four planes, or one plane at four offsets) and half that of two
row pairs, and the plane is a quarter of the memory of a 2x2-neighbourhood layout (for a
320x240 image 0.4 MB, which fits a 512 KB L2 cache; the neighbourhoods' 1.7 MB do
not). `benchmarks/perf_fitness.py` times the fitness and the search (docs/performance.md).

A plain `(H, W)` image is packed on the fly; callers that sample one image many times (an
ASM search, a CONDENSATION frame) pack it once with `pack_image` and pass the `PackedImage`.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float

from .._validation import ArrayIn, as_float_array, check_finite, check_positive_float, is_tracer
from .._validation import check_positive_int as _check_positive_int

# Adding 2^23 to a non-negative float32 below 2^23 leaves its integer part in the mantissa
# bits: a bit cast then turns an integral float into an int32 without the NaN and overflow
# guards XLA emits for a float-to-int conversion (a measurable share of the sampling cost).
_MAGIC = 8388608.0
_MAGIC_BITS = 0x4B000000


class PackedImage(eqx.Module):
    """An image laid out for fast bilinear sampling (see the module docstring).

    **Fields:**
    - `pixels`: `(rows * cols,)` float32, the image padded by `margin` replicated pixels on
      each side (`rows = height + 2 margin`, `cols = width + 2 margin`), row-major.
    - `height`, `width`: the size of the image itself (static).
    - `margin`: the padding (static). Sampling needs no per-sample clamping for points within
      `margin - 1` pixels of the image; the fitness function relies on that.
    """

    pixels: Float[Array, " M"]
    height: int = eqx.field(static=True)
    width: int = eqx.field(static=True)
    margin: int = eqx.field(static=True)

    @property
    def rows(self) -> int:
        return self.height + 2 * self.margin

    @property
    def cols(self) -> int:
        return self.width + 2 * self.margin


def check_image(image, name: str = "image"):
    """An image argument: a `PackedImage` (returned as is) or a 2D array, returned as a finite
    float array of shape `(H, W)` with `H, W >= 1`; anything else raises `ValueError` naming
    the argument."""
    if isinstance(image, PackedImage):
        return image
    x = as_float_array(image, name)
    if x.ndim != 2:
        raise ValueError(
            f"{name}: expected a grey image of shape (H, W), got shape {tuple(x.shape)}"
        )
    if x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"{name}: expected a non-empty image, got shape {tuple(x.shape)}")
    check_finite(x, name)
    return x


@functools.partial(jax.jit, static_argnums=1)
def _pack(image: Float[Array, "H W"], margin: int) -> PackedImage:
    height, width = image.shape
    padded = jnp.pad(image.astype(jnp.float32), margin, mode="edge")
    return PackedImage(padded.reshape(-1), height, width, margin)


def pack_image(image: ArrayIn, *, margin: int = 24) -> PackedImage:
    """Lay an image out for fast bilinear sampling: padded, flattened, one windowed gather
    a sample.

    **Arguments:**
    - `image`: `(H, W)` grey image (float, indexed `[row = y, col = x]`).
    - `margin`: replicated-border padding in pixels (>= 1). The fitness function samples
      without per-sample clamping when `margin >= 2 L + 2`, `L` the half-length of its
      normals (10 px by default, so the default 24 suffices); with less it clamps each sample.

    **Returns:** a `PackedImage` (a pytree: it can be passed into `jit`-compiled code).
    """
    image = check_image(image)
    if isinstance(image, PackedImage):
        return image
    margin = _check_positive_int(margin, "margin")
    return _pack(image, margin)


def as_packed(image, margin: int = 1) -> PackedImage:
    """`image` packed (with `margin`) unless it already is."""
    if isinstance(image, PackedImage):
        return image
    return _pack(image, margin)


def to_padded(packed: PackedImage, x: Array, y: Array) -> tuple[Array, Array]:
    """Image coordinates `(x, y)` in the padded frame of `packed.pixels` (`+ margin`).
    Shifting each landmark once, before its profile's samples are spread along the normal,
    saves two additions a sample (`within_reach`)."""
    return x + packed.margin, y + packed.margin


def _window(pixels: Array, index: Array, size: int) -> Array:
    """`pixels[index + (0, ..., size - 1)]`, shape `index.shape + (size,)`: one gather."""
    dims = lax.GatherDimensionNumbers(
        offset_dims=(index.ndim,), collapsed_slice_dims=(), start_index_map=(0,)
    )
    # Indices are in range by construction; XLA still clamps them, so nothing can read
    # outside the array even on a NaN coordinate.
    return lax.gather(
        pixels, index[..., None], dims, slice_sizes=(size,),
        mode=lax.GatherScatterMode.PROMISE_IN_BOUNDS,
    )


def _two_pairs(pixels, index, cols):
    return jnp.concatenate([_window(pixels, index, 2), _window(pixels, index + cols, 2)], -1)


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def _texels(pixels: Array, index: Array, cols: int) -> Array:
    """The 2x2 texels `(I[y, x], I[y, x+1], I[y+1, x], I[y+1, x+1])` at flat `index`, shape
    `index.shape + (4,)`, from one gather of the `cols + 2` pixels they span: XLA fuses it
    with the four reads and clamps the one index once (two row-pair gathers clamp two; ~4%
    of the fitness of 10,000 shapes). Linear in `pixels`, whose tangents go through the
    two row pairs: transposed (a gradient with respect to the image), the window would
    scatter `cols + 2` values a sample."""
    w = _window(pixels, index, cols + 2)
    return jnp.stack([w[..., 0], w[..., 1], w[..., cols], w[..., cols + 1]], -1)


@_texels.defjvp
def _texels_jvp(cols, primals, tangents):
    pixels, index = primals
    return _texels(pixels, index, cols), _two_pairs(tangents[0], index, cols)


def sample_padded(packed: PackedImage, px: Array, py: Array, *, clamp: bool = True,
                  shared: bool = False) -> Array:
    """Bilinear samples at padded-frame coordinates `(px, py)` (`to_padded`; any equal
    shapes). With `clamp=True` each point is first clamped to the image (`[margin, margin +
    width - 1]`, likewise in y); with `clamp=False` the caller guarantees `1 <= px <= cols -
    2` and `1 <= py <= rows - 2` (within `margin - 1` px of the image), where the border
    replication gives the clamped value exactly.

    `shared=False` reads the texels through one gather of a `cols + 2` pixel window, which
    is fastest when XLA fuses it into the one consumer of the samples (the fitness's max
    over each normal, or a store into a loop's carry). Where several consumers read the
    samples in the same compiled program (the strongest-edge search's reductions straight
    after sampling), XLA materialises the whole window, `cols + 2` floats a sample, and the
    call is 40x slower under `vmap` (`benchmarks/perf_fitness.py`, "strongest edges of a
    population"): pass `shared=True` to read two row pairs instead."""
    m = packed.margin
    if clamp:
        px = jnp.clip(px, m, m + packed.width - 1.0)
        py = jnp.clip(py, m, m + packed.height - 1.0)
    x0 = jnp.floor(px)
    y0 = jnp.floor(py)
    if packed.rows * packed.cols < 2**23:
        # Adding 2^23 leaves the integral index in the mantissa bits (see `_MAGIC`). Unsigned,
        # so the clamp XLA applies to every gather index needs no lower bound (~5% of the
        # fitness of 10,000 shapes).
        flat = lax.stop_gradient(y0 * packed.cols + x0 + _MAGIC)
        index = lax.bitcast_convert_type(flat, jnp.uint32) - jnp.uint32(_MAGIC_BITS)
    else:  # too large for the bit trick (and for exact float indices): integer arithmetic
        index = lax.stop_gradient(y0).astype(jnp.int32) * packed.cols + lax.stop_gradient(
            x0
        ).astype(jnp.int32)
    if shared:
        t = _two_pairs(packed.pixels, index, packed.cols)
    else:
        t = _texels(packed.pixels, index, packed.cols)
    fx = px - x0
    upper = t[..., 0] + fx * (t[..., 1] - t[..., 0])
    lower = t[..., 2] + fx * (t[..., 3] - t[..., 2])
    return upper + (py - y0) * (lower - upper)


def sample_packed(packed: PackedImage, x: Array, y: Array, *, clamp: bool = True) -> Array:
    """Bilinear samples of a packed image at image coordinates `(x, y)` (any equal shapes).

    With `clamp=False` the caller guarantees `-margin + 1 <= x <= width + margin - 2` (and
    the same for `y`): the border replication then gives the clamped value exactly.
    """
    px, py = to_padded(packed, x, y)
    return sample_padded(packed, px, py, clamp=clamp)


def check_xy(xy, name: str, *, rank: int | None = None):
    """Points `(..., 2)` (or exactly `rank` axes), finite, as a float array."""
    xy = as_float_array(xy, name)
    if xy.ndim < 1 or xy.shape[-1] != 2 or (rank is not None and xy.ndim != rank):
        want = "(..., 2)" if rank is None else "(N, 2)" if rank == 2 else f"rank {rank}, (..., 2)"
        raise ValueError(f"{name}: expected points of shape {want}, got shape {tuple(xy.shape)}")
    check_finite(xy, name)
    return xy


def bilinear(image: ArrayIn, xy: ArrayIn) -> Float[Array, "*batch"]:
    """Bilinear interpolation of an image at sub-pixel points, clamped at the border.

    Pixel `(col, row)` has its value at integer coordinates `x = col`, `y = row`; a point
    outside the image takes the value of the nearest border point. Pure JAX: jit-, vmap- and
    grad-able in `xy` (the gradient is that of the piecewise-bilinear surface).

    **Arguments:**
    - `image`: `(H, W)` grey image or a `PackedImage`.
    - `xy`: `(..., 2)` points, x then y, in pixels.

    **Returns:** `(...)` float32 samples.
    """
    image = check_image(image)
    xy = check_xy(xy, "xy")
    return _bilinear(as_packed(image), xy.astype(jnp.float32))


@jax.jit
def _bilinear(packed, xy):
    return sample_packed(packed, xy[..., 0], xy[..., 1])


def profile_offsets(n_samples: int, spacing) -> Array:
    """The signed distances `d_k = (k - (K-1)/2) * spacing`, `k = 0..K-1`, of a profile's
    samples from its landmark along the normal (centred on the landmark)."""
    return (jnp.arange(n_samples, dtype=jnp.float32) - (n_samples - 1) / 2) * spacing


def profile_points(points, normals, offsets) -> Array:
    """The profile sample points `X_i + d_k n_i`, `(K, N, D)` for `(N, D)` points and normals
    and `(K,)` offsets: sample `k` of landmark (or vertex) `i` at `[k, i]`, the `(K, N)` layout
    `_peaks.peak_changes` reduces fastest. Shared by the 2D searches, `sample_profiles` and the
    3D mesh fit."""
    return points[None, :, :] + offsets[:, None, None] * normals[None, :, :]


def check_profile_args(n_samples, spacing) -> tuple[int, float]:
    n_samples = _check_positive_int(n_samples, "n_samples", minimum=2)
    if is_tracer(spacing):
        return n_samples, spacing
    return n_samples, check_positive_float(spacing, "spacing")


def half_length(n_samples: int, spacing: float) -> float:
    """`L = (K - 1) / 2 * spacing`, how far a profile reaches either side of its landmark."""
    return (n_samples - 1) / 2 * spacing


def margin_for(n_samples: int, spacing: float) -> int:
    """The packing margin that lets profiles of this length skip per-sample clamping."""
    return int(math.ceil(2 * half_length(n_samples, spacing))) + 2


def within_reach(packed: PackedImage, x: Array, y: Array, n_samples: int,
                 spacing: float | Array):
    """Landmark coordinates `(x, y)` prepared for sampling profiles of `n_samples` samples at
    `spacing` px with `sample_padded`: returned in the padded frame (`to_padded`), with
    whether the samples must still be clamped.

    When the image's margin is at least `margin_for(n_samples, spacing)`, a landmark off the
    image is moved to within the profile's reach `L` of it along the offending axis: every
    sample of its profile then lies within the replicated margin, and reads exactly the value
    it would read clamped to the image (the samples all lie beyond the same border, whose
    value the margin repeats). That saves four min/max operations on each sample, a measurable
    share of a single-shape ASM iteration. Otherwise `(x, y)` are only shifted, with
    `clamp=True`, for `sample_padded` to clamp each sample (as also for a traced `spacing`).
    Profiles must run along unit (or zero) normals."""
    if is_tracer(spacing) or packed.margin < margin_for(n_samples, spacing):
        return (*to_padded(packed, x, y), True)
    reach = half_length(n_samples, spacing)
    x = jnp.clip(x, -reach, packed.width - 1.0 + reach)
    y = jnp.clip(y, -reach, packed.height - 1.0 + reach)
    return (*to_padded(packed, x, y), False)


def profiles_along(packed: PackedImage, points: Array, normals: Array, n_samples: int,
                   spacing: float | Array, *, shared: bool = False) -> Float[Array, "K N"]:
    """The `(K, N)` grey-level profiles of `points` `(N, 2)` along unit `normals`, sample `k`
    at `X_i + d_k n_i` (`profile_offsets`), clamped at the border (`within_reach`). Pure; the
    searches' one way of sampling profiles. `shared`: the profiles feed several consumers
    in the same program (see `sample_padded`)."""
    x, y, clamp = within_reach(packed, points[:, 0], points[:, 1], n_samples, spacing)
    at = profile_points(jnp.stack([x, y], axis=-1), normals, profile_offsets(n_samples, spacing))
    return sample_padded(packed, at[..., 0], at[..., 1], clamp=clamp, shared=shared)


@jax.jit
def _sample_profiles(packed, points, normals, offsets):
    at = profile_points(points, normals, offsets)  # (K, N, 2)
    return sample_packed(packed, at[..., 0], at[..., 1]).T


def sample_profiles(
    image: ArrayIn,
    points: ArrayIn,
    normals: ArrayIn,
    n_samples: int = 21,
    spacing: float = 1.0,
) -> Float[Array, "N K"]:
    """Grey-level profiles along the normals at a contour's landmarks (Heap 1998, §2.2.3,
    Fig. 2.3; §6.3.1).

    Sample `k` of landmark `i` is the bilinear value at `X_i + d_k n_i`,
    `d_k = (k - (K-1)/2) * spacing`, so the profile is centred on the landmark and runs in
    the direction of `n_i` (outwards for `jaxshape.geometry.contour_normals` of a
    counter-clockwise contour). Clamped at the image border. jit- and vmap-able over
    landmarks and over shapes (vmap `points` and `normals`).

    **Arguments:**
    - `image`: `(H, W)` grey image or a `PackedImage`.
    - `points`: `(N, 2)` landmarks.
    - `normals`: `(N, 2)` unit normals (a zero normal gives a constant profile).
    - `n_samples`: `K >= 2` samples per profile (static).
    - `spacing`: distance between samples in pixels (> 0).

    **Returns:** `(N, K)` float32 profiles.
    """
    image = check_image(image)
    points = check_xy(points, "points", rank=2)
    normals = check_xy(normals, "normals", rank=2)
    if normals.shape != points.shape:
        raise ValueError(
            f"normals: expected shape {tuple(points.shape)} like points, got {tuple(normals.shape)}"
        )
    n_samples, spacing = check_profile_args(n_samples, spacing)
    offsets = profile_offsets(n_samples, spacing)
    return _sample_profiles(
        as_packed(image), points.astype(jnp.float32), normals.astype(jnp.float32), offsets
    )
