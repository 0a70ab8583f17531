"""The hot functions compile once for a given problem size: the fitness, the
ASM search and the tracker step (and a whole tracker run) reuse one compilation for new
values, new images, new keys and even a newly fitted model of the same size.

Each test uses a frame size no other test file uses, so its first call is sure to compile
(exactly one new cache entry) whatever ran before it in the same worker.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import data, fit, geometry, image, models, pipeline, track
from jaxshape.fit import _asm
from jaxshape.image import _fitness
from jaxshape.track import _condensation

SIZE = (53, 71)


def compiled(fn) -> int:
    """How many compilations `fn` (a `jax.jit` or `equinox.filter_jit` function) holds."""
    return getattr(fn, "_cached", fn)._cache_size()


@pytest.fixture(scope="module")
def lamps():
    """Two lamp training sets -> two PDMs of the same size with different numbers."""
    a = np.asarray(data.lamp10(jax.random.key(0), n_examples=30).shapes)
    b = np.asarray(data.lamp10(jax.random.key(1), n_examples=30).shapes)
    return models.PDM.fit(a, n_modes=3), models.PDM.fit(b, n_modes=3), a


def _frame(seed):
    return np.random.default_rng(seed).random(SIZE).astype(np.float32)


def _pose(dx=0.0):
    return geometry.Similarity2D.create((35.0 + dx, 26.0), 0.15, 0.1 * dx)


def test_fitness_compiles_once_per_size(lamps):
    _, _, shapes = lamps
    shapes = shapes * 0.15 + np.array([35.0, 26.0], np.float32)
    fn = _fitness.compiled_fitness(True, 21, 1.0, False)
    before = compiled(fn)
    image.fitness(image.edge_image(_frame(0)), shapes)
    first = compiled(fn)
    assert first == before + 1
    for seed in (1, 2):  # new image, new shapes, another sigma (a traced argument)
        image.fitness(image.edge_image(_frame(seed)), shapes + seed, sigma=2.0 + seed)
    assert compiled(fn) == first
    image.fitness(image.edge_image(_frame(3)), shapes[:7])  # another batch size: one more
    assert compiled(fn) == first + 1


def test_asm_search_compiles_once_per_model_size(lamps):
    pdm_a, pdm_b, _ = lamps
    before = compiled(_asm._asm_search_jit)
    fit.asm(pdm_a, _frame(0), _pose(), n_iter=5)
    first = compiled(_asm._asm_search_jit)
    assert first == before + 1
    # New image, pose and b; and a different fitted model of the same size (models are
    # pytrees: their numbers are arguments, not constants).
    fit.asm(pdm_a, _frame(1), _pose(2.0), jnp.full(3, 0.5), n_iter=5)
    fit.asm(pdm_b, _frame(2), _pose(-1.0), n_iter=5)
    # an equal measure built anew is the same static argument
    fit.asm(pdm_b, _frame(2), _pose(-1.0), n_iter=5, measure=image.ContourMeasure())
    assert compiled(_asm._asm_search_jit) == first
    fit.asm(pdm_a, _frame(1), _pose(), n_iter=5, measure=image.ContourMeasure(n_samples=15))
    assert compiled(_asm._asm_search_jit) == first + 1  # another measure: one more
    fit.asm(pdm_a, _frame(1), _pose(), n_iter=6)  # another iteration count is static: one more
    assert compiled(_asm._asm_search_jit) == first + 2


def test_asm_track_compiles_once_per_sequence_size(lamps):
    pdm_a, pdm_b, _ = lamps
    frames = np.stack([_frame(s) for s in range(4)])
    before = compiled(_asm._track_jit)
    fit.asm_track(pdm_a, frames, _pose(), n_iter=3)
    first = compiled(_asm._track_jit)
    assert first == before + 1
    fit.asm_track(pdm_b, frames[::-1].copy(), _pose(1.0), n_iter=3)
    assert compiled(_asm._track_jit) == first


def _tracker(pdm, sd=1.5, **kw):
    dyn = track.FokkerPlanck.untrained(pdm, pose_sd=(sd, sd, 0.02, 0.03))
    return track.Condensation(pdm, dyn, 24, **kw)


@pytest.mark.parametrize("kind", ["condensation", "hybrid"])
def test_tracker_step_and_run_compile_once(lamps, kind):
    pdm_a, pdm_b, _ = lamps
    if kind == "hybrid":
        make = lambda pdm, sd: track.hybrid_tracker(  # noqa: E731
            pdm, track.FokkerPlanck.untrained(pdm, pose_sd=(sd, sd, 0.02, 0.03)), 24,
            budget=12)
    else:
        make = _tracker
    trk = make(pdm_a, 1.5)
    init = trk.init(jax.random.key(0), (35.0, 26.0), 3.0, scale=(0.1, 0.2))
    lw = jnp.zeros(24)
    before = compiled(_condensation._step_jit)
    trk.step(jax.random.key(1), init, lw, _frame(0))
    first = compiled(_condensation._step_jit)
    assert first == before + 1
    moved, lw2, _ = trk.step(jax.random.key(2), init, lw, _frame(1))
    trk.step(jax.random.key(3), moved, lw2, _frame(2))
    # Another tracker of the same sizes: other dynamics numbers, another fitted model.
    other = make(pdm_b, 3.0)
    other.step(jax.random.key(4), init, lw, _frame(3))
    assert compiled(_condensation._step_jit) == first

    frames = np.stack([_frame(s) for s in range(5)])
    before = compiled(_condensation._run_jit)
    trk.run(jax.random.key(5), frames, init)
    first = compiled(_condensation._run_jit)
    assert first == before + 1
    trk.run(jax.random.key(6), frames[::-1].copy(), moved)
    other.run(jax.random.key(7), frames, init)
    assert compiled(_condensation._run_jit) == first


def test_pipeline_steps_compile_once_and_match_the_op_by_op_result(lamps):
    """The train-and-track steps run a model's alignment and point fit as one compiled call
    per model size (new landmarks, new shapes and another model of the same size reuse it),
    with the numbers `fit_points`, `align` and `membership` give op by op."""
    _, _, shapes = lamps
    hpdm = models.HPDM.fit(jax.random.key(0), shapes, k=3, n_modes=3)
    # another model of the same size: other numbers in every float field
    other = jax.tree.map(lambda x: x * 1.01 if jnp.issubdtype(x.dtype, jnp.floating) else x,
                         hpdm)
    image_pts = shapes * 0.15 + np.array([35.0, 26.0], np.float32)
    before = compiled(pipeline._fitted_state)
    s0 = pipeline.initial_state(hpdm, image_pts[0])
    assert compiled(pipeline._fitted_state) == before + 1
    pipeline.initial_state(hpdm, image_pts[1])
    pipeline.initial_state(other, image_pts[2])
    assert compiled(pipeline._fitted_state) == before + 1
    b, pose = hpdm.fit_points(jnp.asarray(image_pts[0]))
    np.testing.assert_allclose(s0, track.state_vector(pose, b), rtol=1e-5, atol=1e-4)

    before = compiled(pipeline._aligned_params)
    runs = pipeline.parameter_runs(hpdm, image_pts, np.arange(len(shapes)), 1)
    pipeline.parameter_runs(other, image_pts[::-1].copy(), np.arange(len(shapes)), 1)
    assert compiled(pipeline._aligned_params) == before + 1
    eager = [hpdm.to_params(hpdm.align(jnp.asarray(x))[0]) for x in image_pts[:3]]
    np.testing.assert_allclose(runs[0][:3], np.stack(eager), rtol=1e-4, atol=1e-3)

    pop = pipeline.initial_population(hpdm, s0, 5)
    assert np.all(np.asarray(pop.patch) == int(hpdm.membership(jnp.asarray(s0[4:]))))


def test_a_fitted_hybrid_pdm_s_mean_is_its_mapping_s_inverse(lamps):
    """`HybridPDM.fit` places the mean (`P⁻¹(q̄)`) in one compiled call: the op-by-op
    `mapping.inverse` gives the same shape."""
    _, _, shapes = lamps
    model = models.HybridPDM.fit(shapes, models.HybridMapping.create(10, data.LAMP10_MAPPING))
    np.testing.assert_allclose(model.mean, model.mapping.inverse(model.linear.mean),
                               atol=1e-4)
