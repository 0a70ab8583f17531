"""The articulated 2D hand (data/_hand2d, data/_hand2d_sequences): accurate ground truth,
the phenomena of Fig 5.1 (webs vanishing, turning sideways), scripted sequences, speed
control, determinism, and the automatic pipeline to a shape set."""

import inspect

import jax
import numpy as np
import pytest
from skimage import measure

from jaxshape import data, image

H, W = 240, 320
KEY = jax.random.key(0)  # the frames below draw no noise or clutter: any key gives them


def row_runs(frame, y, level=0.5):
    """How many separate bright runs the image row `y` crosses."""
    row = frame[int(y)].astype(np.float64) / 255.0 > level
    return int(np.sum(np.diff(np.concatenate([[0], row.astype(np.int8), [0]])) == 1))


def width_at(frame, y, level=0.5):
    row = np.flatnonzero(frame[int(y)].astype(np.float64) / 255.0 > level)
    return 0 if row.size == 0 else int(row[-1] - row[0] + 1)


def test_ground_truth_matches_the_image():
    """The traced outline against scikit-image's marching squares on an unblurred render
    (half-coverage level) and against the capsule geometry at a fingertip."""
    pose = data.GESTURES["open"]
    f = data.render_hand(KEY, pose, blur=0.0)
    assert f.image.shape == (H, W) and f.image.dtype == np.uint8
    img = f.image.astype(np.float64) / 255.0
    level = 0.5 * (20 + 217) / 255.0
    ref = max(measure.find_contours(img, level), key=len)[:, ::-1]
    inside = ref[ref[:, 1] < H - 2]  # the image edge is not part of the outline
    d = image.distance_to_polyline(inside, f.contour)
    assert np.median(d) < 0.1 and np.percentile(d, 99) < 0.3
    # the middle fingertip: the outline passes one distal radius beyond the tip's centre
    g = data.HandGeometry()
    r = 0.5 * g.finger_widths[1] * 0.94**2
    dist = np.linalg.norm(f.contour - f.tips[1], axis=1)
    assert abs(dist.min() - r) < 0.15
    # clockwise on screen, closed below the image
    x, y = f.contour[:, 0], f.contour[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    assert f.contour[:, 1].max() > H


def test_webs_vanish_when_fingers_close():
    """Fig 5.1, top: spread fingers are four runs across a row through them, closed
    fingers one; the boundary then runs across their tops and is much shorter."""
    opened = data.render_hand(KEY, data.GESTURES["open"])
    closed = data.render_hand(KEY, data.GESTURES["together"])
    y = np.percentile(opened.tips[:4, 1], 90) + 12  # a row just below the fingertips
    assert row_runs(opened.image, y) == 4
    assert row_runs(closed.image, y) == 1

    def length(c):
        c = c[c[:, 1] < H - 1]
        return np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1))

    assert length(closed.contour) < 0.8 * length(opened.contour)


def test_turning_sideways_narrows_the_hand():
    """Fig 5.1, bottom: the side view is narrower across the palm and fingers."""
    flat = data.render_hand(KEY, data.GESTURES["flat"])
    side = data.render_hand(KEY, data.GESTURES["side"])
    for y in (190, 140):  # through the palm, through the fingers
        assert width_at(side.image, y) < 0.6 * width_at(flat.image, y)


def test_fist_and_point_shorten_the_fingers():
    open_ = data.render_hand(KEY, data.GESTURES["open"])
    fist = data.render_hand(KEY, data.GESTURES["fist"])
    point = data.render_hand(KEY, data.GESTURES["point"])
    assert fist.tips[:4, 1].min() > open_.tips[:4, 1].max()  # every fingertip is lower
    assert point.tips[0, 1] < fist.tips[1:4, 1].min() - 30  # the index stays up
    # thumb out vs in: the thumb tip far from the palm's side, or beside it
    out = data.render_hand(KEY, data.GESTURES["thumb_out"])
    assert out.tips[4, 0] < fist.tips[4, 0] - 20


def test_same_key_same_sequence():
    a = data.hand_training_sequence(jax.random.key(5), 8, noise=0.02)
    b = data.hand_training_sequence(jax.random.key(5), 8, noise=0.02)
    c = data.hand_training_sequence(jax.random.key(6), 8, noise=0.02)
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert not np.array_equal(a.frames, c.frames)


def test_same_key_same_frame():
    pose = data.GESTURES["open"]
    a = data.render_hand(jax.random.key(3), pose, noise=0.03, clutter=6)
    b = data.render_hand(jax.random.key(3), pose, noise=0.03, clutter=6)
    c = data.render_hand(jax.random.key(4), pose, noise=0.03, clutter=6)
    np.testing.assert_array_equal(a.image, b.image)
    assert not np.array_equal(a.image, c.image)
    np.testing.assert_array_equal(a.contour, c.contour)  # the ground truth draws nothing
    surface = data.clutter_backdrop(jax.random.key(3), (H, W), 6)
    np.testing.assert_array_equal(surface, data.clutter_backdrop(jax.random.key(3), (H, W), 6))


def test_speed_and_step_sampling():
    key = jax.random.key(11)
    normal = data.hand_test_sequence(key, 41)
    fast = data.hand_test_sequence(key, 6, step=8)
    # every eighth frame of the same script: the same poses
    np.testing.assert_allclose(fast.poses, normal.poses[::8], atol=1e-9)
    assert fast.labels == normal.labels[::8]
    # speed 2 plays the same script twice as fast (the drift keeps its own clock)
    quick = data.hand_sequence(key, data.hand_test_steps(key, 6), 30, speed=2.0, drift=0.0)
    slow = data.hand_sequence(key, data.hand_test_steps(key, 6), 60, speed=1.0, drift=0.0)
    np.testing.assert_allclose(quick.poses[10, :20], slow.poses[20, :20], atol=1e-9)


def test_three_gesture_set():
    seq = data.three_gestures(jax.random.key(2), 120, transition=10, hold=4)
    assert set(seq.labels) <= set(data.THREE_GESTURES)
    assert set(seq.phase) <= {"hold", "transition"} and len(seq.changes) == 0
    assert len(seq.frames) == len(seq.contours) == len(seq.labels) == 120
    steps = data.three_gesture_steps(jax.random.key(2), 60)
    pairs = {(a.gesture, b.gesture) for a, b in zip(steps, steps[1:])}
    # every edge of the triangle, both ways round
    assert pairs == {(a, b) for a in data.THREE_GESTURES for b in data.THREE_GESTURES if a != b}


def test_training_sequence_contains_both_kinds_of_change():
    default = inspect.signature(data.hand_training_sequence).parameters["n_frames"].default
    assert default >= 1000
    steps = data.training_steps(jax.random.key(0), 120)
    frames = np.cumsum([s.transition + s.hold for s in steps])
    used = steps[: int(np.searchsorted(frames, default)) + 1]
    moves = [frozenset((a.gesture, b.gesture)) for a, b in zip(used, used[1:])]
    assert all(m in data.SMOOTH_TRANSITIONS | data.SUDDEN_TRANSITIONS for m in moves)
    for sudden in data.SUDDEN_TRANSITIONS:
        assert moves.count(sudden) >= 3  # each discontinuity seen repeatedly
    for g in ("open", "fist", "point", "thumb_out"):
        assert g in {s.gesture for s in used}
    assert all(b.sudden == (m in data.SUDDEN_TRANSITIONS) for b, m in zip(used[1:], moves))


def test_test_sequence_changes_suddenly_about_every_30_frames():
    seq = data.hand_test_sequence(jax.random.key(4), 130, change_every=30)
    gaps = np.diff(seq.changes)
    assert len(seq.changes) >= 4 and np.all((gaps >= 24) & (gaps <= 36))
    assert all(seq.phase[c] == "sudden" for c in seq.changes)

    def outline_length(c):
        c = c[c[:, 1] < H - 1]
        return np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1))

    lengths = np.array([outline_length(c) for c in seq.contours])
    steady = [t for t in range(1, 130) if all(abs(t - c) > 3 for c in seq.changes)]
    typical = np.percentile(np.abs(np.diff(lengths))[np.array(steady) - 1], 95)
    for c in seq.changes[seq.changes + data.SUDDEN_FRAMES < 130]:
        jump = abs(lengths[c + data.SUDDEN_FRAMES - 1] - lengths[c - 1])
        assert jump > 5 * typical  # the silhouette jumps across the change


def test_partial_changes_go_that_fraction_of_the_way():
    """`jump=0.5`: every other change goes half-way to the partner gesture (from "open" to
    "together", whose abduction is 0, the abduction halves exactly), the next one back."""
    seq = next(s for s in (data.hand_test_sequence(jax.random.key(k), 100, jump=0.5)
                           for k in range(8)) if s.labels[0] == "open")
    assert len(seq.changes) >= 3
    assert all(seq.phase[c] == "sudden" for c in seq.changes)
    out, back = seq.changes[0::2], seq.changes[1::2]
    for c in out[out + data.SUDDEN_FRAMES < 100]:
        np.testing.assert_allclose(seq.poses[c + data.SUDDEN_FRAMES - 1, 0:4],
                                   0.5 * seq.poses[c - 1, 0:4], atol=1e-12)
    for c in back[back + data.SUDDEN_FRAMES < 100]:  # back to a fresh "open" keyframe
        after = seq.poses[c + data.SUDDEN_FRAMES - 1, 0:4]
        assert np.all(np.abs(after) > 1.5 * np.abs(seq.poses[c - 1, 0:4]))
    with pytest.raises(ValueError, match="jump"):
        data.hand_test_sequence(jax.random.key(0), 10, jump=1.5)
    with pytest.raises(ValueError, match="fraction"):
        data.hand_sequence(jax.random.key(0), [data.GestureStep("open", 1, 4, False, 0.0)], 3)


def test_clutter_and_noise_keep_the_silhouette():
    seq = data.hand_training_sequence(jax.random.key(9), 6, noise=0.04, clutter=12)
    clean = data.hand_training_sequence(jax.random.key(9), 6)
    np.testing.assert_allclose(seq.poses, clean.poses)
    assert np.abs(seq.frames.astype(int) - clean.frames.astype(int)).mean() > 2
    sil = image.extract_silhouettes(seq.frames, threshold=0.5)
    assert sil.valid.all()
    for lm, truth in zip(sil.landmarks, seq.contours):
        assert image.distance_to_polyline(lm, truth).mean() < 1.0


def test_shape_set_pipeline_and_sliding_landmarks():
    seq = data.hand_sequence(jax.random.key(1), [data.GestureStep("open", 1, 2),
                                                 data.GestureStep("point", 12, 2)], 16)
    shapes = data.hand_shape_set(seq, 100)
    assert shapes.shapes.shape == (16, 100, 2) and shapes.shapes.dtype == np.float32
    assert shapes.labels == seq.labels and np.array_equal(shapes.frame_index, np.arange(16))
    # landmarks are not in correspondence: the index fingertip's nearest landmark slides
    nearest = [int(np.argmin(np.linalg.norm(s - t[0], axis=1)))
               for s, t in zip(shapes.shapes, seq.tips)]
    assert abs(nearest[-1] - nearest[0]) >= 5
    assert np.isfinite(shapes.shapes).all()  # ready for PDM.fit / HPDM.fit as it is
    assert shapes.silhouettes.counts()["ok"] == 16


def test_validation():
    with pytest.raises(ValueError, match="unknown gesture"):
        data.hand_sequence(jax.random.key(0), [data.GestureStep("wave", 3, 3)], 4)
    with pytest.raises(ValueError, match="rotation"):
        data.render_hand(KEY, data.GESTURES["open"]._replace(rotation=2.0))
    with pytest.raises(ValueError, match="key"):
        data.render_hand(None, data.GESTURES["open"], noise=0.1)
    with pytest.raises(ValueError, match="colour"):
        data.render_hand(KEY, data.GESTURES["open"], colour=0.5)
    with pytest.raises(ValueError, match="foreground"):
        data.hand_sequence(KEY, [data.GestureStep("open", 1, 4)], 3, foreground=1.5)
    with pytest.raises(ValueError, match="key"):
        data.clutter_backdrop(np.random.default_rng(0), (H, W), 4)
    with pytest.raises(ValueError, match="count"):
        data.clutter_backdrop(KEY, (H, W), -1)
    with pytest.raises(ValueError, match="scale"):
        data.render_hand(KEY, data.GESTURES["open"]._replace(scale=0.0))
    with pytest.raises(ValueError, match="steps"):
        data.hand_sequence(jax.random.key(0), [data.GestureStep("open", 1, 1)], 10)
    with pytest.raises(ValueError, match="v"):
        data.HandPose.from_vector(np.zeros(3))
    v = data.GESTURES["point"].to_vector()
    assert v.shape == (data.POSE_SIZE,)
    np.testing.assert_array_equal(data.HandPose.from_vector(v).to_vector(), v)
