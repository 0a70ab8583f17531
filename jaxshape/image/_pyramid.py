"""Gaussian image pyramids for multi-resolution search (Heap 1998, §2.2.3; Cootes et al.).

One implementation in plain JAX, so a pyramid can be built inside a compiled tracker (one
`lax.scan` over frames) as well as eagerly. It reproduces OpenCV's `cv2.pyrDown` with
`BORDER_REPLICATE`: the separable 5-tap binomial kernel `[1, 4, 6, 4, 1] / 16`, then every
second pixel, output pixel `i` centred on input pixel `2i`; size `((H+1)//2, (W+1)//2)`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_positive_int
from ._profiles import PackedImage, check_image

_TAPS = (1.0 / 16, 4.0 / 16, 6.0 / 16, 4.0 / 16, 1.0 / 16)


def _down_axis(image: Array, axis: int) -> Array:
    n = image.shape[axis]
    out = (n + 1) // 2
    pad = [(0, 0), (0, 0)]
    pad[axis] = (2, 2 + (2 * out - n))
    padded = jnp.pad(image, pad, mode="edge")
    acc = 0.0
    for k, t in enumerate(_TAPS):
        acc = acc + t * jax.lax.slice_in_dim(padded, k, k + 2 * out, stride=2, axis=axis)
    return acc


def pyr_down(image: Float[Array, "H W"]) -> Float[Array, "h w"]:
    """One pyramid step (pure JAX, jit-able): blur by `[1, 4, 6, 4, 1] / 16` along each axis
    (replicated border) and keep every second pixel; a side of 1 stays 1."""
    image = jnp.asarray(image, jnp.float32)
    for axis in (0, 1):
        if image.shape[axis] > 1:
            image = _down_axis(image, axis)
    return image


def pyramid_levels(image: Float[Array, "H W"], levels: int) -> tuple[Array, ...]:
    """`levels` images, finest (the image itself) first, each the `pyr_down` of the one
    before: pure JAX (`levels` static), for use inside compiled code."""
    out = [jnp.asarray(image, jnp.float32)]
    for _ in range(levels - 1):
        out.append(pyr_down(out[-1]))
    return tuple(out)


@functools.partial(jax.jit, static_argnums=1)
def _pyramid(image, levels):
    return pyramid_levels(image, levels)


def pyramid(image: ArrayIn, levels: int) -> tuple[np.ndarray, ...]:
    """A Gaussian image pyramid for multi-resolution search (Heap 1998, §2.2.3).

    Level 0 is the image itself; each next level is the previous one smoothed by the 5x5
    binomial kernel and subsampled by 2 (as `cv2.pyrDown` with a replicated border: size
    `((H+1)//2, (W+1)//2)`, output pixel `i` centred on input pixel `2i`), so a point
    `(x, y)` of level 0 is at `(x, y) / 2**l` in level `l`. A 1-pixel side stays 1. Inside
    compiled code use `pyramid_levels`, the same computation.

    **Arguments:**
    - `image`: `(H, W)` grey image.
    - `levels`: how many images to return (>= 1).

    **Returns:** a tuple of `levels` float32 NumPy images, finest first.
    """
    image = check_image(image)
    if isinstance(image, PackedImage):
        raise ValueError("image: expected a plain (H, W) image, not a PackedImage")
    levels = check_positive_int(levels, "levels")
    return tuple(np.asarray(level) for level in _pyramid(jnp.asarray(image, jnp.float32), levels))
