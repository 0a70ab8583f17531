"""Image evidence for shape fitting: the strongest edge along each landmark's normal
(Heap 1998, §2.2.3, Fig. 2.3; §6.3.1), and the edge-strength image the fitness reads."""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_positive_float, is_tracer
from ..geometry import contour_normals
from ..geometry.internal import check_parts
from ._peaks import check_polarity as _check_polarity
from ._peaks import peak_changes
from ._profiles import (
    PackedImage,
    as_packed,
    check_image,
    check_profile_args,
    check_xy,
    profiles_along,
)


class EdgeEvidence(eqx.Module):
    """The suggested movement of every landmark and how strongly the image supports it.

    - `movement`: `(N, 2)` `dX_i`, from the landmark to the strongest edge along its normal
      (zero where no edge was found).
    - `weight`: `(N,)` `W_i >= 0`, the edge's strength: the intensity change between the two
      neighbouring profile samples it lies between (Heap 1998, §6.3.1: "`W_i` is set to the
      magnitude of the intensity change"); zero where no edge was found.
    """

    movement: Float[Array, "N 2"]
    weight: Float[Array, " N"]


def _strongest_edges(packed, points, normals, n_samples: int, spacing, min_strength, *,
                     polarity):
    """`strongest_edges` without the checks: pure, for compiled callers (`spacing` a Python
    number where it can be, so the profiles clamp each landmark, not each sample)."""
    # (K, N), read at once by the peak search's reductions: two row-pair gathers a sample
    profile = profiles_along(packed, points, normals, n_samples, spacing, shared=True)
    return edges_from_profiles(profile, normals, jnp.float32(spacing), min_strength,
                               polarity=polarity)


_strongest_edges_jit = jax.jit(_strongest_edges,
                               static_argnames=("n_samples", "spacing", "polarity"))


def edges_from_profiles(profile, normals, spacing, min_strength, *, polarity: int):
    """`strongest_edges` given the grey-level profiles already sampled at `X_i + d_k n_i`,
    laid out `(K, N)` (sample `k` of landmark `i` at `[k, i]`, as `_peaks.peak_changes` reads
    them fastest), for callers that sample them their own way, e.g. an ASM search that
    samples the next iteration's profiles as soon as it has the new instance."""
    edges = peak_changes(profile, spacing, min_strength, polarity)
    movement = jnp.where(edges.found[:, None], edges.distance[:, None] * normals, 0.0)
    return EdgeEvidence(movement, edges.strength)


def strongest_edges(
    image: ArrayIn,
    points: ArrayIn,
    *,
    normals: ArrayIn | None = None,
    closed: bool = True,
    n_samples: int = 21,
    spacing: float = 1.0,
    polarity: int = 0,
    min_strength: float = 0.0,
    parts=None,
) -> EdgeEvidence:
    """The strongest edge along each landmark's normal: the ASM's suggested movements `dX_i`
    and their weights `W_i` (Heap 1998, §2.2.3, Fig. 2.3; §6.3.1).

    The grey-level profile at landmark `i` (`sample_profiles`: `K` bilinear samples at
    `X_i + d_k n_i`, `d_k = (k - (K-1)/2) * spacing`) is differenced,
    `c_j = p_{j+1} - p_j`, each difference sitting half-way between its samples. The edge is
    the largest `|c_j|` (`polarity=0`), or the largest `c_j` (`+1`: intensity rising along
    the normal) or `-c_j` (`-1`: falling, e.g. a bright object on a dark background with
    outward normals). Its position is refined to sub-pixel accuracy by the vertex of the
    parabola through the peak and its two neighbours (not at the profile's ends), giving the
    signed distance `t_i` along the normal; then `dX_i = t_i n_i` and `W_i` = the peak
    change. Where the peak is `<= min_strength` (e.g. a flat profile) no edge is found:
    `dX_i = 0`, `W_i = 0`. Pure JAX; vmap over shapes by vmapping `points` (and `normals`).

    **Arguments:**
    - `image`: `(H, W)` grey image or a `PackedImage`.
    - `points`: `(N, 2)` landmarks.
    - `normals`: `(N, 2)` unit normals; by default `jaxshape.geometry.contour_normals(points,
      closed)`.
    - `closed`: whether the contour is closed (only used to compute the normals).
    - `parts`: optional static `(start, stop)` ranges, each a contour of its own (normals).
    - `n_samples`: `K >= 3` samples per profile (static); the search reaches
      `L = (K-1)/2 * spacing` pixels either side.
    - `spacing`: distance between samples (px).
    - `polarity`: `0` (either sign), `+1` or `-1`, as above.
    - `min_strength`: the change a peak must exceed to count as an edge.

    **Returns:** an `EdgeEvidence` `(movement (N, 2), weight (N,))`.
    """
    image = check_image(image)
    points = check_xy(points, "points", rank=2)
    if normals is None:
        if points.shape[0] < (1 if closed else 2):
            raise ValueError(
                f"points: expected at least {1 if closed else 2} landmarks to take normals "
                f"from, got shape {tuple(points.shape)}"
            )
        normals = contour_normals(
            points.astype(jnp.float32), closed, check_parts(parts, points.shape[0])
        )
    else:
        normals = check_xy(normals, "normals", rank=2)
        if normals.shape != points.shape:
            raise ValueError(
                f"normals: expected shape {tuple(points.shape)} like points, "
                f"got {tuple(normals.shape)}"
            )
    n_samples, spacing = check_profile_args(n_samples, spacing)
    if n_samples < 3:
        raise ValueError(f"n_samples: expected an integer >= 3, got {n_samples}")
    polarity = _check_polarity(polarity)
    min_strength = check_positive_float(min_strength, "min_strength", allow_zero=True)
    # A Python `spacing` is static (one compilation per value), which lets the profiles clamp
    # each landmark rather than each sample (`within_reach`); a traced one stays traced.
    fn = _strongest_edges if is_tracer(spacing) else _strongest_edges_jit
    return fn(
        as_packed(image),
        points.astype(jnp.float32),
        normals.astype(jnp.float32),
        n_samples,
        spacing,
        jnp.float32(min_strength),
        polarity=polarity,
    )


def _gaussian_taps(sigma: float) -> list[float]:
    radius = max(1, int(math.ceil(3.0 * sigma)))
    taps = [math.exp(-0.5 * (k / sigma) ** 2) for k in range(-radius, radius + 1)]
    total = sum(taps)
    return [t / total for t in taps]


def _smooth_axis(image: Array, taps: list[float], axis: int) -> Array:
    radius = len(taps) // 2
    n = image.shape[axis]
    pad = [(0, 0), (0, 0)]
    pad[axis] = (radius, radius)
    padded = jnp.pad(image, pad, mode="edge")
    out = jnp.zeros_like(image)
    for k, t in enumerate(taps):
        out = out + t * jax.lax.slice_in_dim(padded, k, k + n, axis=axis)
    return out


@functools.partial(jax.jit, static_argnames=("sigma",))
def _edge_image(image, full_strength, *, sigma):
    image = image.astype(jnp.float32)
    if sigma > 0:
        taps = _gaussian_taps(sigma)
        image = _smooth_axis(_smooth_axis(image, taps, 0), taps, 1)
    padded = jnp.pad(image, 1, mode="edge")
    gx = 0.5 * (padded[1:-1, 2:] - padded[1:-1, :-2])
    gy = 0.5 * (padded[2:, 1:-1] - padded[:-2, 1:-1])
    magnitude = jnp.sqrt(gx * gx + gy * gy)
    return jnp.minimum(magnitude / full_strength, 1.0)


def edge_image(
    image: ArrayIn, *, sigma: float = 1.0, full_strength: float = 0.25
) -> Float[Array, "H W"]:
    """The edge-strength image the fitness function reads: gradient magnitude, saturated.

    `S = min(|∇(G_σ * I)| / full_strength, 1)`, where `G_σ * I` is the image smoothed by a
    Gaussian of standard deviation `sigma` (skipped when 0; replicated border) and the
    gradient is taken by central differences, `∂I/∂x ≈ (I[y, x+1] - I[y, x-1]) / 2` (one
    pixel replicated at the border). So `S` is in `[0, 1]`: 1 is an edge "at full strength",
    a grey-level slope of at least `full_strength` per pixel (a sharp step of contrast
    `2 * full_strength`, or a unit step blurred by σ ≲ 1.6 px), and a blank or saturated image
    gives 0 everywhere. Pure JAX (jit-able; `sigma` is static).

    **Arguments:**
    - `image`: `(H, W)` grey image, intensities nominally in `[0, 1]`.
    - `sigma`: pre-smoothing in pixels (>= 0).
    - `full_strength`: the slope (intensity per pixel) that counts as a full-strength edge.

    **Returns:** `(H, W)` float32 in `[0, 1]`.
    """
    image = check_image(image)
    if isinstance(image, PackedImage):
        raise ValueError("image: expected a plain (H, W) image, not a PackedImage")
    sigma = check_positive_float(sigma, "sigma", allow_zero=True)
    full_strength = check_positive_float(full_strength, "full_strength")
    return _edge_image(image, jnp.float32(full_strength), sigma=sigma)
