"""The model size that every "x times the model size" threshold of Heap (1998), §3.3 uses."""

from __future__ import annotations

import jax.numpy as jnp

from ..._validation import ArrayIn, check_points


def bounding_box_size(mean_shape):
    """`model_size` without validation, for use inside `jit` / `vmap`."""
    return jnp.max(jnp.max(mean_shape, axis=0) - jnp.min(mean_shape, axis=0))


def model_size(mean_shape: ArrayIn) -> float:
    """The size of a model: the largest side of its mean shape's bounding box.

    The thesis measures its mapping thresholds in "times the total model size" (the
    'compacter' base set, 0.05, §3.3.1 footnote 1; the 'annotator' static landmarks, 1.5%,
    §3.3.2.1) without saying what the size is. We take the extent of the mean shape along its
    longest axis-aligned side: it is in the same units as the landmarks (pixels), does not
    depend on the number of landmarks (as a centroid size or a mean inter-landmark distance
    would, through where the landmarks are dense), and is what one reads off a figure as "the
    model is about so big". It depends on the mean's orientation by at most a factor √2.

    **Arguments:**
    - `mean_shape`: `(N, d)` the mean shape (any frame; only its extent matters).

    **Returns:** the size as a Python float, `max_k (max_i x_ik - min_i x_ik)`.
    """
    mean_shape = check_points(mean_shape, "mean_shape", rank=2)
    return float(bounding_box_size(mean_shape))
