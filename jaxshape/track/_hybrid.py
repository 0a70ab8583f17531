r"""The hybrid stochastic + deterministic tracker (Heap 1998, §5.5, Fig 5.7).

After CONDENSATION's propagation step every new candidate shape is refined by a few ASM
iterations (`jaxshape.fit.asm_iteration`), "the number of iterations applied to each shape
proportional to its fitness ... a fixed number of iterations shared out in order to keep the
tracker running at a steady rate" (the thesis: 50 cycles over 50 particles per frame). The
population is then reweighted by the refined shapes' fitness.

`ASMRefiner` is that step, plugged into `Condensation` as its `refiner`:

- **Allocation.** With fitness `f_i >= 0` and a budget `B`, particle `i`'s quota is
  `q_i = B f_i / Σ_j f_j`; it gets `⌊q_i⌋` iterations, and the `B - Σ⌊q_i⌋` left over go one
  each to the largest remainders `q_i - ⌊q_i⌋` (the largest-remainder method; ties to the
  lower index), so exactly `B` iterations are given out. A particle is given at most
  `max_per_particle`; what a cap cuts off is not passed on (documented loss, so the cost per
  frame never exceeds `B`). All-zero fitness shares the budget equally.
- **Execution at the budget's cost.** Every particle's ASM search state (`fit.ASMState`,
  its profiles included) is made once and carried between rounds. The iterations run in
  rounds of `W = ⌈B / cap⌉` lanes (`cap` = `max_per_particle`): each round gives one
  iteration to each of the `W` particles with the most iterations still owed (ties to the
  lower index), gathered into one vmapped ASM iteration and scattered back. Serving the
  longest queues first finishes in `max(max_i n_i, ⌈B / W⌉) <= cap` rounds (unit-length
  chains on `W` machines), so a frame costs at most `W cap <= B + cap - 1` iteration slots
  whatever the shares: the cost follows the budget, not the particle count times the
  largest share.
- The refined state replaces the particle's `s` (its `s_prev`, the previous frame, is kept);
  an HPDM particle's patch becomes the nearest patch of its refined shape.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from .._validation import check_positive_int
from ..fit import ASMOptions, ASMState, asm_start, asm_step
from ..image import ContourMeasure, PreparedImage
from ._state import POSE_DIM, Particles, pose_of, state_vector


def allocate(fitness: Float[Array, " P"], budget: int, max_per_particle: int) -> Int[Array, " P"]:
    """ASM iterations per particle: `budget` shared in proportion to `fitness` by the
    largest-remainder method, each capped at `max_per_particle` (module docstring)."""
    f = jnp.where(jnp.isfinite(fitness), jnp.maximum(fitness, 0.0), 0.0)
    total = jnp.sum(f)
    n = f.shape[0]
    share = jnp.where(total > 0, f / jnp.where(total > 0, total, 1.0), jnp.float32(1.0 / n))
    quota = budget * share
    base = jnp.floor(quota)
    left = jnp.int32(budget) - jnp.sum(base).astype(jnp.int32)
    remainder = quota - base
    # rank by remainder, descending, ties to the lower index (a stable sort)
    order = jnp.argsort(-remainder, stable=True)
    rank = jnp.zeros(n, jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))
    extra = (rank < left).astype(jnp.int32)
    return jnp.minimum(base.astype(jnp.int32) + extra, jnp.int32(max_per_particle))


class ASMRefiner(eqx.Module):
    """The §5.5 refinement step for `Condensation(refiner=...)`: a fixed budget of ASM
    iterations per frame, shared among the particles in proportion to their fitness (module
    docstring).

    **Fields (all static):**
    - `budget`: ASM iterations shared out per frame (the thesis: 50).
    - `max_per_particle`: the most any one particle gets, and the most rounds a frame
      runs. Each round has a fixed cost besides its lanes' work, so fewer, wider rounds are
      cheaper: at the thesis's 50 iterations over 50 particles, 4 (13 lanes, 4 rounds)
      costs about 0.7x the refinement of 8 (7 lanes, 8 rounds) on a CPU
      (`benchmarks/fig5_8.py`); with fitness in `[0, 1]` a quota above 4 is rare.
    - `options`: the `ASMOptions` of each iteration (its `weighting` and `shape_update`;
      `n_iter`, `tol` and `history` are not used). The profiles and edges are the tracker's
      own `measure`, passed in each call, so the refiner measures as the tracker scores.
    """

    budget: int = eqx.field(static=True, default=50)
    max_per_particle: int = eqx.field(static=True, default=4)
    options: ASMOptions = eqx.field(static=True, default=ASMOptions())

    def __check_init__(self):
        check_positive_int(self.budget, "budget")
        check_positive_int(self.max_per_particle, "max_per_particle")
        if not isinstance(self.options, ASMOptions):
            raise ValueError(f"options: expected a jaxshape.fit.ASMOptions, got "
                             f"{type(self.options).__name__}")

    @property
    def lanes(self) -> int:
        """`W = ⌈budget / max_per_particle⌉`, the particles iterated together in a round."""
        return -(-self.budget // self.max_per_particle)

    def __call__(self, key, model, measure: ContourMeasure, particles: Particles,
                 fitness: Float[Array, " P"], image: PreparedImage) -> Particles:
        """Refine a population `(P, d)` on the frame's `PreparedImage` (its finest level)."""
        del key  # deterministic
        grey = image.grey[0]
        opts = self.options
        counts = allocate(fitness, self.budget, self.max_per_particle)
        lanes = min(self.lanes, counts.shape[0])
        # every particle's search state, profiles included, carried between rounds (so each
        # round's samples feed one consumer: the carry)
        state = jax.vmap(lambda s: asm_start(model, measure, grey, pose_of(s), s[POSE_DIM:]))(
            particles.s)

        def cond(carry):
            return jnp.any(carry[0] > 0)

        def body(carry):
            owed, state = carry
            index, active = serve(owed, lanes)
            old = jax.tree.map(lambda leaf: leaf[index], state)
            new = jax.vmap(lambda st: _step(model, measure, grey, st, opts))(old)
            keep = jax.tree.map(
                lambda n, o: jnp.where(active.reshape((-1,) + (1,) * (n.ndim - 1)), n, o),
                new, old)
            state = jax.tree.map(lambda leaf, k: leaf.at[index].set(k), state, keep)
            return owed.at[index].add(-active.astype(owed.dtype)), state

        _, state = lax.while_loop(cond, body, (counts, state))
        s = state_vector(state.pose, state.b)
        patch = jax.vmap(model.membership)(s[:, POSE_DIM:]).astype(jnp.int32)
        return Particles(s, particles.s_prev, patch)


def serve(owed: Int[Array, " P"], lanes: int) -> tuple[Int[Array, " W"], Bool[Array, " W"]]:
    """One round of the refiner's schedule: the `lanes` particles owed the most iterations
    (ties to the lower index), and which of them are owed any. Distinct indices, so their
    updates can be scattered back together."""
    _, index = lax.top_k(owed, lanes)
    return index, owed[index] > 0


def _step(model, measure, grey, state: ASMState, options) -> ASMState:
    new, _ = asm_step(model, measure, grey, state, options)
    # an iteration that collapses the scale (or meets no edges in a degenerate frame) leaves
    # the particle where it was rather than poisoning the population with NaN
    ok = (jnp.all(jnp.isfinite(state_vector(new.pose, new.b))) & (new.pose.scale > 0)
          & jnp.all(jnp.isfinite(new.profile)))
    return jax.tree.map(lambda n, o: jnp.where(ok, n, o), new, state)


def hybrid_tracker(
    model,
    dynamics,
    n_particles: int = 50,
    *,
    budget: int = 50,
    max_per_particle: int = 4,
    asm_options: ASMOptions = ASMOptions(),
    measure: ContourMeasure = ContourMeasure(),
    options=None,
):
    """The §5.5 hybrid tracker: `Condensation(model, dynamics, n_particles, measure=measure,
    options=options, refiner=ASMRefiner(budget, max_per_particle, asm_options))` (the
    thesis: 50 particles, 50 ASM cycles per frame); `options` a `CondensationOptions`
    (default: its defaults). The refiner's ASM iterations measure with the tracker's
    `measure`."""
    from ._condensation import Condensation, CondensationOptions

    refiner = ASMRefiner(budget, max_per_particle, asm_options)
    return Condensation(model, dynamics, n_particles, measure=measure,
                        options=CondensationOptions() if options is None else options,
                        refiner=refiner)
