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


@pytest.mark.parametrize("closed", [False, True])
def test_pruned_distance_equals_every_segment_measured(closed):
    """The block-pruned search of dense outlines is exact: equal to measuring every segment,
    on random polylines long enough to be pruned and on points near and far."""
    from jaxshape.eval._tracking import _nearest_on_polyline

    rng = np.random.default_rng(3)
    for _ in range(20):
        k = int(rng.integers(256, 900))
        poly = np.cumsum(rng.normal(0, 2.0, (k, 2)), axis=0)
        pts = poly[rng.integers(0, k, 30)] + rng.normal(0, rng.uniform(0.1, 40), (30, 2))
        np.testing.assert_allclose(_nearest_on_polyline(pts, poly, closed),
                                   eval.point_to_polyline(pts, poly, closed), atol=1e-9)


def test_contour_errors_are_the_per_frame_distances():
    th = np.linspace(0, 2 * np.pi, 3000, endpoint=False)
    outlines = [np.stack([60 + r * np.cos(th), 60 + r * np.sin(th)], -1) for r in (20, 30, 40)]
    shapes = np.stack([o[::30] + 1.5 for o in outlines]).astype(np.float32)
    shapes[1, 4] = np.nan
    errs = eval.contour_errors(shapes, outlines, height=90.0)
    want = [eval.contour_distance(s, o, height=90.0) for s, o in zip(shapes, outlines)]
    np.testing.assert_allclose(errs, want)
    assert np.isnan(errs[1]) and np.all(np.isfinite(errs[[0, 2]]))
    with pytest.raises(ValueError, match="outlines"):
        eval.contour_errors(shapes, outlines[:2])


def test_the_gap_below_the_frame_is_not_boundary():
    """A U-shaped open contour that is exactly the part of a closed outline inside the
    frame is at distance 0: nothing is measured across the gap the cut leaves."""
    th = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    outline = np.stack([50 + 30 * np.cos(th), 50 + 30 * np.sin(th)], -1)
    inside = outline[outline[:, 1] <= 69.0]
    start = int(np.argmax(np.diff(np.flatnonzero(outline[:, 1] <= 69.0)) > 1)) + 1
    shape = np.roll(inside, -start, axis=0)[::20]  # one open arc, end to end
    assert eval.contour_distance(shape, outline, height=70.0) == pytest.approx(0.0, abs=0.02)


def test_tracking_summary_counts():
    errors = np.array([1, 1, 9, 9, 1, 1, 1, np.nan, 9, 9], float)
    s = eval.tracking_summary(errors, np.linspace(0, 1, 10), [2, 7], 2.0)
    assert s["tracked_fraction"] == 0.5 and s["recovery_frames"] == [2, None]
    assert s["recovered_fraction"] == 0.5 and s["median_error_px"] == 1.0
    assert s["mean_fitness"] == pytest.approx(0.5)
