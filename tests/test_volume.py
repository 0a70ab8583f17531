"""Volume images (Heap 1998, §6.2.1): trilinear sampling, slice re-sampling, the 3D median
filter, Otsu thresholding, the pre-processing chain and 1D profile edges."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage
from skimage.filters import threshold_otsu

import jaxshape.image._volume as volume_module
from jaxshape.image import (
    median_filter_3d,
    otsu_threshold,
    preprocess_volume,
    profile_edges,
    resample_slices,
    sample_volume,
    threshold_volume,
)


def _reference_sample(volume, points):
    coords = np.stack([points[..., 2], points[..., 1], points[..., 0]]).reshape(3, -1)
    out = ndimage.map_coordinates(
        np.asarray(volume, np.float64), coords, order=1, mode="nearest"
    )
    return out.reshape(points.shape[:-1])


def test_sample_volume_matches_map_coordinates():
    rng = np.random.default_rng(0)
    vol = rng.random((5, 6, 7)).astype(np.float32)
    # Inside, on the grid, on the border and well outside (clamped).
    pts = rng.uniform([-2, -2, -2], [8, 7, 6], size=(4, 50, 3)).astype(np.float32)
    pts[0, :3] = [[0, 0, 0], [6, 5, 4], [3, 2, 1]]
    got = np.asarray(sample_volume(vol, pts))
    assert got.shape == (4, 50)
    np.testing.assert_allclose(got, _reference_sample(vol, pts), atol=1e-5)
    np.testing.assert_allclose(got[0, 2], vol[1, 2, 3], atol=1e-6)  # (x, y, z) -> [z, y, x]
    # uint8 volumes are sampled as their values, jit and vmap give the same.
    vol8 = (vol * 255).astype(np.uint8)
    np.testing.assert_allclose(
        np.asarray(sample_volume(vol8, pts)), _reference_sample(vol8, pts), atol=1e-3
    )
    # The packed layout the fitting samples is the same interpolation.
    for v in (vol, vol8):
        quads = volume_module._pack_volume(jnp.asarray(v))
        packed = volume_module._sample_packed(quads, v.shape, jnp.asarray(pts))
        np.testing.assert_allclose(np.asarray(packed), _reference_sample(v, pts), atol=1e-3)
    batched = jax.jit(jax.vmap(volume_module._sample_volume, in_axes=(None, 0)))(
        jnp.asarray(vol), jnp.asarray(pts)
    )
    np.testing.assert_allclose(np.asarray(batched), got, atol=1e-6)


def test_resample_slices_is_exact_for_a_volume_linear_in_z():
    z_in = np.arange(20) * 2.4
    vol = np.broadcast_to((3.0 + 0.5 * z_in)[:, None, None], (20, 4, 5)).astype(np.float32)
    out = np.asarray(resample_slices(vol, 2.4))
    assert out.shape == (48, 4, 5)  # round(20 * 2.4 / 1) slices, 1 mm apart
    expected = 3.0 + 0.5 * np.minimum(np.arange(48), 19 * 2.4)  # clamped past 45.6 mm
    np.testing.assert_allclose(out[:, 2, 3], expected, rtol=1e-6)
    out2 = np.asarray(resample_slices(vol, 2.4, spacing=0.5, n_slices=10))
    np.testing.assert_allclose(out2[:, 0, 0], 3.0 + 0.5 * 0.5 * np.arange(10), rtol=1e-6)
    # Same-spacing re-sampling is the identity.
    np.testing.assert_allclose(np.asarray(resample_slices(vol, 1.0, 1.0)), vol)


@pytest.mark.parametrize("size", [3, 5])
def test_median_filter_matches_scipy(size, monkeypatch):
    rng = np.random.default_rng(1)
    vol = rng.random((7, 9, 8)).astype(np.float32)
    want = ndimage.median_filter(vol, size=size, mode="nearest")
    np.testing.assert_array_equal(np.asarray(median_filter_3d(vol, size)), want)
    vol8 = rng.integers(0, 256, size=(6, 5, 7)).astype(np.uint8)
    got8 = median_filter_3d(vol8, size)
    assert got8.dtype == jnp.uint8
    np.testing.assert_array_equal(
        np.asarray(got8), ndimage.median_filter(vol8, size=size, mode="nearest")
    )
    # Tiny chunks (one slice at a time) give the same answer.
    monkeypatch.setattr(volume_module, "_MEDIAN_CHUNK_BYTES", 1)
    np.testing.assert_array_equal(np.asarray(median_filter_3d(vol, size)), want)


def test_otsu_matches_skimage_and_threshold_binarises():
    rng = np.random.default_rng(2)
    vol = np.concatenate(
        [rng.normal(0.2, 0.05, 3000), rng.normal(0.7, 0.1, 1000)]
    ).astype(np.float32).reshape(10, 20, 20)
    t = otsu_threshold(vol)
    assert t == pytest.approx(float(threshold_otsu(vol)), abs=1e-6)
    assert 0.3 < t < 0.6
    vol8 = np.clip(vol * 255, 0, 255).astype(np.uint8)
    assert otsu_threshold(vol8) == pytest.approx(float(threshold_otsu(vol8)))
    binary = threshold_volume(vol)
    assert binary.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(binary), (vol > t).astype(np.float32))
    np.testing.assert_array_equal(np.asarray(threshold_volume(vol, 0.5)), vol > 0.5)
    assert otsu_threshold(np.full((2, 2, 2), 7.0)) == 7.0


def test_preprocess_recovers_a_sphere_from_a_noisy_thick_slice_scan():
    rng = np.random.default_rng(3)
    # A ball of radius 9 mm sampled on a 1 mm x 1 mm x 2.4 mm grid, grey 150 on 40, noisy.
    z, y, x = np.meshgrid(np.arange(12) * 2.4, np.arange(30), np.arange(30), indexing="ij")
    inside = (x - 15) ** 2 + (y - 15) ** 2 + (z - 13) ** 2 < 81
    raw = np.clip(40 + 110 * inside + rng.normal(0, 25, inside.shape), 0, 255).astype(np.uint8)
    out = np.asarray(preprocess_volume(raw, 2.4))
    assert out.shape == (29, 30, 30)  # round(12 * 2.4)
    zt, yt, xt = np.meshgrid(np.arange(29), np.arange(30), np.arange(30), indexing="ij")
    truth = (xt - 15) ** 2 + (yt - 15) ** 2 + (zt - 13) ** 2 < 81
    assert set(np.unique(out)) <= {0.0, 1.0}
    assert np.mean(out != truth) < 0.02
    # Without the median filter the noise leaves more wrong voxels.
    assert np.mean(np.asarray(preprocess_volume(raw, 2.4, median_size=1)) != truth) > np.mean(
        out != truth
    )


def test_profile_edges_finds_a_sub_sample_edge():
    # Changes c_j = 1 - (j + 1/2 - x0)^2 near x0 (a parabola): the refinement is exact.
    x0 = 6.3
    j = np.arange(14)
    change = np.maximum(1.0 - (j + 0.5 - x0) ** 2 / 4.0, 0.0)
    profile = np.concatenate([[0.0], np.cumsum(change)]).astype(np.float32)  # 15 samples
    falling = -profile[None]
    edges = profile_edges(np.stack([profile, -profile]), spacing=2.0, polarity=0)
    np.testing.assert_allclose(np.asarray(edges.distance), [(x0 - 7) * 2.0] * 2, atol=1e-4)
    np.testing.assert_allclose(np.asarray(edges.strength), [1.0 - 0.2**2 / 4] * 2, atol=1e-5)
    assert bool(edges.found.all())
    # Polarity: a rising edge is not found when a falling one is asked for, and a flat profile
    # finds nothing.
    rising = profile_edges(profile[None], polarity=-1)
    assert not bool(rising.found[0]) and float(rising.distance[0]) == 0.0
    assert bool(profile_edges(falling, polarity=-1).found[0])
    assert not bool(profile_edges(np.ones((1, 5)), min_strength=0.0).found[0])


def _reference_peaks(profiles, spacing, min_strength, polarity):
    """The peak rule written as a plain loop: the first largest change, its parabola vertex
    where it is interior and a strict maximum; a profile with a NaN change finds nothing."""
    out = []
    for p in np.asarray(profiles, np.float64):
        c = np.diff(p)
        s = np.abs(c) if polarity == 0 else polarity * c
        if np.isnan(s).any() or not s.max() > min_strength:
            out.append((0.0, 0.0, False))
            continue
        j = int(np.argmax(s))
        delta = 0.0
        if 0 < j < len(s) - 1:
            curv = s[j - 1] - 2 * s[j] + s[j + 1]
            if curv < 0:
                delta = float(np.clip(0.5 * (s[j - 1] - s[j + 1]) / curv, -0.5, 0.5))
        out.append(((j + 0.5 + delta - len(s) / 2) * spacing, s[j], True))
    return [np.array(v) for v in zip(*out)]


@pytest.mark.parametrize("polarity", [0, 1, -1])
def test_profile_edges_match_a_plain_loop_with_ties_flat_and_nan_profiles(polarity):
    rng = np.random.default_rng(3)
    profiles = rng.normal(size=(400, 21)).astype(np.float32)
    profiles[:100] = np.round(profiles[:100])  # many tied peaks: the first one wins
    profiles[100:110] = 0.0  # flat: nothing found
    profiles[110:120, 7] = np.nan  # a NaN sample: nothing found
    profiles[120:130] = np.arange(21.0)  # equal changes everywhere: the first, at the end
    edges = volume_module._profile_edges_jit(
        jnp.asarray(profiles), jnp.float32(1.5), jnp.float32(0.25), polarity=polarity)
    distance, strength, found = _reference_peaks(profiles, 1.5, 0.25, polarity)
    np.testing.assert_array_equal(np.asarray(edges.found), found)
    np.testing.assert_allclose(np.asarray(edges.distance), distance, atol=1e-5)
    np.testing.assert_allclose(np.asarray(edges.strength), strength, atol=1e-6)


def test_bad_inputs_name_the_argument():
    vol = np.zeros((4, 4, 4), np.float32)
    with pytest.raises(ValueError, match="volume"):
        sample_volume(np.zeros((4, 4)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="points"):
        sample_volume(vol, np.zeros((2, 2)))
    bad = vol.copy()
    bad[1, 1, 1] = np.nan
    with pytest.raises(ValueError, match="volume: expected finite"):
        sample_volume(bad, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="points: expected finite"):
        sample_volume(vol, np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match="slice_spacing"):
        resample_slices(vol, 0.0)
    with pytest.raises(ValueError, match="spacing"):
        resample_slices(vol, 2.4, spacing=-1.0)
    with pytest.raises(ValueError, match="n_slices"):
        resample_slices(vol, 2.4, n_slices=0)
    with pytest.raises(ValueError, match="size"):
        median_filter_3d(vol, 4)
    with pytest.raises(ValueError, match="volume"):
        median_filter_3d(np.zeros((3, 3, 3, 3)))
    with pytest.raises(ValueError, match="threshold"):
        threshold_volume(vol, float("nan"))
    with pytest.raises(ValueError, match="raw"):
        preprocess_volume(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="polarity"):
        profile_edges(np.zeros((2, 5)), polarity=2)
    with pytest.raises(ValueError, match="profiles"):
        profile_edges(np.zeros((2, 2)))
