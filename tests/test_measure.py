"""`image.ContourMeasure`: its preparation, profiles, edges and fitness against the image
layer's checked functions (each an independent path to the same quantity), and its checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import image

TH = np.linspace(0, 2 * np.pi, 30, endpoint=False)
SHAPE = np.stack([60 + 25 * np.cos(TH), 45 - 18 * np.sin(TH)], -1).astype(np.float32)


@pytest.fixture(scope="module")
def frame():
    return image.render_shape(jax.random.key(0), SHAPE, (90, 120), blur=1.0, noise=0.02)


def test_fitness_on_a_prepared_frame_is_the_fitness_of_its_edge_image(frame):
    measure = image.ContourMeasure(15, 0.5, closed=True, sigma=2.0, smooth=1.5,
                                   full_strength=0.2)
    prepared = measure.prepare(frame)
    edges = image.edge_image(frame, sigma=1.5, full_strength=0.2)
    shapes = np.stack([SHAPE, SHAPE + 1.5, SHAPE * 0.97])
    want = image.fitness(edges, shapes, n_samples=15, spacing=0.5, sigma=2.0)
    np.testing.assert_allclose(measure.fitness(prepared, shapes), want, atol=1e-5)
    # the grey levels are left out on request, the edges are the same
    lean = measure.prepare(frame, grey=False)
    assert lean.grey == () and prepared.levels == lean.levels == 1
    np.testing.assert_array_equal(lean.edges[0].pixels, prepared.edges[0].pixels)
    assert (prepared.height, prepared.width) == frame.shape


def test_profiles_and_edges_are_the_image_layers(frame):
    """With no smoothing the prepared grey level is the frame itself: the measure's profiles
    are `sample_profiles`' and its edges `strongest_edges`' (the same polarity, strength
    threshold, samples and spacing)."""
    measure = image.ContourMeasure(11, 1.5, smooth=0.0, polarity=1, min_strength=0.05)
    grey = measure.prepare(frame).grey[0]
    normals = measure.normals(jnp.asarray(SHAPE))
    profile = measure.profiles(grey, jnp.asarray(SHAPE), normals)
    # two bilinear-sampling programs (one clamping each landmark, one each sample): rounding
    np.testing.assert_allclose(profile.T, image.sample_profiles(frame, SHAPE, normals, 11, 1.5),
                               atol=1e-5)
    ev = measure.edges(profile, normals)
    want = image.strongest_edges(frame, SHAPE, normals=normals, n_samples=11, spacing=1.5,
                                 polarity=1, min_strength=0.05)
    np.testing.assert_allclose(ev.movement, want.movement, atol=1e-5)
    np.testing.assert_allclose(ev.weight, want.weight, atol=1e-5)
    assert float(jnp.sum(ev.weight > 0)) > 20  # the outline was found


def test_prepare_is_the_same_traced_or_eager_and_reads_uint8(frame):
    measure = image.ContourMeasure()
    eager = measure.prepare(frame, levels=2)
    traced = jax.jit(lambda f: measure.prepare(f, levels=2))(jnp.asarray(frame))
    for a, b in zip(jax.tree.leaves(eager), jax.tree.leaves(traced)):
        np.testing.assert_allclose(a, b, atol=1e-6)
    assert eager.levels == 2 and eager.edges[1].height == (frame.shape[0] + 1) // 2
    as_bytes = np.round(np.clip(frame, 0, 1) * 255).astype(np.uint8)
    from_bytes = measure.prepare(as_bytes)
    from_floats = measure.prepare(as_bytes.astype(np.float32) / 255.0)
    np.testing.assert_array_equal(from_bytes.edges[0].pixels, from_floats.edges[0].pixels)


def test_a_measure_is_a_static_hashable_pytree():
    a, b = image.ContourMeasure(), image.ContourMeasure(21, 1.0)
    assert a == b and hash(a) == hash(b) and jax.tree.leaves(a) == []
    assert a != image.ContourMeasure(closed=False)
    assert a.sigma == pytest.approx(a.half_length / 2) == 5.0 and a.margin == 24
    assert image.ContourMeasure(41, 1.0).margin == 42  # long profiles: a wider margin


@pytest.mark.parametrize("kwargs, name", [
    ({"n_samples": 20}, "n_samples"), ({"n_samples": 1}, "n_samples"),
    ({"spacing": 0.0}, "spacing"), ({"sigma": -1.0}, "sigma"), ({"smooth": -1.0}, "smooth"),
    ({"full_strength": 0.0}, "full_strength"), ({"polarity": 2}, "polarity"),
    ({"min_strength": -0.1}, "min_strength"), ({"parts": 3}, "parts"),
])
def test_bad_settings_are_named(kwargs, name):
    with pytest.raises(ValueError, match=f"{name}:"):
        image.ContourMeasure(**kwargs)


def test_check_landmarks_and_bad_frames():
    with pytest.raises(ValueError, match="model: expected at least 3"):
        image.ContourMeasure().check_landmarks(2)
    image.ContourMeasure(closed=False).check_landmarks(2)
    with pytest.raises(ValueError, match="parts"):
        image.ContourMeasure(parts=((0, 4), (4, 8))).check_landmarks(10)
    with pytest.raises(ValueError, match="image"):
        image.ContourMeasure().prepare(np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match="levels"):
        image.ContourMeasure().prepare(np.zeros((20, 30)), levels=0)
