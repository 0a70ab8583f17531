"""Silhouettes to landmarks (image/_silhouette): landmarks on the true boundary, equal
arc-length spacing, a consistent start and direction, and honest per-frame status."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from skimage import measure

from jaxshape import data, image
from jaxshape.geometry import resample_polyline, signed_area
from jaxshape.io import load_imm_hands

H, W = 240, 320


def ellipse(cx=160.0, cy=120.0, a=70.0, b=45.0, n=4000, angle=0.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(angle), np.sin(angle)
    x, y = a * np.cos(t), b * np.sin(t)
    return np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=-1)


def closed_signed_area(points):
    return float(signed_area(jnp.asarray(points, jnp.float32)))


@pytest.fixture(scope="module")
def gesture_frames():
    """One rendered frame per named gesture, with its ground truth."""
    return {name: data.render_hand(jax.random.key(0), pose)
            for name, pose in data.GESTURES.items()}


@pytest.mark.parametrize("blur,noise", [(0.0, 0.0), (1.0, 0.0), (1.0, 0.03)])
def test_free_ellipse_landmarks_on_analytic_boundary(getkey, blur, noise):
    truth = ellipse()
    img = image.render_shape(getkey(), truth, (H, W), blur=blur, noise=noise)
    s = image.extract_silhouette(img, entry=None)
    assert s.status == "ok" and s.closed
    d = image.distance_to_polyline(s.landmarks, truth)
    assert d.mean() < 0.3 and d.max() < 0.8
    # start: the outermost crossing of the ray straight down from the centroid
    np.testing.assert_allclose(s.landmarks[0], [160.0, 165.0], atol=0.4)
    assert closed_signed_area(s.landmarks) > 0  # clockwise on screen


def test_hand_landmarks_on_ground_truth(gesture_frames):
    for name, f in gesture_frames.items():
        s = image.extract_silhouette(f.image)
        assert s.status == "ok" and not s.closed, name
        d = image.distance_to_polyline(s.landmarks, f.contour)
        assert d.mean() < 0.3 and d.max() < 1.0, (name, d.mean(), d.max())
        # the ends sit on the bottom row's centre line where the true outline crosses it
        crossing = f.contour[np.abs(f.contour[:, 1] - (H - 1)) < 0.2, 0]
        assert s.landmarks[0, 1] == H - 1 and s.landmarks[-1, 1] == H - 1
        assert abs(s.landmarks[0, 0] - crossing.min()) < 0.5, name  # left end of the cut
        assert abs(s.landmarks[-1, 0] - crossing.max()) < 0.5, name


def test_dense_contour_matches_marching_squares(gesture_frames):
    """The refined boundary against an independent sub-pixel reference: scikit-image's
    marching squares at the same threshold."""
    f = gesture_frames["open"]
    img = f.image.astype(np.float64) / 255.0
    s = image.extract_silhouette(f.image)
    ref = max(measure.find_contours(img, s.threshold), key=len)[:, ::-1]  # (row, col) -> xy
    d = image.distance_to_polyline(s.contour, ref, closed=False)
    assert np.median(d) < 0.1 and np.percentile(d, 99) < 0.5


def test_arc_length_spacing_equal(getkey, gesture_frames):
    for name, f in gesture_frames.items():
        s = image.extract_silhouette(f.image, 100)
        pos = image.arc_length_positions(s.contour, s.landmarks)
        gaps = np.diff(pos)
        assert len(gaps) == 99
        assert (gaps.max() - gaps.min()) / gaps.mean() < 0.01, name
        np.testing.assert_allclose(pos[-1], np.sum(np.linalg.norm(np.diff(s.contour, axis=0),
                                                                  axis=1)), rtol=1e-6)
    # closed contours too, the last gap running back to the start
    img = image.render_shape(getkey(), ellipse(), (H, W))
    s = image.extract_silhouette(img, 64, entry=None)
    pos = image.arc_length_positions(s.contour, s.landmarks, closed=True)
    length = np.sum(np.linalg.norm(np.diff(np.concatenate([s.contour, s.contour[:1]]), axis=0),
                                   axis=1))
    gaps = np.diff(np.concatenate([pos, [length]]))
    assert (gaps.max() - gaps.min()) / gaps.mean() < 0.01


def test_landmarks_are_geometry_resampling(gesture_frames):
    s = image.extract_silhouette(gesture_frames["point"].image, 50)
    ref = np.asarray(resample_polyline(jnp.asarray(s.contour, jnp.float32), 50, closed=False))
    np.testing.assert_allclose(s.landmarks, ref, atol=2e-3)


def test_start_and_direction_consistent_across_sequence(getkey):
    seq = data.three_gestures(getkey(), 36, transition=8, hold=2)
    sil = image.extract_silhouettes(seq.frames)
    assert sil.valid.all() and sil.landmarks.shape == (36, 100, 2) and not sil.closed
    for lm, truth in zip(sil.landmarks, seq.contours):
        assert closed_signed_area(lm) > 0  # closed by the cut: clockwise on screen
        assert lm[0, 1] == H - 1 and lm[0, 0] < lm[-1, 0]  # left end of the cut first
        crossing = truth[np.abs(truth[:, 1] - (H - 1)) < 0.2, 0]
        assert abs(lm[0, 0] - crossing.min()) < 0.5
    # the start follows the wrist smoothly: no jumps between frames
    assert np.abs(np.diff(sil.landmarks[:, 0, 0])).max() < 3.0


@pytest.mark.parametrize("k,entry", [(1, "right"), (2, "top"), (3, "left")])
def test_other_entry_edges_match_rotated_frames(gesture_frames, k, entry):
    """A frame turned by 90° k times enters from another edge; rotation keeps the
    direction, so the landmarks are the bottom-entry landmarks turned the same way."""
    f = gesture_frames["open"].image
    base = image.extract_silhouette(f).landmarks
    turned = image.extract_silhouette(np.ascontiguousarray(np.rot90(f, k)), entry=entry)
    assert turned.status == "ok"
    pts = base.copy()
    h, w = f.shape
    for _ in range(k):  # np.rot90 maps (x, y) in an (h, w) image to (y, w - 1 - x)
        pts = np.stack([pts[:, 1], w - 1 - pts[:, 0]], axis=-1)
        h, w = w, h
    np.testing.assert_allclose(turned.landmarks, pts, atol=1e-3)


def table(leg):
    """A thick 'table' top with two legs, the left one `leg` px wide: as it widens, the
    vertical through the centroid (which is in the top) moves from over the gap between the
    legs to over the left leg."""
    x = 80.0 + leg
    return np.array([[80, 20], [240, 20], [240, 180], [200, 180], [200, 120], [x, 120],
                     [x, 180], [80, 180]], float)


def test_closed_start_ray_rule_and_follow_start(getkey):
    # the ray rule: straight down from the centroid, the outermost crossing
    for angle in (0.0, 0.3):
        truth = ellipse(angle=angle)
        s = image.extract_silhouette(image.render_shape(getkey(), truth, (H, W)), entry=None)
        below = truth[(np.abs(truth[:, 0] - 160.0) < 1.0) & (truth[:, 1] > 120)]
        assert abs(s.landmarks[0, 0] - 160.0) < 0.3
        assert abs(s.landmarks[0, 1] - below[:, 1].mean()) < 0.5
    # where the ray changes branch the ray start jumps; the follow rule does not
    legs = np.linspace(20, 100, 41)
    frames = [image.render_shape(getkey(), table(leg), (H, W)) for leg in legs]
    ray = image.extract_silhouettes(frames, entry=None)
    follow = image.extract_silhouettes(frames, entry=None, follow_start=True)
    assert ray.valid.all() and follow.valid.all() and ray.closed
    np.testing.assert_allclose(follow.landmarks[0], ray.landmarks[0], atol=1e-6)
    assert abs(ray.landmarks[0, 0, 1] - 120.0) < 0.5  # under the table top, between the legs
    assert abs(ray.landmarks[-1, 0, 1] - 180.0) < 0.5  # at the foot of the wide left leg
    assert np.abs(np.diff(ray.landmarks[:, 0, 1])).max() > 50
    # the follow start is pushed along by the leg's edge (2 px a frame) but never jumps
    assert np.linalg.norm(np.diff(follow.landmarks[:, 0], axis=0), axis=1).max() < 3.0
    assert closed_signed_area(follow.landmarks[-1]) > 0


def test_empty_cut_and_detached_frames_are_reported(getkey, gesture_frames):
    hand = gesture_frames["open"].image
    dark = np.full((H, W), 20, np.uint8)
    rng = np.random.default_rng(0)
    noisy = np.clip(20 + rng.normal(0, 6, (H, W)), 0, 255).astype(np.uint8)
    cut = hand.copy()
    cut[100:140, :30] = 218  # a bright bar touching the left edge, joined to nothing
    cut[110:130, 30:200] = 218  # ... and joined to the hand
    disc = image.render_shape(getkey(), ellipse(a=40, b=40), (H, W))
    sil = image.extract_silhouettes([hand, dark, cut, disc, noisy, hand])
    assert sil.status == ("ok", "empty", "cut", "detached", "empty", "ok")
    np.testing.assert_array_equal(sil.valid, [True, False, False, False, False, True])
    np.testing.assert_array_equal(sil.frame_index, np.arange(6))
    assert np.isnan(sil.landmarks[1:5]).all() and np.isfinite(sil.landmarks[[0, 5]]).all()
    np.testing.assert_array_equal(sil.shapes, sil.landmarks[[0, 5]])
    assert sil.counts() == {"ok": 2, "empty": 2, "cut": 1, "detached": 1}
    assert sil.contours[1].shape == (0, 2)
    # a free object touching any border is cut when no entry edge is expected
    assert image.extract_silhouette(hand, entry=None).status == "cut"
    assert image.extract_silhouette(disc, entry=None).status == "ok"
    # specks below min_area are no object
    speck = dark.copy()
    speck[50:55, 50:55] = 255
    assert image.extract_silhouette(speck, min_area=100).status == "empty"


def test_polarity_threshold_and_mask(gesture_frames):
    f = gesture_frames["fist"]
    s = image.extract_silhouette(f.image)
    dark = image.extract_silhouette(255 - f.image, polarity="dark")
    np.testing.assert_allclose(dark.landmarks, s.landmarks, atol=0.02)
    fixed = image.extract_silhouette(f.image.astype(np.float32) / 255.0, threshold=0.5)
    assert image.distance_to_polyline(fixed.landmarks, f.contour).mean() < 0.3
    mask, t = image.silhouette_mask(f.image)
    assert mask.dtype == bool and 0.2 < t < 0.7
    # the mask is the hand: nearly all its pixels are inside the true outline
    ys, xs = np.nonzero(mask)
    grid = np.zeros((H, W), np.uint8)
    import cv2

    cv2.fillPoly(grid, [np.round(f.contour).astype(np.int32).reshape(-1, 1, 2)], 1)
    assert (grid[ys, xs] == 1).mean() > 0.99 and abs(mask.sum() - grid[:H].sum()) < 0.03 * (
        mask.sum())


def test_imm_photo_gives_one_closed_contour_following_the_hand(shared_data):
    imm = load_imm_hands()
    import cv2

    # photos 0-9 show the hand free of the border (a closed contour); in the others the
    # bare forearm runs off the right edge (an open one, entering from the right)
    for k, entry in ((0, None), (3, None), (20, "right")):
        photo = cv2.imread(imm.image_paths[k])
        assert photo.shape == (600, 800, 3)
        s = image.extract_silhouette(photo, 100, entry=entry, channel="red_minus_green",
                                     open_radius=2, min_area=5000)
        assert s.status == "ok" and s.closed == (entry is None)
        if entry is not None:
            assert image.extract_silhouette(photo, entry=None, channel="red_minus_green",
                                            open_radius=2, min_area=5000).status == "cut"
            assert np.all(s.landmarks[[0, -1], 0] == 799)  # the ends on the right edge
        assert s.landmarks.shape == (100, 2) and np.isfinite(s.landmarks).all()
        # the 56 hand-placed landmarks lie on the extracted outline...
        d = image.distance_to_polyline(imm.shapes[k], s.contour, closed=s.closed)
        assert np.median(d) < 4.0 and np.percentile(d, 90) < 10.0, (k, np.median(d))
        # ...and the outline follows them: most of it is near the annotated contour (the
        # rest closes the wrist, which the annotation leaves open)
        back = image.distance_to_polyline(s.contour, imm.shapes[k], closed=False)
        assert (back < 10.0).mean() > 0.8
        if entry is None:  # one object, of the annotated hand's size
            area = abs(closed_signed_area(s.contour))
            assert 0.9 < area / abs(closed_signed_area(imm.shapes[k])) < 1.3


def test_validation_errors():
    img = np.zeros((H, W), np.uint8)
    with pytest.raises(ValueError, match="n_landmarks"):
        image.extract_silhouette(img, 2)
    with pytest.raises(ValueError, match="threshold"):
        image.extract_silhouette(img, threshold=1.5)
    with pytest.raises(ValueError, match="threshold"):
        image.extract_silhouette(img, threshold="mean")
    with pytest.raises(ValueError, match="entry"):
        image.extract_silhouette(img, entry="middle")
    with pytest.raises(ValueError, match="channel"):
        image.extract_silhouette(img, channel="red_minus_green")
    with pytest.raises(ValueError, match="frame"):
        image.extract_silhouette(np.zeros((4, 4, 4), np.uint8))
    with pytest.raises(ValueError, match="frame"):
        image.extract_silhouette(np.full((H, W), np.nan, np.float32))
    with pytest.raises(ValueError, match="start_direction"):
        image.extract_silhouette(img, start_direction=(0, 0))
    with pytest.raises(ValueError, match="frames"):
        image.extract_silhouettes([])
    with pytest.raises(ValueError, match="colour"):
        image.extract_silhouettes([img], colour="red")
    with pytest.raises(ValueError, match="min_area"):
        image.silhouette_mask(img, min_area=0)
    with pytest.raises(ValueError, match="entry"):  # not an option of the mask
        image.silhouette_mask(img, entry=None)
