"""Numerical robustness: float32 agrees with float64; degenerate shapes,
zero-variance modes and clusters of one give finite models or a clear error; NaN or infinite
pixels are rejected at the boundary and, inside compiled code, never reach a tracker's state;
trackers survive blank and saturated frames and find an object that left the image and came
back. The 10,000-frame run (no NaN, no drift, flat memory) is `test_scale.py`'s."""

import _scale_scene as scene
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import data, fit, geometry, image, models, track

LAMP = np.asarray(data.lamp10(jax.random.key(0), n_examples=30).shapes)


def finite(tree) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(leaf)))) for leaf in jax.tree.leaves(tree)
               if jnp.issubdtype(jnp.result_type(leaf), jnp.floating))


# --- float32 against float64 ---------------------------------------------------------------


def test_float32_agrees_with_float64():
    """Generalised Procrustes, the PDM (its PCA is float64 throughout), the similarity
    estimate and the fitness run in float64 when JAX allows it; the float32 results agree
    to float32 accuracy."""
    x64 = LAMP.astype(np.float64) + np.random.default_rng(0).normal(0, 0.3, LAMP.shape)
    x32 = x64.astype(np.float32)
    frame = np.asarray(image.render_shape(jax.random.key(0), LAMP[0] * 0.2 + [40, 30],
                                          (60, 80), noise=0.05), np.float64)
    shapes = x64[:8] * 0.2 + np.array([40.0, 30.0])
    with jax.enable_x64(True):
        g64 = geometry.procrustes(x64)
        p64 = models.PDM.fit(x64, 0.95)
        s64 = geometry.estimate_similarity(jnp.asarray(x64[0]), jnp.asarray(x64[1]))
        f64 = image.fitness(image.edge_image(frame), shapes)
        assert g64.mean.dtype == jnp.float64 and s64.scale.dtype == jnp.float64
    g32 = geometry.procrustes(x32)
    p32 = models.PDM.fit(x32, 0.95)
    s32 = geometry.estimate_similarity(jnp.asarray(x32[0]), jnp.asarray(x32[1]))
    f32 = image.fitness(image.edge_image(frame.astype(np.float32)), shapes.astype(np.float32))
    size = float(np.abs(g64.mean).max())
    np.testing.assert_allclose(g32.mean, g64.mean, atol=2e-5 * size)
    np.testing.assert_allclose(g32.aligned, g64.aligned, atol=5e-5 * size)
    assert p32.n_params == p64.n_params
    np.testing.assert_allclose(p32.variances, p64.variances, rtol=1e-3)
    np.testing.assert_allclose(np.abs(p32.modes), np.abs(p64.modes), atol=1e-3)
    np.testing.assert_allclose([s32.scale, s32.angle], [s64.scale, s64.angle], rtol=1e-5,
                               atol=1e-6)
    np.testing.assert_allclose(f32, f64, atol=1e-5)


# --- degenerate shapes, zero-variance modes, clusters of one ---------------------------------


def test_degenerate_training_shape_is_rejected_by_index():
    bad = LAMP.copy()
    bad[7] = bad[7].mean(0)  # every landmark at one point
    with pytest.raises(ValueError, match=r"shapes: expected .* spread out, got example\(s\) \[7\]"):
        models.PDM.fit(bad)


def test_collinear_and_identical_training_sets_give_finite_models():
    line = LAMP.copy()
    line[..., 1] = 0.0  # every shape on the x axis
    pdm = models.PDM.fit(line, 0.99)
    assert finite(pdm) and pdm.n_params >= 1
    assert np.allclose(np.asarray(pdm.mean)[:, 1], 0.0, atol=1e-4)  # the model stays on it
    same = models.PDM.fit(np.repeat(LAMP[:1], 6, axis=0))  # no variation at all
    assert finite(same)
    np.testing.assert_allclose(same.variances, 0.0, atol=1e-6)
    np.testing.assert_allclose(same.from_params(same.constrain(jnp.ones(same.n_params))),
                               same.mean, atol=1e-4)  # a zero-variance mode cannot move


@pytest.mark.parametrize("limit", ["box", "mahalanobis"])
def test_zero_variance_modes_constrain_to_finite_values(limit):
    """Asking for every mode includes directions with (numerically) zero variance: the
    constraint keeps them finite and at most the training spread."""
    pdm = models.PDM.fit(LAMP, n_modes=19, limit=limit)
    assert float(pdm.variances[-1]) < 1e-6 * float(pdm.variances[0])
    b = pdm.constrain(jnp.full(19, 1e3))
    assert finite(b)
    m2 = float(jnp.sum(b**2 / jnp.maximum(pdm.variances, 1e-30)))
    if limit == "mahalanobis":
        assert m2 <= pdm.n_sd**2 * (1 + 1e-3)
    else:
        assert np.all(np.abs(np.asarray(b)) <= pdm.n_sd * np.asarray(pdm.sd) * (1 + 1e-5))


def test_degenerate_shapes_in_the_hot_path_stay_finite():
    """A particle's shape may collapse to a point or a line: normals, the fitness and the
    similarity estimate stay finite (scale 0 for a point source, as documented)."""
    point = jnp.full((10, 2), 30.0)
    line = jnp.stack([jnp.linspace(10, 50, 10), jnp.full(10, 30.0)], -1)
    edges = image.edge_image(np.asarray(image.render_shape(jax.random.key(0), LAMP[0] * 0.2
                                                           + [40, 30], (60, 80))))
    for shape in (point, line):
        assert finite(geometry.contour_normals(shape))
        assert finite(image.fitness(edges, shape))
        assert finite(image.smooth_fitness(edges, shape))
    est = geometry.estimate_similarity(point, jnp.asarray(LAMP[0]))
    assert finite(est) and float(est.scale) == 0.0


def test_clusters_of_one():
    """k = E: every shape its own cluster (inertia 0); an HPDM with single-shape patches is
    finite and its constraint keeps each training shape's parameters in a patch."""
    hpdm = models.HPDM.fit(jax.random.key(1), LAMP, k=30)
    assert finite(hpdm)
    # the training parameters the fit clustered (so k-means reuses the fit's compilation)
    b = jax.vmap(hpdm.to_params)(jnp.asarray(geometry.procrustes(LAMP).aligned))
    res = models.kmeans(jax.random.key(0), b, 30)
    assert float(res.inertia) == pytest.approx(0.0, abs=1e-6)
    assert sorted(np.asarray(res.labels).tolist()) == list(range(30))

    def constrain_and_place(v):
        out = hpdm.constrain(v)
        return out, hpdm.membership(out)

    out, patch = jax.jit(jax.vmap(constrain_and_place))(b)
    assert finite(out)
    assert np.all((np.asarray(patch) >= 0) & (np.asarray(patch) < 30))


# --- non-finite pixels -------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_pixels_are_rejected_at_every_image_entry(bad):
    frame = np.zeros((40, 50), np.float32)
    frame[3, 4] = bad
    pdm = models.PDM.fit(LAMP, n_modes=2)
    trk = track.Condensation(pdm, track.FokkerPlanck.untrained(pdm), 8)
    pose = geometry.Similarity2D.create((25.0, 20.0), 0.1, 0.0)
    for name, call in [
        ("image", lambda: image.edge_image(frame)),
        ("edges", lambda: image.fitness(frame, LAMP[0])),
        ("image", lambda: image.ContourMeasure().prepare(frame)),
        ("image", lambda: fit.asm(pdm, frame, pose)),
        ("frames", lambda: fit.asm_track(pdm, frame[None], pose)),
        ("frames", lambda: trk.run(jax.random.key(0), frame[None])),
    ]:
        with pytest.raises(ValueError, match=f"{name}: expected finite values"):
            call()


def test_non_finite_pixels_inside_compiled_code_never_reach_the_state():
    """Inside someone's `jit` the checks cannot run: a frame full of NaN and inf gives those
    particles fitness 0 (uniform weights), and the population stays finite."""
    trk = scene.tracker(32)
    init = scene.init(trk)
    frame = np.asarray(scene.frames(1)[0]).copy()
    frame[::3, ::2] = np.nan
    frame[1::4] = np.inf
    step = jax.jit(lambda key, particles, lw, image: trk.step(key, particles, lw, image))
    moved, lw, est = step(jax.random.key(0), init, jnp.zeros(32), jnp.asarray(frame))
    assert finite(moved) and finite(lw) and finite(est)


# --- hostile sequences ---------------------------------------------------------------------

SIZE = (96, 128)


def _render(x, y, t):
    pdm = scene.pdm()
    b = pdm.to_params(scene.ellipse(12.0, 9.0))
    pose = geometry.Similarity2D.create((x, y), 1.0, 0.1)
    return np.asarray(image.render_shape(jax.random.key(t), pose.apply(pdm.from_params(b)),
                                         SIZE, noise=0.02))


@pytest.fixture(scope="module")
def exit_and_return():
    """The ellipse sits at x = 60, leaves through the right edge at 4 px a frame, is gone for
    20 frames, and comes back through the left edge to rest at x = 30 (90 frames)."""
    xs = np.concatenate([np.full(5, 60.0), np.linspace(60, 160, 26), np.full(20, 300.0),
                         np.linspace(-20, 30, 11), np.full(28, 30.0)])
    return np.stack([_render(x, 48.0, t) for t, x in enumerate(xs)]), xs


def _run(frames, n=128, **kw):
    pdm = scene.pdm()
    dyn = track.FokkerPlanck.untrained(pdm, pose_sd=(1.5, 1.5, 0.02, 0.03))
    trk = track.Condensation(pdm, dyn, n, measure=image.ContourMeasure(smooth=0.0),
                             options=track.CondensationOptions(likelihood="exponential", **kw))
    init = trk.init(jax.random.key(1), (60.0, 48.0), 3.0, scale=(0.9, 1.1), angle=(0.0, 0.2))
    return trk.run(jax.random.key(0), frames, init, keep_populations=True)


def test_reseeding_finds_an_object_that_left_and_came_back(exit_and_return):
    """Plain CONDENSATION follows the object out and keeps looking where it left (more than
    20 px off at the end); with 5% of the particles drawn afresh over the frame each frame
    (`reseed`) and the population kept in the frame (`confine`, with the object's plausible
    scales), it is back on the object within 2 px for the last 20 frames. Nothing is NaN
    either way."""
    frames, xs = exit_and_return
    plain = _run(frames)
    robust = _run(frames, reseed=0.05, confine=True, scale_range=(0.8, 1.25))
    for res in (plain, robust):
        assert finite(res.modal_state) and finite(res.states)
    err_plain = np.abs(np.asarray(plain.modal_state)[-20:, 0] - xs[-20:])
    err_robust = np.abs(np.asarray(robust.modal_state)[-20:, 0] - xs[-20:])
    assert np.median(err_plain) > 20.0
    assert err_robust.max() < 2.0
    # `confine` keeps every particle's translation in the frame and its scale in range.
    s = np.asarray(robust.states)
    assert s[..., 0].min() >= 0 and s[..., 0].max() <= SIZE[1] - 1
    assert s[..., 1].min() >= 0 and s[..., 1].max() <= SIZE[0] - 1
    assert np.all(np.exp(s[..., 2]) >= 0.8 - 1e-5) and np.all(np.exp(s[..., 2]) <= 1.25 + 1e-5)


def test_trackers_survive_blank_and_saturated_frames():
    """A sequence with blank (all 0), saturated (all 1) and half-saturated stretches between
    normal frames: CONDENSATION, the hybrid tracker and ASM tracking stay finite, and the
    CONDENSATION estimate is back on the object once it is visible again."""
    pdm = scene.pdm()
    good = np.asarray(scene.frames(1)[0])  # the object at (24, 24)
    half = good.copy()
    half[:, :32] = 1.0
    frames = np.stack([good] * 4 + [np.zeros_like(good)] * 4 + [np.ones_like(good)] * 4
                      + [half] * 3 + [good] * 5).astype(np.float32)
    trk = scene.tracker(64)
    res = trk.run(jax.random.key(0), frames, scene.init(trk))
    assert finite(res)
    np.testing.assert_allclose(res.ess[4:12], 64, rtol=1e-3)  # no evidence: uniform weights
    assert np.all(np.abs(np.asarray(res.modal_state)[-3:, :2] - 24.0) < 4.0)
    hybrid = track.hybrid_tracker(pdm, track.FokkerPlanck.untrained(pdm), 16, budget=8)
    assert finite(hybrid.run(jax.random.key(1), frames, scene.init(hybrid)))
    pose = geometry.Similarity2D.create((24.0, 24.0), 1.0, 0.1)
    asm = fit.asm_track(pdm, frames, pose, n_iter=5)
    assert finite(asm)
