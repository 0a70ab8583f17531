"""Long sequences with bounded memory: CONDENSATION over frames that arrive in chunks.

`Condensation.run` holds the whole `(T, H, W)` frame stack; a 10,000-frame video does not fit.
`run_stream` takes the frames as an iterable of `(T_i, H, W)` chunks (read from a file, or
generated), runs each chunk as one compiled `lax.scan` from the previous chunk's final
population and weights, and keeps only the per-frame estimates (a few numbers and two
shapes per frame): the populations are never stored, so memory is one chunk plus the
estimates, whatever the length. Chunks of one length compile once.
"""

from __future__ import annotations

from collections.abc import Iterable

import jax
import jax.numpy as jnp
import numpy as np

from .._validation import check_key
from ._condensation import Condensation, CondensationTrack
from ._state import Particles

_ESTIMATES = ("modal_state", "mean_state", "modal_fitness", "mean_fitness", "ess",
              "modal_shape", "mean_shape", "modal_patch")


def run_stream(tracker: Condensation, key, chunks: Iterable, init: Particles | None = None, *,
               log_weights=None) -> CondensationTrack:
    """Track a sequence given as chunks of frames, carrying the population across chunks.

    **Arguments:**
    - `tracker`: a `Condensation`.
    - `key`: a `jax.random` key; chunk `i` runs with `jax.random.fold_in(key, i)` (so the
      result depends on the chunking, and the same chunking and key give the same result).
    - `chunks`: an iterable of `(T_i, H, W)` grey frame arrays, all frames the same size.
    - `init`, `log_weights`: the starting population and its log weights, as
      `Condensation.run` (None: sampled over the whole first frame).

    **Returns:** a `CondensationTrack` with every frame's estimates (leading axis the total
    number of frames, as NumPy-backed arrays), the final population and weights, and no
    populations (`states` etc. None).

    **Raises:** `ValueError` when `chunks` holds no frame, or as `Condensation.run`.
    """
    if not isinstance(tracker, Condensation):
        raise ValueError(f"tracker: expected a Condensation, got {type(tracker).__name__}")
    key = check_key(key)
    kept = {name: [] for name in _ESTIMATES}
    population, lw = init, log_weights
    n = 0
    it = iter(chunks)
    while True:
        try:
            frames = next(it)
        except StopIteration:
            break
        res = tracker.run(jax.random.fold_in(key, n), frames, population, log_weights=lw)
        for name in _ESTIMATES:
            kept[name].append(np.array(getattr(res, name)))  # host copies; device freed
        population, lw = res.particles, res.final_log_weights
        # drop this chunk before the next is made, so at most one chunk is alive
        del frames, res
        n += 1
    if n == 0:
        raise ValueError("chunks: expected at least one chunk of frames, got none")
    out = {name: jnp.asarray(np.concatenate(v)) for name, v in kept.items()}
    return CondensationTrack(**out, states=None, log_weights=None, patches=None, fitness=None,
                             particles=population, final_log_weights=lw)
