"""Tracking errors: point-to-polyline distances and the contour distance against closed
forms, and the per-change recovery count."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import eval

SQUARE = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], np.float32)


def test_point_to_polyline_matches_the_geometry():
    pts = np.array([[5, -3], [13, 5], [5, 5], [-2, -2], [5, 12]], np.float32)
    want_closed = [3, 3, 5, np.hypot(2, 2), 2]
    np.testing.assert_allclose(eval.point_to_polyline(pts, SQUARE, True), want_closed, rtol=1e-6)
    # open: the left side (0,10)-(0,0) is missing, so (5, 5) is 5 from the top/bottom/right
    # and the point left of the square is measured to the nearest remaining segment
    open_d = eval.point_to_polyline(np.array([[-3, 5]], np.float32), SQUARE, False)
    np.testing.assert_allclose(open_d, [np.hypot(3, 5)], rtol=1e-6)
    jax_d = eval.point_to_polyline(jnp.asarray(pts), jnp.asarray(SQUARE), True)
    np.testing.assert_allclose(np.asarray(jax_d), want_closed, rtol=1e-5)


def test_contour_distance_of_concentric_circles_is_the_radius_gap():
    th = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = lambda r: np.stack([r * np.cos(th), r * np.sin(th)], -1).astype(np.float32)  # noqa: E731
    d = eval.contour_distance(circle(50.0)[::4], circle(47.0), closed=True)
    assert d == pytest.approx(3.0, abs=0.02)
    # sliding the landmarks along the same curve costs nothing
    assert eval.contour_distance(np.roll(circle(50.0), 7, axis=0), circle(50.0),
                                 closed=True) == pytest.approx(0.0, abs=0.01)


def test_outline_below_the_frame_is_left_out():
    shape = np.array([[0, 0], [10, 0]], np.float32)  # the top edge only
    outline = np.array([[0, 0], [10, 0], [10, 30], [0, 30]], np.float32)
    full = eval.contour_distance(shape, outline)
    cut = eval.contour_distance(shape, outline, height=1.0)
    assert cut == pytest.approx(0.0, abs=1e-6) and full > 3.0
    assert np.isnan(eval.contour_distance(np.full((3, 2), np.nan), outline))
    with pytest.raises(ValueError, match="shape"):
        eval.contour_distance(np.zeros((3, 3)), outline)


def test_recovery_frames_and_tracked_fraction():
    errors = np.array([1, 1, 9, 9, 1, 1, 1, 9, 9, 9, 1, 2, 1], float)
    np.testing.assert_array_equal(eval.recovery_frames(errors, [2, 7], 2.0), [2, 3])
    np.testing.assert_array_equal(eval.recovery_frames(errors, [2, 7], 2.0, hold=4), [np.nan,
                                                                                      np.nan])
    assert eval.tracked_fraction(np.array([1.0, np.nan, 3.0, 2.0]), 2.0) == 0.5
    with pytest.raises(ValueError, match="errors"):
        eval.tracked_fraction(np.zeros((2, 2)), 1.0)
