"""A sweep split across processes (hosts) with `jax.distributed`.

Each process runs its share of the trials (`process_share`, contiguous blocks by
`jax.process_index()`) as one batched computation on its own devices (`sweep`), then the
shares are gathered (`multihost_utils.process_allgather`) so every process returns the whole
grid, equal to `sweep` in one process for the same keys.

On a cluster, start one process per host with the same coordinator:

    from jaxshape import track
    track.initialize_distributed("10.0.0.1:12345", num_processes=8, process_id=RANK)
    result = track.sweep_across_processes(fn, keys, settings)

(`RANK` from the scheduler, e.g. `SLURM_PROCID`; on SLURM or other clusters JAX detects all
three, and `jax.distributed.initialize()` with no arguments works too). On CPU the gather
needs JAX's Gloo collectives, which `initialize_distributed` selects before initialising.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._validation import check_positive_int
from ._batch import _key_batch, sweep


def initialize_distributed(coordinator_address: str, num_processes: int, process_id: int, *,
                           cpu_collectives: str | None = "gloo") -> None:
    """`jax.distributed.initialize(coordinator_address, num_processes, process_id)`, first
    selecting `cpu_collectives` (Gloo) for CPU devices so processes can gather results.
    Call it once per process, before any other JAX work."""
    num_processes = check_positive_int(num_processes, "num_processes")
    if not isinstance(process_id, int) or not 0 <= process_id < num_processes:
        raise ValueError(f"process_id: expected an integer in [0, {num_processes}), got "
                         f"{process_id!r}")
    if not isinstance(coordinator_address, str) or ":" not in coordinator_address:
        raise ValueError(f"coordinator_address: expected 'host:port', got "
                         f"{coordinator_address!r}")
    if cpu_collectives is not None:
        jax.config.update("jax_cpu_collectives_implementation", cpu_collectives)
    jax.distributed.initialize(coordinator_address=coordinator_address,
                               num_processes=num_processes, process_id=process_id)


def process_share(n: int, index: int | None = None, count: int | None = None) -> slice:
    """The contiguous block of `n` items that process `index` of `count` (default: this
    process, `jax.process_index()` of `jax.process_count()`) takes; the blocks have equal
    length `ceil(n / count)`, the last one cut at `n`."""
    n = check_positive_int(n, "n")
    count = jax.process_count() if count is None else check_positive_int(count, "count")
    index = jax.process_index() if index is None else index
    if not 0 <= index < count:
        raise ValueError(f"index: expected an integer in [0, {count}), got {index!r}")
    size = -(-n // count)
    return slice(min(index * size, n), min((index + 1) * size, n))


def sweep_across_processes(fn, keys, settings=None, *, batch_size: int | None = None):
    """`sweep(fn, keys, settings)` with the trials split across the processes of a
    `jax.distributed` job; every process returns the whole result, `(M, R, ...)` (or
    `(R, ...)` without settings), equal to the one-process `sweep`. In a single process it
    is `sweep`."""
    from jax.experimental import multihost_utils

    keys = _key_batch(keys)
    count = jax.process_count()
    if count == 1:
        return sweep(fn, keys, settings, batch_size=batch_size)
    r = keys.shape[0]
    size = -(-r // count)
    # pad with copies of the last key so every process runs the same shape (the padded
    # trials are computed and dropped)
    padded = jnp.concatenate([keys, jnp.repeat(keys[-1:], size * count - r)])
    start = jax.process_index() * size
    local = sweep(fn, padded[start:start + size], settings, batch_size=batch_size)
    gathered = multihost_utils.process_allgather(local)  # (count, [M,] size, ...)
    axis = 0 if settings is None else 1

    def merge(x):
        x = np.asarray(x)
        x = np.moveaxis(x, 0, axis)  # ([M,] count, size, ...)
        shape = x.shape[:axis] + (count * size,) + x.shape[axis + 2:]
        return jnp.asarray(x.reshape(shape).take(np.arange(r), axis=axis))

    return jax.tree.map(merge, gathered)
