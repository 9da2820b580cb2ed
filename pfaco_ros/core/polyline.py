"""Polylines (N, ndim) [m]: their length and their zero-length segments, in one place.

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
