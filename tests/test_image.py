"""jaxshape.image: rendering, sampling, edge evidence and the contour fitness."""

import importlib.util
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtyping import install_import_hook

with install_import_hook("jaxshape.image", "_typechecker.check"):
    import jaxshape.image as im

from jaxshape import geometry

BENCHMARKS = os.path.join(os.path.dirname(__file__), "..", "benchmarks")


def _load_reference():
    """The NumPy reference fitness lives in the benchmark that races it; test that one."""
    sys.path.insert(0, os.path.abspath(BENCHMARKS))  # for its `import _common`
    try:
        spec = importlib.util.spec_from_file_location(
            "_perf_fitness_reference", os.path.join(BENCHMARKS, "perf_fitness.py"))
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.pop(0)
    return module


REF = _load_reference()


def ellipse(n=100, centre=(160.0, 120.0), axes=(60.0, 40.0), angle=0.0):
    """A counter-clockwise (in x, y) ellipse: `contour_normals` point outwards."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(angle), np.sin(angle)
    p = np.stack([axes[0] * np.cos(t), axes[1] * np.sin(t)], -1) @ np.array([[c, s], [-s, c]])
    return (p + np.asarray(centre)).astype(np.float32)


def numpy_bilinear(img, x, y):
    h, w = img.shape
    x = np.clip(x, 0, w - 1)
    y = np.clip(y, 0, h - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = x - x0, y - y0
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bottom = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


@pytest.fixture(scope="module")
def scene():
    shape = ellipse()
    img = im.render_shape(jax.random.key(0), shape, blur=1.0)
    return shape, img, im.edge_image(img)


# ---- rendering and pyramids ----------------------------------------------------------


def test_render_shape_is_a_filled_polygon(getkey):
    shape = ellipse()
    key = getkey()
    img = im.render_shape(key, shape, (240, 320), blur=0.0)
    assert img.shape == (240, 320) and img.dtype == np.float32
    assert img[120, 160] == pytest.approx(0.9) and img[5, 5] == pytest.approx(0.1)
    # Anti-aliased: the area covered matches the ellipse's (pi a b) to well under a pixel row.
    coverage = float(((img - 0.1) / 0.8).sum())
    assert coverage == pytest.approx(np.pi * 60 * 40, rel=5e-3)
    busy = im.render_shape(key, shape, blur=1.5, noise=0.05, clutter=10, contrast=0.5)
    assert busy.min() >= 0 and busy.max() <= 1
    assert np.array_equal(busy, im.render_shape(key, shape, blur=1.5, noise=0.05, clutter=10,
                                                contrast=0.5))
    assert not np.array_equal(busy, im.render_shape(getkey(), shape, blur=1.5, noise=0.05,
                                                    clutter=10, contrast=0.5))
    assert np.abs(busy[120, 160] - 0.5) < 0.25  # 0.1 + 0.5 * 0.8, plus noise


def test_pyramid_halves_each_level():
    img = np.random.default_rng(0).random((37, 50)).astype(np.float32)
    levels = im.pyramid(img, 4)
    assert [lv.shape for lv in levels] == [(37, 50), (19, 25), (10, 13), (5, 7)]
    assert all(lv.dtype == np.float32 for lv in levels)
    const = im.pyramid(np.full((9, 9), 0.3, np.float32), 3)
    assert all(np.allclose(lv, 0.3) for lv in const)
    tiny = im.pyramid(np.ones((1, 3), np.float32), 3)
    assert [lv.shape for lv in tiny] == [(1, 3), (1, 2), (1, 1)]


@pytest.mark.parametrize("size", [(240, 320), (37, 50), (7, 9), (5, 2)])
def test_pyramid_matches_opencv_pyrdown(size):
    import cv2

    img = np.random.default_rng(3).random(size).astype(np.float32)
    ours = im.pyramid(img, 3)
    ref = img
    for level in ours[1:]:
        ref = cv2.pyrDown(ref, borderType=cv2.BORDER_REPLICATE)
        np.testing.assert_allclose(level, ref, atol=1e-6)
    # The jit-able form is the same computation.
    np.testing.assert_allclose(jax.jit(im.pyr_down)(img), ours[1], atol=1e-6)


# ---- sampling ---------------------------------------------------------------------------


def test_bilinear_matches_numpy_reference():
    rng = np.random.default_rng(1)
    img = rng.random((7, 9)).astype(np.float32)
    xy = rng.uniform(-3, 12, (200, 2)).astype(np.float32)
    want = numpy_bilinear(img.astype(np.float64), xy[:, 0].astype(np.float64),
                          xy[:, 1].astype(np.float64))
    np.testing.assert_allclose(im.bilinear(img, xy), want, atol=1e-5)
    np.testing.assert_allclose(im.bilinear(im.pack_image(img, margin=3), xy), want, atol=1e-5)
    grid = np.stack(np.meshgrid(np.arange(9.0), np.arange(7.0)), -1).astype(np.float32)
    np.testing.assert_allclose(im.bilinear(img, grid), img, atol=1e-6)  # exact at pixels


def test_packed_layout_is_the_edge_padded_image_sampled_in_its_frame():
    # PackedImage.pixels is the image padded by replicating its border, row-major; the
    # padded-frame sampler reads it without clamping anywhere within margin - 1 px of the
    # image (the right and bottom extremes read the last padded column and row), and with
    # clamping anywhere at all.
    from jaxshape.image._profiles import sample_padded

    rng = np.random.default_rng(2)
    img = rng.random((7, 9)).astype(np.float32)
    margin = 3
    packed = im.pack_image(img, margin=margin)
    np.testing.assert_array_equal(packed.pixels, np.pad(img, margin, mode="edge").reshape(-1))
    assert (packed.rows, packed.cols) == (7 + 2 * margin, 9 + 2 * margin)
    lo = -margin + 1.0
    inside = np.concatenate([
        rng.uniform([lo, lo], [9 + margin - 2, 7 + margin - 2], (300, 2)),
        [[lo, lo], [9 + margin - 2, 7 + margin - 2], [lo, 7 + margin - 2], [4.5, lo]],
    ]).astype(np.float32)
    anywhere = rng.uniform(-40, 50, (300, 2)).astype(np.float32)
    for xy, clamp in ((inside, False), (anywhere, True)):
        want = numpy_bilinear(img.astype(np.float64), xy[:, 0].astype(np.float64),
                              xy[:, 1].astype(np.float64))
        got = jax.jit(sample_padded, static_argnames="clamp")(
            packed, xy[:, 0] + margin, xy[:, 1] + margin, clamp=clamp)
        np.testing.assert_allclose(got, want, atol=1e-5)


def test_bilinear_on_an_image_too_large_for_float_indices():
    # Past 2^23 padded pixels a float32 can no longer hold every flat index exactly, so the
    # sampler switches to integer arithmetic: the bottom rows are where that matters.
    rng = np.random.default_rng(5)
    img = rng.random((2900, 2900)).astype(np.float32)
    packed = im.pack_image(img, margin=1)
    assert packed.rows * packed.cols >= 2**23
    xy = np.stack([rng.uniform(-2, 2902, 400), rng.uniform(2880, 2902, 400)], -1)
    xy = xy.astype(np.float32)
    want = numpy_bilinear(img.astype(np.float64), xy[:, 0].astype(np.float64),
                          xy[:, 1].astype(np.float64))
    np.testing.assert_allclose(im.bilinear(packed, xy), want, atol=1e-5)


def test_bilinear_gradient_with_respect_to_the_image_is_the_bilinear_weights():
    # Sampling is linear in the image: d(sum_k w_k I(x_k)) / dI is each sample's four
    # bilinear weights scattered onto its (clamped) pixels. The sampler's tangents take
    # their own route (row pairs), so check them against that accumulation.
    from jaxshape.image._profiles import _pack, sample_packed

    rng = np.random.default_rng(6)
    img = jnp.asarray(rng.random((7, 9)).astype(np.float32))
    xy = rng.uniform(-3, 12, (60, 2)).astype(np.float32)
    w = rng.random(60).astype(np.float32)
    want = np.zeros((7, 9))
    for (x, y), wk in zip(xy.astype(np.float64), w):
        x, y = np.clip(x, 0, 8), np.clip(y, 0, 6)
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        x1, y1 = min(x0 + 1, 8), min(y0 + 1, 6)
        want[y0, x0] += wk * (1 - fx) * (1 - fy)
        want[y0, x1] += wk * fx * (1 - fy)
        want[y1, x0] += wk * (1 - fx) * fy
        want[y1, x1] += wk * fx * fy

    x, y = jnp.asarray(xy[:, 0]), jnp.asarray(xy[:, 1])

    def total(image):
        return jnp.sum(w * sample_packed(_pack(image, 3), x, y))

    np.testing.assert_allclose(jax.jit(jax.grad(total))(img), want, atol=1e-5)
    tangent = jnp.asarray(rng.normal(size=(7, 9)).astype(np.float32))
    _, jvp = jax.jvp(total, (img,), (tangent,))
    np.testing.assert_allclose(jvp, np.sum(want * np.asarray(tangent)), rtol=1e-5)


def test_sample_profiles_matches_numpy_and_vmaps():
    rng = np.random.default_rng(2)
    img = rng.random((30, 40)).astype(np.float32)
    pts = rng.uniform(-5, 45, (6, 2)).astype(np.float32)
    nrm = rng.normal(size=(6, 2)).astype(np.float32)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    prof = np.asarray(im.sample_profiles(img, pts, nrm, n_samples=9, spacing=0.7))
    d = (np.arange(9) - 4) * 0.7
    want = numpy_bilinear(img.astype(np.float64), pts[:, 0, None] + d * nrm[:, 0, None],
                          pts[:, 1, None] + d * nrm[:, 1, None])
    assert prof.shape == (6, 9)
    np.testing.assert_allclose(prof, want, atol=1e-5)
    many = np.stack([pts, pts + 1.5, pts - 2.0])
    batched = jax.jit(jax.vmap(lambda p: im.sample_profiles(img, p, nrm, n_samples=9)))(many)
    for b in range(3):
        np.testing.assert_allclose(batched[b], im.sample_profiles(img, many[b], nrm, 9),
                                   atol=1e-6)


@pytest.mark.parametrize("margin", [3, 30])
def test_search_profiles_clamp_like_the_reference_far_off_the_image(margin):
    # The searches clamp each landmark to within the profile's reach and skip the per-sample
    # clamp when the margin allows it (margin 30 here: the margin the reach needs is 22);
    # with too small a margin (3) they clamp every sample. Either way the values must be
    # those of clamping every sample to the image, for landmarks far beyond every side.
    from jaxshape.image._profiles import margin_for, profiles_along

    rng = np.random.default_rng(3)
    img = rng.random((30, 40)).astype(np.float32)
    n_samples, spacing = 21, 1.0
    assert (margin >= margin_for(n_samples, spacing)) == (margin == 30)
    pts = np.concatenate([rng.uniform(-60, 100, (40, 2)),  # many far off the image
                          rng.uniform(0, 29, (10, 2))]).astype(np.float32)
    nrm = rng.normal(size=pts.shape)
    nrm = (nrm / np.linalg.norm(nrm, axis=1, keepdims=True)).astype(np.float32)
    d = (np.arange(n_samples) - (n_samples - 1) / 2) * spacing
    want = numpy_bilinear(img.astype(np.float64), pts[None, :, 0] + d[:, None] * nrm[None, :, 0],
                          pts[None, :, 1] + d[:, None] * nrm[None, :, 1])  # (K, N)
    packed = im.pack_image(img, margin=margin)
    pts, nrm = jnp.asarray(pts), jnp.asarray(nrm)
    sample = jax.jit(profiles_along, static_argnums=(3, 4))
    np.testing.assert_allclose(sample(packed, pts, nrm, n_samples, spacing), want, atol=1e-5)
    # A traced spacing cannot size the reach, so every sample is clamped: same values.
    traced = jax.jit(lambda s: profiles_along(packed, pts, nrm, n_samples, s))(spacing)
    np.testing.assert_allclose(traced, want, atol=1e-5)


# ---- edge evidence ----------------------------------------------------------------------


def test_edge_image_step_and_saturation():
    step = np.zeros((20, 20), np.float32)
    step[:, 10:] = 0.2
    e = np.asarray(im.edge_image(step, sigma=0.0, full_strength=0.25))
    assert e[5, 9] == pytest.approx(0.4) and e[5, 10] == pytest.approx(0.4)  # (0.2/2)/0.25
    assert e[5, 3] == 0 and e[5, 15] == 0
    assert np.asarray(im.edge_image(step * 5, sigma=0.0)).max() == 1.0  # saturated
    for blank in (np.zeros((5, 5), np.float32), np.ones((5, 5), np.float32)):
        assert np.all(np.asarray(im.edge_image(blank)) == 0)
    assert np.asarray(im.edge_image(np.ones((1, 1), np.float32))).shape == (1, 1)


@pytest.mark.parametrize("offset", [3.0, -2.5])
def test_strongest_edge_points_to_the_true_boundary(scene, offset):
    shape, img, _ = scene
    normals = np.asarray(geometry.contour_normals(jnp.asarray(shape), True))
    moved = shape + offset * normals
    ev = im.strongest_edges(img, moved, polarity=-1)  # normals from the moved contour
    err = np.einsum("ij,ij->i", moved + np.asarray(ev.movement) - shape, normals)
    assert np.mean(np.abs(err)) < 0.5 and np.max(np.abs(err)) < 1.0
    assert np.all(np.asarray(ev.weight) > 0.1)


def test_strongest_edge_is_subpixel_with_varied_offsets(scene):
    shape, img, _ = scene
    normals = np.asarray(geometry.contour_normals(jnp.asarray(shape), True))
    t = np.random.default_rng(3).uniform(-4, 4, len(shape)).astype(np.float32)
    moved = shape + t[:, None] * normals
    ev = im.strongest_edges(img, moved, normals=normals, polarity=0)
    err = np.einsum("ij,ij->i", moved + np.asarray(ev.movement) - shape, normals)
    assert np.mean(np.abs(err)) < 0.25  # sub-pixel, not whole-pixel, positions


def test_strongest_edge_polarity_weight_and_blank(scene):
    shape, img, _ = scene
    wrong = im.strongest_edges(img, shape, polarity=+1, min_strength=0.05)
    right = im.strongest_edges(img, shape, polarity=-1, min_strength=0.05)
    assert float(jnp.mean(right.weight)) > 0.15 and float(jnp.max(wrong.weight)) == 0.0
    assert np.all(np.asarray(wrong.movement) == 0)
    blank = im.strongest_edges(np.full((240, 320), 0.5, np.float32), shape)
    assert np.all(np.asarray(blank.weight) == 0) and np.all(np.asarray(blank.movement) == 0)


def test_strongest_edges_vmaps_over_shapes(scene):
    shape, img, _ = scene
    many = np.stack([shape, shape + 2.0, shape * 0.98 + 3.0]).astype(np.float32)
    packed = im.pack_image(img)
    step = jax.jit(jax.vmap(lambda s: im.strongest_edges(packed, s, polarity=-1)))
    out = step(many)
    assert out.movement.shape == (3, 100, 2) and out.weight.shape == (3, 100)
    one = im.strongest_edges(packed, many[1], polarity=-1)
    np.testing.assert_allclose(out.movement[1], one.movement, atol=1e-5)
    np.testing.assert_allclose(out.weight[1], one.weight, atol=1e-5)
    # The plain image is packed with another margin, so the samples' padded-frame coordinates
    # (~240 px) round differently: the same edges to within a few ulps there (1.5e-5 px each).
    plain = im.strongest_edges(img, many[1], polarity=-1)
    np.testing.assert_allclose(plain.movement, one.movement, atol=6e-5)
    np.testing.assert_allclose(plain.weight, one.weight, atol=1e-5)


# ---- fitness ----------------------------------------------------------------------------


def test_fitness_is_maximal_near_the_true_pose(scene):
    shape, _, edges = scene
    centre = shape.mean(0)
    c, s = np.cos(np.deg2rad(4)), np.sin(np.deg2rad(4))
    rotated = (shape - centre) @ np.array([[c, s], [-s, c]]) + centre
    candidates = np.stack([shape, shape + [3, 0], shape + [0, -3], shape + [2, 2],
                           (shape - centre) * 1.05 + centre, rotated]).astype(np.float32)
    f = np.asarray(im.fitness(edges, candidates))
    assert f[0] > 0.7 and np.all(f[1:] < f[0] - 0.02)
    scan = np.asarray(im.fitness(edges, shape[None] + np.linspace(-6, 6, 25)[:, None, None]
                                 * np.array([1.0, 0.0], np.float32)))
    assert abs(int(np.argmax(scan)) - 12) <= 1


def test_fitness_definition_extremes():
    shape = ellipse(50, centre=(20.0, 15.0), axes=(8.0, 5.0))
    assert float(im.fitness(np.ones((30, 40), np.float32), shape)) == pytest.approx(1.0)
    assert float(im.fitness(np.zeros((30, 40), np.float32), shape)) == 0.0
    for img in (np.zeros((30, 40)), np.ones((30, 40)), np.ones((1, 1)), np.full((2, 3), 7.0)):
        edges = im.edge_image(img.astype(np.float32))
        for fn in (im.fitness, im.smooth_fitness):
            assert np.isfinite(float(fn(edges, shape)))
        assert np.isfinite(float(im.fitness(img.astype(np.float32), shape)))
    bad = np.stack([shape, shape, shape])
    bad[1, 3, 0], bad[2, 7, 1] = np.inf, np.nan  # inside jit: fail soft, NaN for that shape
    soft = jax.jit(lambda s: im.fitness(np.ones((30, 40), np.float32), s))(bad)
    assert float(soft[0]) == pytest.approx(1.0) and np.all(np.isnan(np.asarray(soft[1:])))
    ref = REF.numpy_fitness(np.full((1, 1), 0.7, np.float32), shape[None])
    assert float(im.fitness(np.full((1, 1), 0.7, np.float32), shape)) == pytest.approx(
        float(ref[0]), abs=1e-6)


@pytest.mark.parametrize("closed", [True, False])
def test_fitness_matches_numpy_reference(closed):
    rng = np.random.default_rng(4)
    raw = rng.random((60, 80)).astype(np.float32)
    edges = np.asarray(im.edge_image(raw, sigma=1.5, full_strength=0.05))
    base = ellipse(30, centre=(40.0, 30.0), axes=(20.0, 12.0))
    shapes = (base[None] + rng.normal(0, 4, (40, 1, 2))
              + rng.normal(0, 0.7, (40, 30, 2))).astype(np.float32)
    shapes[:3] += np.array([[-60.0, 0.0], [0.0, 90.0], [-30.0, -25.0]])[:, None]  # off-image
    for kw in ({}, {"n_samples": 15, "spacing": 0.75, "sigma": 2.5}):
        want = REF.numpy_fitness(edges, shapes, closed=closed, **kw)
        got = im.fitness(edges, shapes, closed=closed, **kw)
        np.testing.assert_allclose(got, want, atol=1e-4)
        # The per-sample-clamping path (margin too small to skip it) agrees too.
        thin = im.fitness(im.pack_image(edges, margin=1), shapes, closed=closed, **kw)
        np.testing.assert_allclose(thin, want, atol=1e-4)
    signed = edges - 0.3  # negative strengths count as none
    np.testing.assert_allclose(im.fitness(signed, shapes, closed=closed),
                               REF.numpy_fitness(signed, shapes, closed=closed), atol=1e-4)


def test_fitness_batches_like_vmap(scene):
    shape, _, edges = scene
    many = (shape[None] + np.random.default_rng(5).normal(0, 2, (6, 1, 2))).astype(np.float32)
    flat = im.fitness(edges, many)
    assert flat.shape == (6,) and im.fitness(edges, shape).shape == ()
    np.testing.assert_allclose(im.fitness(edges, many.reshape(2, 3, 100, 2)),
                               np.asarray(flat).reshape(2, 3), atol=1e-6)
    packed = im.pack_image(edges)
    vm = jax.jit(jax.vmap(lambda s: im.fitness(packed, s)))(many)
    np.testing.assert_allclose(vm, flat, atol=1e-6)
    many_j = jnp.asarray(many)  # closed over, concrete, inside someone's jit; sigma traced
    np.testing.assert_allclose(jax.jit(lambda sg: im.fitness(edges, many_j, sigma=sg))(3.0),
                               im.fitness(edges, many, sigma=3.0), atol=1e-6)
    assert np.allclose(REF.numpy_normals(many[:1])[0],
                       geometry.contour_normals(jnp.asarray(many[0]), True), atol=1e-6)


def test_fitness_compiles_once_per_population_size(scene):
    from jaxshape.image import _fitness as impl

    shape, _, edges = scene
    rng = np.random.default_rng(6)
    compiled = impl.compiled_fitness(True, 21, 1.0, False)
    before = compiled._cache_size()
    for i in range(4):
        pop = (shape[None] + rng.normal(0, 3, (7, 1, 2))).astype(np.float32)
        im.fitness(edges, pop, sigma=2.0 + i)
    assert compiled._cache_size() == before + 1
    im.fitness(edges, np.concatenate([pop, pop]))
    assert compiled._cache_size() == before + 2


def test_smooth_fitness_tends_to_fitness_and_has_correct_gradient(scene):
    shape, _, _ = scene
    # A smooth edge map: a blurred ring, so the bilinear surface's creases are shallow.
    blurred = im.render_shape(jax.random.key(7), shape * 1.0, blur=3.0)
    edges = im.edge_image(blurred, sigma=1.0, full_strength=0.1)
    start = (shape + [1.3, -0.8]).astype(np.float32)
    hard = float(im.fitness(edges, start))
    soft = [float(im.smooth_fitness(edges, start, temperature=t)) for t in (0.2, 0.05, 0.005)]
    assert soft[0] <= soft[1] <= soft[2] <= hard + 1e-6 and soft[2] == pytest.approx(hard,
                                                                                       abs=2e-3)

    def energy(x):
        return im.smooth_fitness(edges, x, temperature=0.05)

    grad = np.asarray(jax.grad(energy)(jnp.asarray(start)))
    assert np.all(np.isfinite(grad)) and np.abs(grad).max() > 0
    rng = np.random.default_rng(8)
    for _ in range(3):
        v = rng.normal(size=start.shape).astype(np.float32)
        v /= np.linalg.norm(v)
        eps = 0.02
        fd = (float(energy(start + eps * v)) - float(energy(start - eps * v))) / (2 * eps)
        assert float(np.sum(grad * v)) == pytest.approx(fd, rel=0.05, abs=2e-5)
    # Pose directions: translation along x, the gradient summed over landmarks.
    fd_x = (float(energy(start + [eps, 0])) - float(energy(start - [eps, 0]))) / (2 * eps)
    assert float(grad[:, 0].sum()) == pytest.approx(fd_x, rel=0.05, abs=2e-5)


# ---- bad input --------------------------------------------------------------------------


def test_bad_input_names_the_argument(scene, getkey):
    shape, img, edges = scene
    cases = [
        (lambda: im.fitness(np.zeros((3, 4, 5)), shape), "edges"),
        (lambda: im.fitness(edges, shape[:, :1]), "shapes"),
        (lambda: im.fitness(edges, np.full((5, 2), np.nan)), "shapes"),
        (lambda: im.fitness(edges, jnp.full((5, 2), jnp.inf)), "shapes"),
        (lambda: im.fitness(edges, shape, n_samples=1), "n_samples"),
        (lambda: im.fitness(edges, shape[:1], closed=False), "shapes"),
        (lambda: im.fitness(edges, shape, sigma=0.0), "sigma"),
        (lambda: im.fitness(edges, shape, spacing=-1.0), "spacing"),
        (lambda: im.smooth_fitness(edges, shape, temperature=0.0), "temperature"),
        (lambda: im.strongest_edges(img, shape, polarity=2), "polarity"),
        (lambda: im.strongest_edges(img, shape, n_samples=2), "n_samples"),
        (lambda: im.strongest_edges(img, shape, normals=shape[:3]), "normals"),
        (lambda: im.sample_profiles(img, shape, shape[:, :1]), "normals"),
        (lambda: im.bilinear(img, np.zeros((4, 3))), "xy"),
        (lambda: im.bilinear(np.zeros((0, 4)), np.zeros((4, 2))), "image"),
        (lambda: im.edge_image(img, full_strength=0.0), "full_strength"),
        (lambda: im.pack_image(img, margin=0), "margin"),
        (lambda: im.render_shape(np.zeros(3), shape), "key"),
        (lambda: im.render_shape(getkey(), shape[:2]), "shape"),
        (lambda: im.render_shape(getkey(), shape, (0, 10)), "height"),
        (lambda: im.render_shape(getkey(), shape, background=2.0), "background"),
        (lambda: im.render_shape(getkey(), shape, blur=-1.0), "blur"),
        (lambda: im.render_shape(getkey(), shape, colour=0.5), "colour"),
        (lambda: im.pyramid(img, 0), "levels"),
        (lambda: im.pyramid(np.zeros(5), 2), "image"),
    ]
    for call, name in cases:
        with pytest.raises(ValueError, match=name):
            call()
