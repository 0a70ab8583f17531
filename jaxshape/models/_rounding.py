"""The rounding the constraints' inside tests allow for, so that constraining a constrained
point leaves it where it is (idempotent by construction, on any machine)."""

from __future__ import annotations

import jax.numpy as jnp


def machine_eps(*arrays) -> float:
    """The machine epsilon of the coarsest floating dtype among `arrays` (a Python float: a
    constant of the compiled program)."""
    return max(float(jnp.finfo(a.dtype).eps) for a in arrays)
