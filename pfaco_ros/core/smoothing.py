"""Shortcut smoothing: a grid path becomes an any-angle path.

Every new segment is checked with the fcl collision checker (the robot's
sphere swept along it), so the clearance ``robot_radius`` is kept. Three
passes, each only ever shortening the path:

1. string pulling: from each kept vertex, skip ahead while the straight segment
   stays free;
2. random shortcuts (as OMPL's ``shortcutPath``): join two random points on two
   segments when the joining segment is free;
3. vertex reduction: drop any vertex whose neighbours see each other.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .collision import CollisionChecker
from .polyline import drop_zero_segments, path_length

#: Extra clearance of every segment the smoother adds [m]: pieces of accepted segments
#: must pass the exact check too, even where a segment grazes an obstacle's corner.
MARGIN = 1e-3


def smooth_path(points: np.ndarray, checker: CollisionChecker, *,
                rng: Optional[np.random.Generator] = None, shortcuts: int = 1000
                ) -> np.ndarray:
    """Return a shortened, collision-free version of ``points`` (N, ndim) [m].

    The endpoints never move. ``shortcuts`` random shortcut attempts are made
    (0 disables the random pass). The input must itself be collision-free.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) <= 2:
        return pts.copy()
    rng = rng if rng is not None else np.random.default_rng(0)
    pts = _string_pull(pts, checker)
    pts = _random_shortcuts(pts, checker, rng, shortcuts)
    return _reduce_vertices(pts, checker)


def _string_pull(pts: np.ndarray, checker: CollisionChecker) -> np.ndarray:
    out = [pts[0]]
    i = 0
    n = len(pts)
    while i < n - 1:
        j = i + 1
        while j + 1 < n and checker.segment_free(pts[i], pts[j + 1], MARGIN):
            j += 1
        out.append(pts[j])
        i = j
    return np.array(out)


def _random_shortcuts(pts: np.ndarray, checker: CollisionChecker,
                      rng: np.random.Generator, tries: int) -> np.ndarray:
    for _ in range(tries):
        n = len(pts)
        if n < 3:
            break
        i, j = sorted(rng.choice(n - 1, size=2, replace=False))
        if j == i:
            continue
        ti, tj = rng.random(2)
        a = pts[i] + ti * (pts[i + 1] - pts[i])
        b = pts[j] + tj * (pts[j + 1] - pts[j])
        old = (np.linalg.norm(pts[i + 1] - a) + path_length(pts[i + 1:j + 1])
               + np.linalg.norm(b - pts[j]))
        if np.linalg.norm(b - a) >= old - 1e-9:
            continue
        if checker.segment_free(a, b, MARGIN):
            pts = np.vstack([pts[:i + 1], a[None], b[None], pts[j + 1:]])
    return drop_zero_segments(pts)


def _reduce_vertices(pts: np.ndarray, checker: CollisionChecker) -> np.ndarray:
    changed = True
    while changed and len(pts) > 2:
        changed = False
        k = 1
        while k < len(pts) - 1:
            if checker.segment_free(pts[k - 1], pts[k + 1], MARGIN):
                pts = np.delete(pts, k, axis=0)
                changed = True
            else:
                k += 1
    return pts
