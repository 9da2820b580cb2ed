"""Polylines (N, ndim) [m]: length, zero-length segments and straight runs, in one place.

Numpy only, so light callers (the command-line client) can use it without the
collision checker.
"""

from __future__ import annotations

import numpy as np

#: Consecutive points closer than this are one point [m].
SAME_POINT = 1e-12


def path_length(points: np.ndarray) -> float:
    """Length [m] of a polyline (N, ndim); 0 for fewer than two points."""
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def drop_zero_segments(points: np.ndarray) -> np.ndarray:
    """Return ``points`` without zero-length segments; both endpoints stay exact.

    A point within :data:`SAME_POINT` of its predecessor is dropped; when the
    last point is such a repeat, it replaces the point it repeats, so the path
    still ends exactly where it did.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return pts.copy()
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > SAME_POINT
    out = pts[keep]
    if not keep[-1]:
        out[-1] = pts[-1]
    return out


def drop_collinear(points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Return ``points`` without the interior points where the polyline goes straight on.

    A point is dropped when the segments before and after it have the same direction
    (unit vectors within ``tol``): the polyline covers the same points, so it sweeps the
    same volume and has the same length, with fewer segments to check and publish.
    The endpoints stay.
    """
    pts = drop_zero_segments(points)
    if len(pts) < 3:
        return pts
    d = np.diff(pts, axis=0)
    unit = d / np.linalg.norm(d, axis=1, keepdims=True)
    turn = np.linalg.norm(unit[1:] - unit[:-1], axis=1) > tol
    return pts[np.concatenate([[True], turn, [True]])]
