"""Training sequences for the learned dynamics: validation, and image-frame landmark
sequences turned into state vectors (Heap 1998, §2.2.4, §5.2)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import ArrayIn, as_float_array, check_finite, check_points
from ._state import state_vector


def check_sequences(
    sequences, name: str, *, min_length: int, width: int | tuple[int, ...] | None = None
) -> list[Array]:
    """Validate a list of sequences `(T_i, w)`: non-empty, each 2-D with at least
    `min_length` rows, all of one width (in `width` when given), finite. A single 2-D array
    is taken as one sequence. Returns them as float JAX arrays."""
    if hasattr(sequences, "ndim") and not isinstance(sequences, (list, tuple)):
        if sequences.ndim != 2:
            raise ValueError(
                f"{name}: expected a list of (T, w) arrays (or one such array), got an array "
                f"of shape {tuple(sequences.shape)}"
            )
        sequences = [sequences]
    if not isinstance(sequences, (list, tuple)):
        raise ValueError(
            f"{name}: expected a list of (T, w) arrays, got {type(sequences).__name__}"
        )
    if len(sequences) == 0:
        raise ValueError(f"{name}: expected at least one sequence, got an empty list")
    out = []
    for i, seq in enumerate(sequences):
        seq = as_float_array(seq, f"{name}[{i}]")
        if seq.ndim != 2:
            raise ValueError(
                f"{name}[{i}]: expected a 2-D array (T, w), got shape {tuple(seq.shape)}"
            )
        if seq.shape[0] < min_length:
            raise ValueError(
                f"{name}[{i}]: expected at least {min_length} frames, got {seq.shape[0]}"
            )
        check_finite(seq, f"{name}[{i}]")
        out.append(seq)
    widths = {int(s.shape[1]) for s in out}
    if len(widths) != 1:
        raise ValueError(f"{name}: expected sequences of one width, got widths {sorted(widths)}")
    (w,) = widths
    if width is not None:
        allowed = (width,) if isinstance(width, int) else tuple(width)
        if w not in allowed:
            raise ValueError(
                f"{name}: expected sequences of width {' or '.join(map(str, allowed))}, got {w}"
            )
    return out


def stack_pairs(sequences: list[Array]) -> tuple[Array, Array]:
    """All frames stacked, `(n, w)`, and a mask `(n - 1,)` of the consecutive pairs
    `(frame e, frame e + 1)` that lie within one sequence (never across a boundary)."""
    lengths = [int(s.shape[0]) for s in sequences]
    dtype = jnp.result_type(*sequences)
    frames = jnp.concatenate([s.astype(dtype) for s in sequences], axis=0)
    last = np.cumsum(lengths) - 1  # index of each sequence's last frame
    valid = np.ones(sum(lengths) - 1, bool)
    valid[last[:-1]] = False
    return frames, jnp.asarray(valid)


@eqx.filter_jit
def _state_sequence(model, shapes):
    def one(points):
        aligned, pose = model.align(points)
        return state_vector(pose.inverse(), model.to_params(aligned))

    s = jax.vmap(one)(shapes)
    # the angle of consecutive frames unwrapped, so that it moves continuously through ±π
    return s.at[:, 3].set(jnp.unwrap(s[:, 3]))


def state_sequence(model, shapes: ArrayIn) -> Float[Array, "T d"]:
    """State vectors `(t_x, t_y, log s, θ, b)` of an image-frame landmark sequence.

    Each frame is aligned into the model frame as the training shapes were
    (`model.align`, which gives the image-to-model pose); the image pose is its inverse and
    `b = model.to_params(aligned)`, so `shapes_of(model, s)` reproduces the frame up to the
    model's reconstruction error. The angle is unwrapped along the sequence (no jumps of
    2π), as second-order dynamics need.

    **Arguments:**
    - `model`: a 2-D shape model (the shape-model protocol).
    - `shapes`: `(T, N, 2)` landmark positions in the image, one shape per frame.

    **Returns:** `(T, 4 + t)` float32 state vectors, one per frame.
    """
    shapes = check_points(shapes, "shapes", rank=3, dims=(2,), n_landmarks=model.n_landmarks)
    if model.n_dims != 2:
        raise ValueError(f"model: expected a 2-D shape model, got one of dimension {model.n_dims}")
    return _state_sequence(model, shapes.astype(jnp.float32))
