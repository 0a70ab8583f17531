"""Every model type works with every tracker, ASM and evaluation, through the shape-model
protocol alone (`models.AbstractShapeModel`; patches through `membership`).

The trackers are traced, not compiled (`jax.eval_shape`): a model that lacks something the
protocol promises, or a tracker that asks a model for more than the protocol, fails while
tracing, and tracing one configuration costs a fraction of compiling it. The shapes and
dtypes of what comes out are checked against the model. The evaluations run for real on a
few shapes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import data, eval, fit, image, models, track
from jaxshape.geometry import Similarity2D
from jaxshape.track import _condensation

_LAMP = data.lamp10(jax.random.key(3), n_examples=30).shapes
MEASURE = image.ContourMeasure(11, closed=False)
P, T, SIZE = 8, 2, (48, 64)


def _models():
    mapping = models.HybridMapping.create(10, data.LAMP10_MAPPING)
    key = jax.random.key(4)
    return {
        "pdm": models.PDM.fit(_LAMP, 0.99),
        "hybrid": models.HybridPDM.fit(_LAMP, mapping, 0.99),
        "polynomial": models.PolynomialPDM.fit(_LAMP, degree=2, variance=0.99),
        "hpdm": models.HPDM.fit(key, _LAMP, k=3, variance=0.99),
        "constraint_surface": models.ConstraintSurface.fit(key, _LAMP, k=3, space="pca",
                                                           variance=0.99),
        "nearest": models.NearestExample.fit(_LAMP),
    }


MODELS = _models()


def _trackers(model):
    fp = track.FokkerPlanck.untrained(model)
    out = {"fokker-planck": track.Condensation(model, fp, P, measure=MEASURE),
           "hybrid": track.hybrid_tracker(model, fp, P, budget=4, measure=MEASURE)}
    if isinstance(model, models.AbstractPatchModel):
        b = np.asarray(jax.vmap(model.to_params)(_LAMP))
        markov = track.MarkovDynamics.fit(model, [b[:15], b[15:]])
        out["markov"] = track.Condensation(model, markov, P, measure=MEASURE)
    return out


@pytest.mark.parametrize("name", list(MODELS))
def test_every_tracker_and_asm_trace_with_every_model(name):
    model = MODELS[name]
    frames = jnp.zeros((T,) + SIZE, jnp.float32)
    pose = Similarity2D.create((32.0, 24.0), 0.2, 0.0)
    b = jnp.zeros(model.n_params, jnp.float32)
    prepared = jax.eval_shape(lambda f: MEASURE.prepare(f, 2), frames[0])
    result = jax.eval_shape(lambda im, p, bb: fit.asm_search(model, MEASURE, im, p, bb),
                            prepared, pose, b)
    assert result.shape.shape == (model.n_landmarks, 2) and result.b.shape == b.shape
    trackers = _trackers(model)
    assert ("markov" in trackers) == isinstance(model, models.AbstractPatchModel)
    for tracker in trackers.values():
        init = track.particles(jnp.zeros((P, 4 + model.n_params), jnp.float32))
        run = jax.eval_shape(
            lambda key, f, pop, trk=tracker: _condensation._run_impl(
                trk, key, f, pop, jnp.zeros(P, jnp.float32), True),
            jax.random.key(0), frames, init)
        assert run.modal_shape.shape == (T, model.n_landmarks, 2)
        assert run.states.shape == (T, P, 4 + model.n_params)
        assert run.modal_patch.dtype == jnp.int32


@pytest.mark.parametrize("name", list(MODELS))
def test_every_evaluation_runs_with_every_model(name):
    model = MODELS[name]
    acc = eval.accuracy(model, _LAMP[:4])
    assert np.all(np.isfinite(np.asarray(acc.per_shape))) and float(acc.percent) >= 0
    # a model without a global PCA space of its own is sampled in the PDM's
    space = None if model.linear_space is not None else MODELS["pdm"]
    spec = eval.specificity(jax.random.key(0), model, _LAMP, space=space, n_samples=16,
                            chunk_size=16)
    assert np.isfinite(float(spec.error)) and spec.constrained.shape[0] == 16
    if model.variance_spectrum is None:  # a set of examples has no modes to report
        with pytest.raises(ValueError, match="model:"):
            eval.deviation_spectrum(model)
    else:
        assert len(eval.deviation_spectrum(model)) >= 1
