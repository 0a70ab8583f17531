"""jaxshape.fit.refine: gradient-based pose-and-shape refinement (optimistix)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxshape.fit as fit
from jaxshape import image as im
from jaxshape import models
from jaxshape.fit import _refine
from jaxshape.geometry import Similarity2D, procrustes
from jaxshape.image._profiles import as_packed, margin_for


def egg(a, b, k, n=24):
    """A counter-clockwise egg: an ellipse with one end fatter than the other."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([a * np.cos(t), b * np.sin(t) * (1 + k * np.cos(t))], -1).astype(np.float32)


@pytest.fixture(scope="module")
def scene():
    """2-mode PDM and HybridPDM of eggs; for each, a 120x160 image of one of its instances
    (the truth); and a start 5 px, 5 degrees and 5% of scale away, with the mean shape."""
    rng = np.random.default_rng(0)
    train = np.stack([egg(rng.uniform(30, 45), rng.uniform(20, 30), rng.uniform(-0.3, 0.3))
                      for _ in range(30)])
    aligned = procrustes(train).aligned
    pdm = models.PDM.fit(aligned, n_modes=2, align=False)
    # every landmark but 0 and 12 polar about landmark 0, angles from the direction of 12
    mapping = models.HybridMapping.create(24, {p: (0, 12) for p in range(1, 24) if p != 12})
    hyb = models.HybridPDM.fit(aligned, mapping, n_modes=2, align=False)
    scale = float(38 / jnp.max(pdm.mean[:, 0]))  # about 76 px long
    pose_true = Similarity2D.create((80.0, 60.0), scale, 0.15)
    start = Similarity2D.create((84.0, 57.0), 1.05 * scale, 0.15 + np.deg2rad(5.0))
    out = dict(pose_true=pose_true, start=start)
    for name, model, b in (("pdm", pdm, [1.0, -0.5]), ("hyb", hyb, [-1.0, 0.5])):
        truth = model.instance(jnp.asarray(b, jnp.float32) * model.param_sd, pose_true)
        img = im.render_shape(jax.random.key(0), truth, (120, 160), blur=1.0)
        out[name] = dict(model=model, truth=truth, img=img)
    return out


def rms_error(shape, truth):
    return float(jnp.sqrt(jnp.mean(jnp.sum((shape - truth) ** 2, -1))))


# The PDM goes with the fitness energy and the hybrid model with least squares to keep the
# compilations (about 10 s each on this CPU) few. Measured for the other two pairs: PDM with
# least squares 0.13 px; the hybrid with the fitness energy fits the contour to 0.5 px but
# leaves the landmarks 2.4 px off along it (a mode that slides them; see `refine`).
@pytest.mark.parametrize("name, energy, max_error", [("pdm", "fitness", 1.0),
                                                     ("hyb", "least_squares", 0.3)])
def test_refine_converges_on_a_clean_image(scene, name, energy, max_error):
    model, truth, img = scene[name]["model"], scene[name]["truth"], scene[name]["img"]
    start = scene["start"]
    initial = rms_error(model.instance(jnp.zeros(2), start), truth)
    r = fit.refine(model, img, start, energy=energy)
    final = rms_error(r.shape, truth)
    assert initial > 5.0
    assert final < max_error, (energy, initial, final, int(r.n_steps))
    start_fitness = im.fitness(im.edge_image(img), model.instance(jnp.zeros(2), start))
    assert r.fitness > 0.75 and r.fitness > start_fitness + 0.2
    np.testing.assert_allclose(r.shape, model.instance(r.b, r.pose), atol=1e-4)
    assert r.shape.shape == (24, 2) and r.b.shape == (2,) and r.n_steps > 0
    assert r.n_steps.dtype == jnp.int32 and r.converged.dtype == jnp.bool_
    if energy == "least_squares":
        assert bool(r.converged)
    # same inputs, same outputs
    again = fit.refine(model, img, start, energy=energy)
    assert all(np.array_equal(u, v) for u, v in zip(jax.tree.leaves(r), jax.tree.leaves(again)))


def test_refine_many_equals_a_loop_of_refine(scene):
    model, truth, img = scene["hyb"]["model"], scene["hyb"]["truth"], scene["hyb"]["img"]
    start = scene["start"]
    shifts = jnp.asarray([[0.0, 0.0], [-6.0, 4.0], [3.0, 5.0]], jnp.float32)
    poses = jax.vmap(Similarity2D)(start.translation + shifts, jnp.full(3, start.scale),
                                   start.angle + jnp.asarray([0.0, -0.1, 0.05], jnp.float32))
    bs = jnp.asarray([[0.0, 0.0], [5.0, -3.0], [-2.0, 1.0]], jnp.float32)
    many = fit.refine_many(model, img, poses, bs, energy="least_squares")
    assert many.shape.shape == (3, 24, 2) and many.pose.scale.shape == (3,)
    for p in range(3):
        pose = jax.tree.map(lambda leaf, p=p: leaf[p], poses)
        one = fit.refine(model, img, pose, bs[p], energy="least_squares")
        assert rms_error(one.shape, truth) < 0.3
        # Equal to well within the solvers' tolerances: float32 rounding differs between the
        # batched and the single program, which can move the step at which a solve stops.
        np.testing.assert_allclose(many.shape[p], one.shape, atol=1e-2)
        np.testing.assert_allclose(many.b[p] / model.param_sd, one.b / model.param_sd,
                                   atol=1e-3)
        np.testing.assert_allclose(many.fitness[p], one.fitness, atol=1e-3)
        np.testing.assert_allclose(many.energy[p], one.energy, rtol=1e-2)


def test_fitness_energy_gradient_matches_finite_differences(scene):
    """The gradient jax takes of the energy BFGS minimises, against central differences, on
    a smooth (blurred) image where the bilinear creases are small."""
    model = scene["pdm"]["model"]
    img = im.render_shape(jax.random.key(1), scene["pdm"]["truth"], (120, 160), blur=3.0)
    edges = as_packed(im.edge_image(img), margin_for(21, 1.0))
    measure = im.ContourMeasure()
    p = scene["start"]
    y = jnp.concatenate([p.translation, jnp.log(p.scale)[None], p.angle[None],
                         jnp.asarray([0.5, -0.5], jnp.float32)])
    h = 0.05

    @jax.jit
    def grad_and_differences():
        scale = _refine._scales(model, y, 1.0)  # differentiate in the solver's pixel units

        def energy(u):
            return _refine._fitness_energy(y + u / scale, model, measure, edges,
                                           jnp.float32(5.0), jnp.float32(0.05), jnp.float32(1.0))

        steps = h * jnp.eye(6, dtype=jnp.float32)
        values = jax.vmap(energy)(jnp.concatenate([steps, -steps]))
        return jax.grad(energy)(jnp.zeros(6)), (values[:6] - values[6:]) / (2 * h)

    grad, fd = grad_and_differences()
    assert float(jnp.max(jnp.abs(grad))) > 1e-3
    # float32, and the bilinear surface's creases: a few per cent at most (measured: 1%)
    assert float(jnp.linalg.norm(grad - fd)) < 0.05 * float(jnp.linalg.norm(grad)), (grad, fd)


def test_blank_image_gives_a_finite_result(scene):
    start = scene["start"]
    blank = np.full((120, 160), 0.5, np.float32)
    for name, energy in (("pdm", "fitness"), ("hyb", "least_squares")):
        r = fit.refine(scene[name]["model"], blank, start, jnp.asarray([3.0, -2.0]),
                       energy=energy)
        assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree.leaves(r)
                   if jnp.issubdtype(leaf.dtype, jnp.floating))
        assert float(r.fitness) == 0.0
        # nothing but the prior acts: the pose stays, b shrinks towards the mean
        np.testing.assert_allclose(r.pose.translation, start.translation, atol=1e-3)
        assert float(jnp.sum(r.b**2)) <= 13.0 + 1e-3


def test_bad_arguments_raise_naming_them(scene):
    pdm, img, start = scene["pdm"]["model"], scene["pdm"]["img"], scene["start"]
    cases = [
        ("image", dict(image=img[None])),
        ("image", dict(image=np.where(img > 0.5, np.nan, img))),
        ("pose", dict(pose=(80.0, 60.0))),
        ("pose", dict(pose=Similarity2D.create((80.0, 60.0), -1.0, 0.0))),
        ("b", dict(b=jnp.zeros(3))),
        ("energy", dict(energy="snake")),
        ("solver", dict(solver="levenberg_marquardt")),  # a least-squares solver for fitness
        ("solver", dict(energy="least_squares", solver="bfgs")),
        ("n_steps", dict(n_steps=0)),
        ("n_outer", dict(n_outer=-1)),
        ("prior", dict(prior=-1.0)),
        ("edges", dict(edges=img[:10])),
        ("measure", dict(measure={"n_samples": 21})),
        ("parts", dict(measure=im.ContourMeasure(parts=((0, 2), (2, 4))))),
    ]
    for name, kw in cases:
        args = dict(image=img, pose=start) | kw
        with pytest.raises(ValueError, match=name):
            fit.refine(pdm, args.pop("image"), args.pop("pose"), **args)
    with pytest.raises(ValueError, match="poses"):
        fit.refine_many(pdm, img, start)  # no leading axis
    with pytest.raises(ValueError, match="bs"):
        fit.refine_many(pdm, img, jax.tree.map(lambda v: v[None], start), jnp.zeros((2, 2)))
    with pytest.raises(ValueError, match="options"):
        fit.refine_many(pdm, img, jax.tree.map(lambda v: v[None], start), steps=3)
    pdm3d = models.PDM(jnp.zeros((6, 3)), jnp.eye(18, 2), jnp.ones(2), jnp.ones(2))
    with pytest.raises(ValueError, match="model"):
        fit.refine(pdm3d, img, start)
