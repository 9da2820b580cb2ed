"""Shortcut smoothing: a grid path becomes an any-angle path.

Every new segment is checked with the fcl collision checker (the robot's
sphere swept along it), so the clearance ``robot_radius`` is kept. Three
passes, each only ever shortening the path:

1. string pulling: from each kept vertex, skip ahead while the straight segment
   stays free;
2. random shortcuts (as OMPL's ``shortcutPath``): join two random points on two
   segments when the joining segment is free;
3. vertex reduction: drop any vertex whose neighbours see each other.

With a ``deadline`` each pass stops when it passes and keeps what it has: every
accepted change was checked, so a smoothing cut short is still collision-free.
"""

from __future__ import annotations

from time import perf_counter
from typing import Optional

import numpy as np

from .collision import CollisionChecker
from .polyline import drop_zero_segments, path_length

#: Extra clearance of every segment the smoother adds [m]: pieces of accepted segments
#: must pass the exact check too, even where a segment grazes an obstacle's corner.
MARGIN = 1e-3


def smooth_path(points: np.ndarray, checker: CollisionChecker, *,
                rng: Optional[np.random.Generator] = None, shortcuts: int = 1000,
                deadline: Optional[float] = None) -> np.ndarray:
    """Return a shortened, collision-free version of ``points`` (N, ndim) [m].

    The endpoints never move. ``shortcuts`` random shortcut attempts are made
    (0 disables the random pass). The input must itself be collision-free.
    ``deadline`` (a ``time.perf_counter()`` value) cuts the work short; see
    :func:`smooth_path_within`.
    """
    return smooth_path_within(points, checker, rng=rng, shortcuts=shortcuts,
                              deadline=deadline)[0]


def smooth_path_within(points: np.ndarray, checker: CollisionChecker, *,
                       rng: Optional[np.random.Generator] = None, shortcuts: int = 1000,
                       deadline: Optional[float] = None) -> tuple:
    """Return (smoothed path, complete): :func:`smooth_path` with a wall-time deadline.

    ``complete`` is False when the deadline stopped a pass early; the path is
    then the partly smoothed one (still collision-free).
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) <= 2:
        return pts.copy(), True
    late = _Deadline(deadline)
    rng = rng if rng is not None else np.random.default_rng(0)
    pts = _string_pull(pts, checker, late)
    pts = _random_shortcuts(pts, checker, rng, shortcuts, late)
    pts = _reduce_vertices(pts, checker, late)
    return pts, not late.passed


class _Deadline:
    """A wall-time deadline that remembers whether it was ever found passed."""

    def __init__(self, deadline: Optional[float]):
        self.deadline = deadline
        self.passed = False

    def __call__(self) -> bool:
        if self.deadline is not None and not self.passed:
            self.passed = perf_counter() >= self.deadline
        return self.passed


def _string_pull(pts: np.ndarray, checker: CollisionChecker, late: _Deadline) -> np.ndarray:
    out = [pts[0]]
    i = 0
    n = len(pts)
    while i < n - 1:
        if late():
            out.extend(pts[i + 1:])           # the rest unchanged: it was checked
            break
        j = i + 1
        while j + 1 < n and checker.segment_free(pts[i], pts[j + 1], MARGIN):
            j += 1
        out.append(pts[j])
        i = j
    return np.array(out)


def _random_shortcuts(pts: np.ndarray, checker: CollisionChecker,
                      rng: np.random.Generator, tries: int, late: _Deadline) -> np.ndarray:
    for _ in range(tries):
        n = len(pts)
        if n < 3 or late():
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


def _reduce_vertices(pts: np.ndarray, checker: CollisionChecker, late: _Deadline
                     ) -> np.ndarray:
    changed = True
    while changed and len(pts) > 2:
        changed = False
        k = 1
        while k < len(pts) - 1 and not late():
            if checker.segment_free(pts[k - 1], pts[k + 1], MARGIN):
                pts = np.delete(pts, k, axis=0)
                changed = True
            else:
                k += 1
    return pts
