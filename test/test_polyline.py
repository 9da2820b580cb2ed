"""Polyline rules (pfaco_ros.core.polyline): length, zero-length segments, straight runs."""

import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros.core.polyline import drop_collinear, drop_zero_segments, path_length
import pytest


def test_length_of_a_polyline_and_of_degenerate_ones():
    assert path_length(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]])) == pytest.approx(6.0)
    assert path_length(np.zeros((1, 3))) == 0.0
    assert path_length(np.zeros((0, 2))) == 0.0


def test_repeats_are_dropped_and_the_endpoints_stay_exact():
    end = np.array([2.0, 1.0 + 1e-13])
    pts = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [2.0, 1.0], end])
    out = drop_zero_segments(pts)
    assert len(out) == 3
    assert np.array_equal(out[0], pts[0]) and np.array_equal(out[-1], end)
    assert np.all(np.linalg.norm(np.diff(out, axis=0), axis=1) > 1e-12)
    assert path_length(out) == pytest.approx(path_length(pts))


def test_drop_collinear_keeps_the_corners_and_the_ends():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 0.0], [3.0, 1.0], [4.0, 2.0],
                    [4.0, 3.0]])
    assert_allclose(drop_collinear(pts), [[0.0, 0.0], [2.0, 0.0], [4.0, 2.0], [4.0, 3.0]])
    assert_allclose(drop_collinear(pts[:2]), pts[:2])
