"""A small tracking problem the scale tests and their helper processes share: a 16-landmark
ellipse PDM, a disc-like ellipse moving across small rendered frames, a CONDENSATION tracker
with untrained Fokker-Planck dynamics, and a sweep function over pose-noise settings."""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxshape import image, models, track
from jaxshape.geometry import Similarity2D

SIZE = (48, 64)
TH = jnp.linspace(0, 2 * jnp.pi, 16, endpoint=False)


def ellipse(a, b):
    return jnp.stack([a * jnp.cos(TH), -b * jnp.sin(TH)], -1)


@functools.cache
def pdm():
    with jax.ensure_compile_time_eval():
        ab = np.random.default_rng(0).uniform(8, 13, (30, 2))
        return models.PDM.fit(np.stack([np.asarray(ellipse(a, b)) for a, b in ab]), n_modes=2)


@functools.cache
def frames(n: int = 6, start=(24.0, 24.0), step=(1.5, 0.5)) -> jnp.ndarray:
    """`n` rendered frames (concrete even when first asked for inside a trace)."""
    with jax.ensure_compile_time_eval():
        m = pdm()
        b = m.to_params(ellipse(12.0, 9.0))
        out = []
        for t in range(n):
            pose = Similarity2D.create((start[0] + step[0] * t, start[1] + step[1] * t), 1.0,
                                       0.1)
            out.append(image.render_shape(jax.random.key(t), pose.apply(m.from_params(b)),
                                          SIZE, noise=0.02))
        return jnp.stack(out)


def tracker(n_particles: int = 32) -> track.Condensation:
    dyn = track.FokkerPlanck.untrained(pdm(), pose_sd=(1.5, 1.5, 0.02, 0.03))
    return track.Condensation(pdm(), dyn, n_particles, measure=image.ContourMeasure(smooth=0.0),
                              options=track.CondensationOptions(likelihood="exponential"))


def init(trk, key=None, centre=(24.0, 24.0)):
    key = jax.random.key(1) if key is None else key
    return trk.init(key, centre, 3.0, scale=(0.9, 1.1), angle=(0.0, 0.2))


@functools.cache
def _sweep_setup():
    with jax.ensure_compile_time_eval():
        trk = tracker()
        return trk, init(trk)


def sweep_fn(key, noise_scale):
    """One trial of a sweep: the frames with extra noise from `key`, tracked with the pose
    noise scaled by the setting; the mean modal fitness and the final modal position."""
    trk, pop = _sweep_setup()
    trk = eqx.tree_at(lambda t: t.dynamics.B, trk, trk.dynamics.B * noise_scale)
    k_noise, k_run = jax.random.split(key)
    f = jnp.clip(frames(4) + 0.03 * jax.random.normal(k_noise, (4,) + SIZE), 0.0, 1.0)
    res = track._condensation._run_impl(trk, k_run, f, pop, jnp.zeros(32), False)
    return {"fitness": jnp.mean(res.modal_fitness), "xy": res.modal_state[-1, :2]}


SETTINGS = jnp.array([0.5, 1.0, 2.0])


def sweep_keys(n: int = 5):
    return jax.random.split(jax.random.key(42), n)
