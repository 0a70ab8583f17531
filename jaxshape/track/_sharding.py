"""CONDENSATION with its particles sharded across devices (`jax.sharding`).

`run_sharded` places the population's particle axis across a one-axis device `Mesh`
(`NamedSharding(mesh, PartitionSpec("particles"))`), replicates the frames, and runs the
same compiled `lax.scan` as `Condensation.run`: XLA's SPMD partitioner splits every
per-particle step (propagation, constraint, fitness, the refiner) across the devices. The
random numbers do not depend on the sharding (`jax_threefry_partitionable`, on by default),
so the result equals the single-device run for the same key, up to float rounding.

What the devices exchange, per frame (`P` particles, state dimension `d`):

- resampling needs every weight: the `P` log weights (4 P bytes) are gathered (the tracker's
  `weights_sharding` is set to replicated) so every device forms the same cumulative
  weights, in the same order as one device would, and picks its particles' parents;
- the chosen parents' states move to the devices that hold their children: at most the
  `P x d` state and previous state and the `P` patches (about 8 P d bytes), usually less;
- the estimates (the highest-weight particle, the weighted mean) are one reduction each.

The frames are replicated once, before the scan, not per frame; the populations never leave
the devices unless `keep_populations` asks for them. So a frame costs `O(P d)` bytes of
communication against `O(P N S)` work (N landmarks, S samples on each normal): at P = 10,000,
d = 10 under a megabyte.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .._validation import check_key
from ._condensation import Condensation, CondensationTrack, _check_frames, _run_jit
from ._state import Particles

AXIS = "particles"


def particle_mesh(devices=None) -> Mesh:
    """A one-axis `Mesh` named `"particles"` over `devices` (default: all of
    `jax.devices()`)."""
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices: expected at least one device, got none")
    return Mesh(np.array(devices), (AXIS,))


def shard_particles(particles: Particles, mesh: Mesh) -> Particles:
    """`particles` with their leading (particle) axis split across `mesh`'s `"particles"`
    axis; the number of particles must be a multiple of the number of devices."""
    n = mesh.shape[AXIS]
    p = jnp.shape(particles.s)[0]
    if p % n:
        raise ValueError(f"particles: {p} particles cannot be split evenly over {n} devices; "
                         f"use a multiple of {n}")
    return jax.device_put(particles, NamedSharding(mesh, P(AXIS)))


def run_sharded(
    tracker: Condensation,
    key,
    frames,
    init: Particles,
    *,
    mesh: Mesh | None = None,
    log_weights=None,
    keep_populations: bool = False,
) -> CondensationTrack:
    """`tracker.run(key, frames, init)` with the particles sharded across `mesh` (default:
    `particle_mesh()`, every device). Same arguments and result as `Condensation.run`;
    `tracker.n_particles` must be a multiple of the number of devices."""
    if not isinstance(tracker, Condensation):
        raise ValueError(f"tracker: expected a Condensation, got {type(tracker).__name__}")
    key = check_key(key)
    mesh = particle_mesh() if mesh is None else mesh
    if not isinstance(mesh, Mesh) or AXIS not in mesh.shape:
        raise ValueError(f"mesh: expected a jax.sharding.Mesh with an axis named {AXIS!r} "
                         f"(particle_mesh()), got {mesh!r}")
    frames = _check_frames(frames)
    p = tracker.n_particles
    if log_weights is None:
        log_weights = jnp.zeros((p,), jnp.float32)
    tracker._check_population(init, log_weights, "init")
    # resample from replicated weights: the cumulative sums then run in one device's order
    options = dataclasses.replace(tracker.options, weights_sharding=NamedSharding(mesh, P()))
    tracker = dataclasses.replace(tracker, options=options)
    init = shard_particles(init, mesh)
    log_weights = jax.device_put(jnp.asarray(log_weights, jnp.float32),
                                 NamedSharding(mesh, P(AXIS)))
    frames = jax.device_put(frames, NamedSharding(mesh, P()))
    _, k_frames = jax.random.split(key)  # as Condensation.run
    k_frames = jax.device_put(k_frames, NamedSharding(mesh, P()))
    # the inputs carry their shardings; jit partitions the computation to follow them
    return _run_jit(tracker, k_frames, frames, init, log_weights, bool(keep_populations))
