"""Active Shape Model search: the updates against their closed forms, convergence on rendered
images, the hybrid update along its arc (eq 3.10), HPDM constraints, tracking, bad input."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import fit, image, models
from jaxshape.fit._asm import _pose_update, _shape_update
from jaxshape.geometry import Similarity2D, estimate_similarity

TH = jnp.linspace(0, 2 * jnp.pi, 40, endpoint=False)
M = image.ContourMeasure()


def _blob(p):
    """A closed 40-landmark blob, counter-clockwise on screen (y down)."""
    r = 1 + p[0] * jnp.cos(2 * TH) + p[1] * jnp.sin(3 * TH) + p[2] * jnp.cos(TH)
    return jnp.stack([r * jnp.cos(TH), -r * jnp.sin(TH)], -1) * 50


@pytest.fixture(scope="module")
def blobs():
    params = jax.random.uniform(jax.random.key(0), (100, 3), minval=-0.3, maxval=0.3)
    shapes = jax.vmap(_blob)(params)
    return shapes, models.PDM.fit(shapes, variance=0.99)


@pytest.fixture(scope="module")
def scene(blobs):
    """A rendered blob (not a training shape) with its true pose and landmarks."""
    _, pdm = blobs
    truth = _blob(jnp.array([0.225, -0.15, 0.075]))
    b_true = pdm.to_params(pdm.align(truth)[0])
    pose = Similarity2D.create((160.0, 120.0), 1.0, 0.1)
    X = pose.apply(pdm.from_params(b_true))
    img = image.render_shape(jax.random.key(1), X, (240, 320), blur=1.0)
    return img, pose, X


def _err(a, b):
    return float(jnp.mean(jnp.linalg.norm(a - b, axis=-1)))


def _offset(pose, dx, dy, degrees, scale=1.0):
    return Similarity2D(pose.translation + jnp.array([dx, dy], jnp.float32),
                        pose.scale * scale, pose.angle + jnp.deg2rad(degrees))


# ---- the update equations -----------------------------------------------------------------


def test_weighted_pose_update_recovers_a_similarity_exactly(blobs):
    """Eqs 6.8-6.12: suggested movements that are exactly a similarity give that similarity."""
    _, pdm = blobs
    pose = Similarity2D.create((100.0, 80.0), 1.2, 0.3)
    X = pose.apply(pdm.mean)
    move = Similarity2D.create((0.0, 0.0), 1.04, 0.05)
    # a similarity about the pose's origin, then a shift
    target = move.apply(X - pose.translation) + pose.translation + jnp.array([2.0, -3.0])
    W = jax.random.uniform(jax.random.key(2), (40,), minval=0.2, maxval=1.0)
    normals = jnp.zeros_like(X)
    new = _pose_update(pose, X, target - X, W, normals, "weighted")
    np.testing.assert_allclose(new.apply(pdm.mean), target, atol=2e-3)
    # and agrees with the weighted least-squares similarity (Umeyama) on noisy movements
    noisy = target + 0.5 * jax.random.normal(jax.random.key(3), X.shape)
    new = _pose_update(pose, X, noisy - X, jnp.ones(40), normals, "weighted")
    ref = estimate_similarity(pdm.mean, noisy)
    np.testing.assert_allclose(new.angle, ref.angle, atol=1e-3)
    np.testing.assert_allclose(new.translation, ref.translation, atol=0.05)


def test_thesis_pose_update_is_first_order_exact(blobs):
    """Eqs 2.7-2.10: for a small similarity the averaged ratios recover it to first order."""
    _, pdm = blobs
    pose = Similarity2D.create((100.0, 80.0), 1.0, 0.0)
    X = pose.apply(pdm.mean)
    for eps in (1e-2, 1e-3):
        move = Similarity2D.create((0.0, 0.0), 1 + eps, eps)
        target = move.apply(X - pose.translation) + pose.translation
        new = _pose_update(pose, X, target - X, jnp.ones(40), jnp.zeros_like(X), "none")
        # s(1 + ds) with ds ≈ (1+ε)cos ε - 1, dθ ≈ (1+ε) sin ε: errors O(ε²)
        assert abs(float(new.scale) - (1 + eps)) < 2 * eps**2
        assert abs(float(new.angle) - eps) < 2 * eps**2


@pytest.mark.parametrize("n", [7, 100])
def test_thesis_pose_update_matches_eqs_2_7_to_2_10_in_numpy(n):
    """The update against the equations written out in float64 NumPy, for few landmarks
    (one plain sum) and for 100 (summed in rows, `_reduce.split_sum`)."""
    rng = np.random.default_rng(n)
    X = rng.normal(0, 40, (n, 2)) + (120.0, 90.0)
    dX = rng.normal(0, 2, (n, 2))
    pose = Similarity2D.create((118.0, 93.0), 1.3, 0.4)
    new = _pose_update(pose, jnp.asarray(X, jnp.float32), jnp.asarray(dX, jnp.float32),
                       jnp.ones(n), jnp.zeros((n, 2)), "none")
    u = np.array([118.0, 93.0])
    du = dX.mean(axis=0)
    a, e = X - u, dX - du
    r2 = np.sum(a * a, axis=1)
    ds = np.mean(np.sum(e * a, axis=1) / r2)
    dtheta = np.mean((e[:, 1] * a[:, 0] - e[:, 0] * a[:, 1]) / r2)
    np.testing.assert_allclose(new.translation, u + du, rtol=1e-6)
    np.testing.assert_allclose(float(new.scale), 1.3 * (1 + ds), rtol=1e-6)
    np.testing.assert_allclose(float(new.angle), 0.4 + dtheta, rtol=1e-6)


def test_weighted_shape_update_with_unit_weights_is_eq_2_12(blobs):
    """With W_i = 1 the weighted least-squares db (exact or eq 6.14's diagonal) of a PDM is
    Pᵀ dx, because P is orthonormal."""
    _, pdm = blobs
    b = 0.5 * pdm.sd
    x = pdm.from_params(b)
    dx = jax.random.normal(jax.random.key(4), x.shape)
    want = pdm.residual_to_params(x, dx)
    normals = jnp.zeros_like(x)
    for update in ("exact", "diagonal"):
        opts = fit.ASMOptions(weighting="weighted", shape_update=update)
        got = _shape_update(pdm, x, b, dx, jnp.ones(40), normals, 0.7, opts)
        np.testing.assert_allclose(got, want, atol=1e-4)


def test_directional_shape_weights_ignore_movement_along_the_edge(blobs):
    """Eq 6.18: a landmark whose normal is along x contributes nothing through dy."""
    _, pdm = blobs
    b = jnp.zeros(pdm.n_params)
    x = pdm.from_params(b)
    normals = jnp.tile(jnp.array([[1.0, 0.0]]), (40, 1))
    opts = fit.ASMOptions(weighting="directional")
    along = jnp.zeros_like(x).at[:, 1].set(1.0)  # movement along y: tangential everywhere
    db = _shape_update(pdm, x, b, along, jnp.ones(40), normals, 0.0, opts)
    np.testing.assert_allclose(db, 0.0, atol=1e-6)
    across = jnp.zeros_like(x).at[:, 0].set(jnp.cos(TH))
    assert float(jnp.abs(_shape_update(pdm, x, b, across, jnp.ones(40), normals, 0.0,
                                       opts)).max()) > 1e-2


def test_hybrid_update_moves_a_polar_landmark_along_its_arc():
    """§3.5, eq 3.10: a tangential suggested movement of a polar-mapped landmark turns it
    about its centre (radius kept), where a linear PDM would push it off the circle."""
    theta = jax.random.uniform(jax.random.key(11), (40,), minval=-0.6, maxval=0.6)
    base = jnp.array([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0]])
    tip = 50 * jnp.stack([jnp.cos(theta), jnp.sin(theta)], 1)
    shapes = jnp.concatenate([jnp.broadcast_to(base, (40, 3, 2)), tip[:, None]], axis=1)
    hyb = models.HybridPDM.fit(shapes, models.HybridMapping.create(4, {3: (0, 1)}), 1.0,
                               align=False)
    lin = models.PDM.fit(shapes, n_modes=1, align=False)
    for model in (hyb, lin):
        b = jnp.zeros(model.n_params)
        x = model.from_params(b)
        rel = x[3] - x[0]
        r0 = float(jnp.linalg.norm(rel))
        step = 8.0 * jnp.array([-rel[1], rel[0]]) / r0  # 8 px tangentially
        dx = jnp.zeros_like(x).at[3].set(step)
        x1 = model.from_params(b + model.residual_to_params(x, dx))
        r1 = float(jnp.linalg.norm(x1[3] - x1[0]))
        turned = float(jnp.arctan2(*(jnp.cross(rel, x1[3] - x1[0]), jnp.dot(rel, x1[3] - x1[0]))))
        if model is hyb:
            assert abs(r1 - r0) < 0.05  # on the arc
            assert abs(turned - 8.0 / r0) < 0.02  # by the arc length asked for
        else:
            assert r1 - r0 > 0.4  # straight along the tangent: off the circle (≈ 8²/2r)


# ---- search on rendered images --------------------------------------------------------------


@pytest.mark.parametrize("weighting", ["none", "weighted", "directional"])
def test_asm_converges_to_the_true_shape(blobs, scene, weighting):
    _, pdm = blobs
    img, pose, X = scene
    prepared = M.prepare(img, levels=2)
    for dx, dy, deg in [(4.0, 0.0, 0.0), (-3.0, 4.0, 4.0), (5.0, 3.0, -5.0)]:
        start = _offset(pose, dx, dy, deg, 1.05)
        r = fit.asm(pdm, prepared, start, weighting=weighting, n_iter=40)
        # Landmarks converge along the normals fast and slide along the boundary slowly
        # (the aperture problem, §2.2.3): about 1 px of the error left is tangential.
        assert _err(start.apply(pdm.mean), X) > 6.0
        assert _err(r.shape, X) < 1.25, (weighting, dx, dy, deg, _err(r.shape, X))
        assert abs(float(r.pose.angle) - 0.1) < np.deg2rad(1.5)
        assert float(jnp.linalg.norm(r.pose.translation - pose.translation)) < 1.0
        assert float(r.fitness) > 0.75
        np.testing.assert_allclose(r.shape, r.pose.apply(pdm.from_params(r.b)), atol=1e-3)
    h = np.asarray(r.history)
    assert h.shape == (2, 40)
    assert np.all(np.isnan(h[1, int(r.n_iter[1]):]))  # NaN after the level stopped


def test_asm_search_vmaps_over_starts_and_equals_single_calls(blobs, scene):
    _, pdm = blobs
    img, pose, X = scene
    prepared = M.prepare(img)
    starts = [_offset(pose, dx, 0.0, 0.0) for dx in (-4.0, 2.0, 5.0)]
    batch = jax.tree.map(lambda *a: jnp.stack(a), *starts)
    opts = fit.ASMOptions(n_iter=15)
    many = eqx.filter_jit(jax.vmap(fit.asm_search, in_axes=(None, None, None, 0, None, None)))(
        pdm, M, prepared, batch, jnp.zeros(pdm.n_params), opts)
    for i, s in enumerate(starts):
        one = fit.asm(pdm, prepared, s, n_iter=15)
        np.testing.assert_allclose(many.shape[i], one.shape, atol=1e-3)


def _search_step_by_step(model, prepared, pose, b, opts):
    """The search of the module docstring, written plainly: one public `asm_iteration` call
    per iteration, the stopping rule and the fitness of each instance in Python. Also returns
    how near any iteration's movement came to the stopping threshold (px)."""
    sigma = (M.n_samples - 1) / 2 * M.spacing / 2
    history, counts, done, margin = [], [], False, np.inf
    for level in reversed(range(prepared.levels)):
        f = 0.5**level
        pose = Similarity2D(pose.translation * f, pose.scale * f, pose.angle)
        row, moved = [], np.inf
        while len(row) < opts.n_iter and not moved <= opts.tol * f:
            pose, b, X, moved = fit.asm_iteration(model, M, prepared.grey[level], pose, b, opts)
            row.append(float(image.fitness(prepared.edges[level], X, closed=M.closed,
                                           n_samples=M.n_samples, spacing=M.spacing,
                                           sigma=sigma)))
            moved = float(moved)
            margin = min(margin, abs(moved - opts.tol * f))
        history.append(row + [np.nan] * (opts.n_iter - len(row)))
        counts.append(len(row))
        done = moved <= opts.tol * f
        pose = Similarity2D(pose.translation / f, pose.scale / f, pose.angle)
    return pose, b, X, np.array(history), counts, done, margin


@pytest.mark.parametrize("levels, weighting", [(1, "none"), (2, "directional")])
def test_compiled_search_equals_a_loop_of_asm_iterations(blobs, scene, levels, weighting):
    # The compiled loop carries each iteration's profiles and instance to the next and scores
    # the history after the loop; none of that may change what the search computes.
    _, pdm = blobs
    img, pose, _ = scene
    prepared = M.prepare(img, levels=levels)
    assert len(prepared.grey) == len(prepared.edges) == levels
    opts = fit.ASMOptions(n_iter=12, weighting=weighting, tol=0.1)
    start = _offset(pose, 4.0, -3.0, 4.0)
    r = fit.asm(pdm, prepared, start, **dataclasses.asdict(opts))
    p, b, X, history, counts, done, margin = _search_step_by_step(
        pdm, prepared, start, jnp.zeros(pdm.n_params), opts)
    # The two loops are separately compiled programs, so the movement each iteration is
    # compared with `tol` rounds differently in each (by ~1e-7 px, a mean of 40 steps); the
    # iteration counts can be compared exactly because no iteration comes near the threshold.
    assert margin > 1e-4
    assert [int(c) for c in r.n_iter] == counts and bool(r.converged) == done
    assert min(counts) >= 2  # several iterations ran, and a level stopped early
    assert any(c < opts.n_iter for c in counts)
    np.testing.assert_allclose(r.shape, X, atol=2e-3)
    np.testing.assert_allclose(r.b, b, atol=2e-3)
    np.testing.assert_allclose(r.pose.translation, p.translation, atol=2e-3)
    np.testing.assert_allclose(r.history, history, atol=1e-4)  # NaN where a level stopped
    np.testing.assert_allclose(r.fitness, history[-1][counts[-1] - 1], atol=1e-4)


def test_search_without_history_scores_only_each_levels_last_iteration(blobs, scene):
    # `history=False` must leave the search itself alone and score just the instance each
    # level ends on, which is what `fitness` reports. The two are separately compiled
    # programs: their iteration counts agree exactly because, from this start, no iteration's
    # movement comes within rounding of the stopping threshold (the step-by-step search of
    # the test above checks that margin for the same start, levels, weighting and tolerance).
    _, pdm = blobs
    img, pose, _ = scene
    prepared = M.prepare(img, levels=2)
    start = _offset(pose, 4.0, -3.0, 4.0)
    full = fit.asm(pdm, prepared, start, n_iter=12, tol=0.1, weighting="directional")
    lean = fit.asm(pdm, prepared, start, n_iter=12, tol=0.1, weighting="directional",
                   history=False)
    counts = [int(c) for c in full.n_iter]
    assert [int(c) for c in lean.n_iter] == counts and min(counts) >= 2
    assert bool(lean.converged) == bool(full.converged)
    np.testing.assert_allclose(lean.shape, full.shape, atol=1e-4)
    np.testing.assert_allclose(lean.b, full.b, atol=1e-4)
    np.testing.assert_allclose(lean.fitness, full.fitness, atol=1e-6)
    for level, n in enumerate(counts):
        assert np.all(np.isfinite(np.asarray(full.history)[level, :n]))
        np.testing.assert_allclose(lean.history[level, n - 1], full.history[level, n - 1],
                                   atol=1e-6)
        assert np.all(np.isnan(np.delete(np.asarray(lean.history)[level], n - 1)))


def test_asm_with_hpdm_keeps_its_constraint(blobs, scene):
    shapes, _ = blobs
    img, pose, X = scene
    hpdm = models.HPDM.fit(jax.random.key(5), shapes, k=5)
    r = fit.asm(hpdm, img, _offset(pose, 3.0, -2.0, 3.0), n_iter=30, levels=2)
    np.testing.assert_allclose(hpdm.constrain(r.b), r.b, atol=1e-4)  # constrained last
    assert _err(r.shape, X) < 1.25


def test_asm_track_follows_a_moving_shape_and_equals_frame_by_frame(blobs):
    _, pdm = blobs
    truth = pdm.from_params(0.8 * pdm.sd)
    frames, poses = [], []
    for k in range(6):
        p = Similarity2D.create((140.0 + 3.0 * k, 120.0 - 1.5 * k), 1.0, 0.02 * k)
        poses.append(p)
        frames.append(image.render_shape(jax.random.key(k), p.apply(truth), (240, 320)))
    frames = np.stack(frames)
    start = _offset(poses[0], 3.0, 2.0, 2.0)
    track = fit.asm_track(pdm, frames, start, n_iter=20, weighting="weighted")
    assert track.shape.shape == (6, 40, 2) and track.fitness.shape == (6,)
    for k in range(6):
        assert _err(track.shape[k], poses[k].apply(truth)) < 0.6
    # the same as calling asm frame by frame, each from the last
    p, b = start, None
    for k in range(6):
        r = fit.asm(pdm, frames[k], p, b, n_iter=20, weighting="weighted")
        p, b = r.pose, r.b
        np.testing.assert_allclose(track.shape[k], r.shape, atol=2e-3)
        # the track skips the fitness history, not the final fitness
        np.testing.assert_allclose(track.fitness[k], r.fitness, atol=1e-4)


@pytest.mark.parametrize("kind", ["blank", "saturated", "tiny", "noise"])
def test_asm_stays_finite_on_degenerate_images(blobs, scene, kind):
    _, pdm = blobs
    _, pose, _ = scene
    img = {"blank": np.zeros((240, 320), np.float32),
           "saturated": np.ones((240, 320), np.float32),
           "tiny": np.full((3, 4), 0.5, np.float32),
           "noise": np.random.default_rng(0).random((240, 320)).astype(np.float32)}[kind]
    for weighting in ("none", "directional"):
        r = fit.asm(pdm, img, pose, n_iter=5, weighting=weighting, levels=2)
        assert np.all(np.isfinite(np.asarray(r.shape))) and np.isfinite(float(r.fitness))
        if kind in ("blank", "saturated"):  # no evidence: nothing moves
            np.testing.assert_allclose(r.shape, pose.apply(pdm.mean), atol=1e-3)


def test_asm_rejects_bad_input(blobs, scene):
    shapes, pdm = blobs
    img, pose, _ = scene
    cases = [
        (lambda: fit.asm(pdm, img, pose, weighting="strong"), "weighting"),
        (lambda: fit.asm(pdm, img, pose, shape_update="full"), "shape_update"),
        (lambda: fit.asm(pdm, img, pose, n_iter=0), "n_iter"),
        (lambda: fit.asm(pdm, img, pose, n_samples=21), "n_samples"),  # a measure's setting
        (lambda: fit.asm(pdm, img, pose, measure=image.ContourMeasure(n_samples=2)),
         "n_samples"),
        (lambda: fit.asm(pdm, img, pose, measure=image.ContourMeasure(n_samples=20)),
         "n_samples"),
        (lambda: fit.asm(pdm, img, pose, measure=image.ContourMeasure(polarity=2)), "polarity"),
        (lambda: fit.asm(pdm, img, pose,
                         measure=image.ContourMeasure(parts=((0, 10), (10, 30)))), "parts"),
        (lambda: fit.asm(pdm, img, pose, measure="edges"), "measure"),
        (lambda: fit.asm(pdm, img, pose, speed=2), "speed"),
        (lambda: fit.asm(pdm, img, (160.0, 120.0)), "pose"),
        (lambda: fit.asm(pdm, img, pose, jnp.zeros(pdm.n_params + 1)), "b"),
        (lambda: fit.asm(pdm, img[None], pose), "image"),
        (lambda: fit.asm(pdm, img, pose, levels=0), "levels"),
        (lambda: fit.asm("pdm", img, pose), "model"),
        (lambda: fit.asm(pdm, img, Similarity2D.create((0.0, 0.0), -1.0, 0.0)), "pose.scale"),
        (lambda: fit.asm_track(pdm, img, pose), "frames"),
    ]
    s3 = jnp.concatenate([shapes, shapes[..., :1]], axis=-1)
    cases.append((lambda: fit.asm(models.PDM.fit(s3, n_modes=2), img, pose), "model"))
    for call, name in cases:
        with pytest.raises(ValueError, match=name):
            call()
