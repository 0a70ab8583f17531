"""3D volume images: trilinear sampling, the §6.2.1 pre-processing chain (re-sampling along z,
a 3D median filter, Otsu thresholding) and the strongest edge along 1D intensity profiles
(Heap 1998, §6.2.1, §6.2.6).

Convention: a volume is an array indexed `[z, y, x]`, shape `(Z, Y, X)` (the thesis's
"256x256x48" hand volume, X = Y = 256 and Z = 48, is an array of shape `(48, 256, 256)`), float
or uint8. Points are `(..., 3)` in `(x, y, z)` voxel coordinates, voxel `[k, j, i]` sitting at
`(i, j, k)`; on the 1 mm grid the thesis uses, a voxel is a millimetre.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Shaped

from .._validation import (
    ArrayIn,
    as_float_array,
    check_finite,
    check_positive_float,
    check_positive_int,
    is_tracer,
)
from ._peaks import ProfileEdges, peak_changes
from ._peaks import check_polarity as _check_polarity

# The chunk of the median filter's window stack, in bytes: 48x256x256 float32 volumes (12.6 MB)
# are filtered in about nine-slice pieces, well under the ~200 MB the thesis's volume may need.
_MEDIAN_CHUNK_BYTES = 64 * 2**20


def check_volume(volume, name: str = "volume"):
    """A volume argument: a finite numeric `(Z, Y, X)` array with every size >= 1, returned as a
    JAX array keeping uint8 (so a large volume is not quadrupled) and floats as they are, other
    dtypes as float32. Raises `ValueError` naming the argument otherwise."""
    if is_tracer(volume):
        vol = volume
    else:
        arr = np.asarray(volume) if not isinstance(volume, jax.Array) else volume
        if arr.dtype == np.uint8:
            vol = jnp.asarray(arr)
        else:
            vol = as_float_array(arr, name)
    if vol.ndim != 3:
        raise ValueError(
            f"{name}: expected a volume of shape (Z, Y, X), got shape {tuple(vol.shape)}"
        )
    if min(vol.shape) < 1:
        raise ValueError(f"{name}: expected a non-empty volume, got shape {tuple(vol.shape)}")
    if vol.dtype != jnp.uint8:
        check_finite(vol, name)
    return vol


def _sample_volume(volume: Shaped[Array, "Z Y X"], points: Float[Array, "*batch 3"]):
    """Trilinear interpolation, clamped at the border (pure; see `sample_volume`)."""
    depth, height, width = volume.shape
    flat = volume.reshape(-1)

    def axis(coord, size):
        c = jnp.clip(coord, 0.0, size - 1.0)
        i0 = jnp.clip(jnp.floor(c).astype(jnp.int32), 0, size - 1)
        i1 = jnp.minimum(i0 + 1, size - 1)
        return i0, i1, c - i0.astype(c.dtype)

    x0, x1, fx = axis(points[..., 0], width)
    y0, y1, fy = axis(points[..., 1], height)
    z0, z1, fz = axis(points[..., 2], depth)

    def at(z, y, x):
        return flat[(z * height + y) * width + x].astype(points.dtype)

    c00 = at(z0, y0, x0) * (1 - fx) + at(z0, y0, x1) * fx
    c01 = at(z0, y1, x0) * (1 - fx) + at(z0, y1, x1) * fx
    c10 = at(z1, y0, x0) * (1 - fx) + at(z1, y0, x1) * fx
    c11 = at(z1, y1, x0) * (1 - fx) + at(z1, y1, x1) * fx
    c0 = c00 * (1 - fy) + c01 * fy
    c1 = c10 * (1 - fy) + c11 * fy
    return c0 * (1 - fz) + c1 * fz


@jax.jit
def _pack_volume(volume: Shaped[Array, "Z Y X"]) -> Shaped[Array, "M 4"]:
    """The volume laid out for fast trilinear sampling: row `(k, j, i)` of the `(Z+1, Y, X)`
    grid (one replicated slice on top) holds the 2x2 neighbourhood `v[k, j, i], v[k, j, i+1],
    v[k, j+1, i], v[k, j+1, i+1]` (border replicated), so a sample is two 4-wide gathers
    instead of eight scattered ones (the 2D `PackedImage` idea in 3D; 4x the memory)."""
    v = jnp.pad(volume, ((0, 1), (0, 1), (0, 1)), mode="edge")
    quads = jnp.stack([v[:, :-1, :-1], v[:, :-1, 1:], v[:, 1:, :-1], v[:, 1:, 1:]], axis=-1)
    return quads.reshape(-1, 4)


def _sample_packed(quads, shape: tuple[int, int, int], points):
    """Trilinear sampling of a `_pack_volume` layout of a volume of `shape` (pure; equal to
    `_sample_volume` on the volume itself)."""
    depth, height, width = shape
    hi = jnp.asarray([width - 1, height - 1, depth - 1], dtype=points.dtype)
    c = jnp.clip(points, 0.0, hi)
    i0 = jnp.floor(c).astype(jnp.int32)
    f = c - i0.astype(c.dtype)
    base = (i0[..., 2] * height + i0[..., 1]) * width + i0[..., 0]
    rows = quads[jnp.stack([base, base + width * height], axis=-1)].astype(points.dtype)
    fx, fy, fz = f[..., 0, None], f[..., 1, None], f[..., 2]
    near = rows[..., 0] * (1 - fx) + rows[..., 1] * fx
    far = rows[..., 2] * (1 - fx) + rows[..., 3] * fx
    plane = near * (1 - fy) + far * fy  # (..., 2): the slices z0 and z0 + 1
    return plane[..., 0] * (1 - fz) + plane[..., 1] * fz


def sample_volume(volume: ArrayIn, points: ArrayIn) -> Float[Array, "*batch"]:
    """Trilinear interpolation of a volume at arbitrary points, clamped at the border.

    A point outside the volume takes the value it would have with its coordinates clamped to
    `[0, X-1] x [0, Y-1] x [0, Z-1]` (as `scipy.ndimage.map_coordinates(order=1,
    mode="nearest")`). Pure JAX: jit-able, vmappable, differentiable in `points`.

    **Arguments:**
    - `volume`: `(Z, Y, X)` array indexed `[z, y, x]` (float or uint8).
    - `points`: `(..., 3)` `(x, y, z)` voxel coordinates.

    **Returns:** `(...)` float32 intensities.
    """
    volume = check_volume(volume)
    points = as_float_array(points, "points")
    if points.ndim < 1 or points.shape[-1] != 3:
        raise ValueError(
            f"points: expected (..., 3) (x, y, z) coordinates, got shape {tuple(points.shape)}"
        )
    check_finite(points, "points")
    return _sample_volume(volume, points.astype(jnp.float32))


def resample_slices(
    volume: ArrayIn,
    slice_spacing: float,
    spacing: float = 1.0,
    n_slices: int | None = None,
) -> Float[Array, "K Y X"]:
    """Re-sample a volume along z by linear interpolation between its slices (Heap 1998,
    §6.2.1: 20 MRI slices 2.4 mm apart become 48 slices of 1 mm cubic voxels).

    Input slice `j` lies at `z = j * slice_spacing`, output slice `k` at `z = k * spacing` (the
    first slices coincide); every new voxel is interpolated from the two input slices around
    it, and output slices beyond the last input slice (`z > (Z-1) * slice_spacing`) repeat it.
    By default `n_slices = round(Z * slice_spacing / spacing)`, the extent the input covers if
    each slice is `slice_spacing` thick: for 20 slices at 2.4 mm that is exactly 48 (slices at
    0, 1, ..., 47 mm; the last input slice is at 45.6 mm, so slices 46 and 47 copy it).

    **Arguments:**
    - `volume`: `(Z, Y, X)` volume.
    - `slice_spacing`: distance between input slices (> 0, e.g. mm).
    - `spacing`: distance between output slices (> 0, same unit).
    - `n_slices`: the number of output slices (>= 1), default as above.

    **Returns:** `(n_slices, Y, X)` float32.
    """
    volume = check_volume(volume)
    slice_spacing = check_positive_float(slice_spacing, "slice_spacing")
    spacing = check_positive_float(spacing, "spacing")
    depth = volume.shape[0]
    if n_slices is None:
        n_slices = max(1, int(round(depth * slice_spacing / spacing)))
    n_slices = check_positive_int(n_slices, "n_slices")
    position = np.minimum(np.arange(n_slices) * spacing / slice_spacing, depth - 1.0)
    lower = np.minimum(np.floor(position).astype(np.int64), depth - 1)
    upper = np.minimum(lower + 1, depth - 1)
    frac = jnp.asarray(position - lower, dtype=jnp.float32)[:, None, None]
    vol = volume.astype(jnp.float32)
    return vol[lower] * (1.0 - frac) + vol[upper] * frac


def median_filter_3d(volume: ArrayIn, size: int = 3) -> Shaped[Array, "Z Y X"]:
    """A 3D median filter over a `size^3` window, the border replicated (Heap 1998, §6.2.1:
    "passed through a 3D median filter to reduce the level of image noise").

    Equal to `scipy.ndimage.median_filter(volume, size, mode="nearest")`. Construction code in
    NumPy, run in z-chunks so the window stack stays near 64 MB whatever the volume's size.

    **Arguments:**
    - `volume`: `(Z, Y, X)` volume (float or uint8).
    - `size`: the window's side, an odd integer >= 1.

    **Returns:** `(Z, Y, X)` of the volume's dtype.
    """
    volume = check_volume(volume)
    size = check_positive_int(size, "size")
    if size % 2 == 0:
        raise ValueError(f"size: expected an odd window size, got {size}")
    if size == 1:
        return volume
    vol = np.asarray(volume)
    half = size // 2
    padded = np.pad(vol, half, mode="edge")
    depth, height, width = vol.shape
    window = size**3
    chunk = max(1, _MEDIAN_CHUNK_BYTES // (window * height * width * vol.itemsize))
    out = np.empty_like(vol)
    for z0 in range(0, depth, chunk):
        z1 = min(depth, z0 + chunk)
        block = np.lib.stride_tricks.sliding_window_view(
            padded[z0 : z1 + 2 * half], (size, size, size)
        ).reshape(z1 - z0, height, width, window)
        out[z0:z1] = np.partition(block, window // 2, axis=-1)[..., window // 2]
    return jnp.asarray(out)


def otsu_threshold(volume: ArrayIn, nbins: int = 256) -> float:
    """Otsu's threshold: the histogram bin that maximises the between-class variance.

    The histogram follows `skimage.filters.threshold_otsu`: one bin per integer value from the
    minimum to the maximum for integer volumes, `nbins` equal bins over `[min, max]` for float
    ones; the threshold is a bin centre `t`, the foreground `volume > t`. A constant volume
    returns its value.

    **Arguments:**
    - `volume`: any-shaped finite array (a `(Z, Y, X)` volume, an image).
    - `nbins`: the number of bins for float data (>= 2).

    **Returns:** the threshold, a Python float.
    """
    arr = np.asarray(volume)
    if arr.dtype == object or not np.issubdtype(arr.dtype, np.number) or arr.size == 0:
        raise ValueError(
            f"volume: expected a non-empty numeric array, got dtype {arr.dtype}, "
            f"shape {arr.shape}"
        )
    check_finite(arr, "volume")
    nbins = check_positive_int(nbins, "nbins", minimum=2)
    lo, hi = arr.min(), arr.max()
    if lo == hi:
        return float(lo)
    if np.issubdtype(arr.dtype, np.integer):
        counts = np.bincount(arr.ravel().astype(np.int64) - int(lo)).astype(np.float64)
        centres = np.arange(int(lo), int(hi) + 1, dtype=np.float64)
    else:
        counts, edges = np.histogram(arr.ravel(), bins=nbins, range=(float(lo), float(hi)))
        counts = counts.astype(np.float64)
        centres = (edges[:-1] + edges[1:]) / 2.0
    weight1 = np.cumsum(counts)
    weight2 = np.cumsum(counts[::-1])[::-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        mean1 = np.cumsum(counts * centres) / weight1
        mean2 = (np.cumsum((counts * centres)[::-1]) / weight2[::-1])[::-1]
    between = weight1[:-1] * weight2[1:] * (mean1[:-1] - mean2[1:]) ** 2
    return float(centres[int(np.nanargmax(between))])


def threshold_volume(volume: ArrayIn, threshold: float | None = None) -> Float[Array, "Z Y X"]:
    """Binarise a volume: 1 where `volume > threshold`, else 0 (Heap 1998, §6.2.1: "the hand
    was completely white and the background was completely black").

    **Arguments:**
    - `volume`: `(Z, Y, X)` volume.
    - `threshold`: the level; `None` takes Otsu's threshold (`otsu_threshold`).

    **Returns:** `(Z, Y, X)` float32 of 0 and 1.
    """
    volume = check_volume(volume)
    if threshold is None:
        threshold = otsu_threshold(np.asarray(volume))
    else:
        try:
            threshold = float(threshold)
        except (TypeError, ValueError):
            raise ValueError(f"threshold: expected a number or None, got {threshold!r}") from None
        if not np.isfinite(threshold):
            raise ValueError(f"threshold: expected a finite number, got {threshold!r}")
    return (volume.astype(jnp.float32) > threshold).astype(jnp.float32)


def preprocess_volume(
    raw: ArrayIn,
    slice_spacing: float = 2.4,
    *,
    spacing: float = 1.0,
    n_slices: int | None = None,
    median_size: int = 3,
    threshold: float | None = None,
) -> Float[Array, "K Y X"]:
    """The §6.2.1 chain from a raw scan to a binary training volume: re-sample along z to cubic
    voxels, 3D median filter, threshold (Heap 1998, §6.2.1).

    **Arguments:**
    - `raw`: `(Z, Y, X)` raw scan (e.g. 20 MRI slices of 256x256, uint8).
    - `slice_spacing`, `spacing`, `n_slices`: as `resample_slices` (2.4 mm to 1 mm: 48 slices).
    - `median_size`: the median window (odd; 1 skips the filter).
    - `threshold`: as `threshold_volume` (`None`: Otsu's, on the filtered volume).

    **Returns:** `(n_slices, Y, X)` float32, 1 inside the object and 0 outside.
    """
    raw = check_volume(raw, "raw")
    resampled = resample_slices(raw, slice_spacing, spacing, n_slices)
    filtered = median_filter_3d(resampled, median_size)
    return threshold_volume(filtered, threshold)


@functools.partial(jax.jit, static_argnames="polarity")
def _profile_edges_jit(profiles, spacing, min_strength, *, polarity):
    return peak_changes(profiles.T, spacing, min_strength, polarity)


def profile_edges(
    profiles: ArrayIn, spacing: float = 1.0, *, polarity: int = 0, min_strength: float = 0.0
) -> ProfileEdges:
    """The strongest edge along each 1D intensity profile, to sub-sample accuracy (Heap 1998,
    §2.2.3; §6.2.6: "finds the strongest edge (intensity change) within a fixed distance").

    Profile `i` holds `K` samples at signed offsets `d_k = (k - (K-1)/2) * spacing` from its
    centre. It is differenced, `c_j = p_{j+1} - p_j` (each change half-way between its two
    samples), and the edge is the largest `|c_j|` (`polarity=0`), the largest `c_j` (`+1`,
    intensity rising along the profile) or the largest `-c_j` (`-1`, falling: a bright object
    seen along outward normals). The vertex of the parabola through the peak and its two
    neighbours refines the position (not at the ends). The same rule as the 2D ASM evidence,
    `jaxshape.image.strongest_edges`, on profiles sampled any way.

    **Arguments:**
    - `profiles`: `(N, K)` intensities, `K >= 3`.
    - `spacing`: the distance between samples (> 0).
    - `polarity`: `0`, `+1` or `-1`, as above.
    - `min_strength`: the change a peak must exceed to count as an edge (>= 0).

    **Returns:** a `ProfileEdges` `(distance, strength, found)`.
    """
    profiles = as_float_array(profiles, "profiles")
    if profiles.ndim != 2 or profiles.shape[1] < 3:
        raise ValueError(
            f"profiles: expected shape (N, K) with K >= 3 samples, got {tuple(profiles.shape)}"
        )
    check_finite(profiles, "profiles")
    spacing = check_positive_float(spacing, "spacing")
    polarity = _check_polarity(polarity)
    min_strength = check_positive_float(min_strength, "min_strength", allow_zero=True)
    return _profile_edges_jit(
        profiles.astype(jnp.float32),
        jnp.float32(spacing),
        jnp.float32(min_strength),
        polarity=polarity,
    )
