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

On voxel worlds a grid test (:class:`GridTest`) first settles the segments that
certainly collide or are certainly free, so fcl checks only the others: same
result, fewer fcl calls (the planner's final check of the path is fcl's).
"""

from __future__ import annotations

import math
from time import perf_counter
from typing import Callable, Optional

import numpy as np

from scipy import ndimage

from ._kernels import settle_segment
from .collision import CollisionChecker
from .polyline import drop_zero_segments
from .world import World

#: Extra clearance of every segment the smoother adds [m]: pieces of accepted segments
#: must pass the exact check too, even where a segment grazes an obstacle's corner.
MARGIN = 1e-3


class GridTest:
    """Segments the grid settles without fcl, on voxel worlds (same answers as fcl).

    * Sure hits: the obstacle voxels grown by m = floor(robot_radius / res) face
      steps (an L1 ball): every point of a cell i, j (, k) cells from an obstacle
      voxel is within sqrt(i² + j² + k²)·res <= m·res <= robot_radius of it.
    * Sure free: the cells more than K - 1 cells (L∞) from every obstacle voxel,
      K = ceil((robot_radius + MARGIN) / res + 1/4) + 1: every point within res/4
      of such a cell is more than robot_radius + MARGIN from every obstacle.

    A segment sampled every res/2 with a sample in a sure-hit cell collides; one
    with every sample in a sure-free cell is free; fcl decides the rest. Worlds of
    boxes (no voxels) get no test.
    """

    def __init__(self, world: World):
        self.world = world
        self.hit: Optional[np.ndarray] = None
        self.free: Optional[np.ndarray] = None
        if world.raw is not None and world.raw.any():
            res = world.resolution
            m = int(np.floor(world.robot_radius / res + 1e-9))
            cross = ndimage.generate_binary_structure(world.ndim, 1)
            self.hit = (ndimage.binary_dilation(world.raw, cross, iterations=m)
                        if m > 0 else world.raw.copy())
            k = int(np.ceil((world.robot_radius + MARGIN) / res + 0.25)) + 1
            cube = ndimage.generate_binary_structure(world.ndim, world.ndim)
            self.free = ~ndimage.binary_dilation(world.raw, cube, iterations=k - 1)
            self._hit_flat, self._free_flat = self.hit.reshape(-1), self.free.reshape(-1)
            self._shape = np.asarray(world.shape, dtype=np.int64)

    def settle(self, a: np.ndarray, b: np.ndarray) -> Optional[bool]:
        """Return False (collides), True (free) or None (ask fcl) for segment ``a``-``b``."""
        if self.hit is None:
            return None
        w = self.world
        state = settle_segment(self._hit_flat, self._free_flat, self._shape, w.origin,
                               float(w.resolution), a, b)
        return None if state == 2 else bool(state)


def _free(checker: CollisionChecker, grid: Optional[GridTest], a, b) -> bool:
    """Test a segment for the smoother: the grid's sure answers first, then fcl."""
    if grid is not None:
        known = grid.settle(np.asarray(a, float), np.asarray(b, float))
        if known is not None:
            return known
    return checker.segment_free(a, b, MARGIN)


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
                       deadline: Optional[float] = None,
                       grid: Optional[GridTest] = None,
                       cancel: Optional[Callable[[], bool]] = None) -> tuple:
    """Return (smoothed path, complete): :func:`smooth_path` with a wall-time deadline.

    ``complete`` is False when the deadline stopped a pass early, or ``cancel``
    returned True (polled as often as the deadline); the path is then the partly
    smoothed one (still collision-free). ``grid`` (a :class:`GridTest` of the
    checker's world) saves fcl calls.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) <= 2:
        return pts.copy(), True
    late = _Deadline(deadline, cancel)
    rng = rng if rng is not None else np.random.default_rng(0)
    pts = _string_pull(pts, checker, grid, late)
    pts = _random_shortcuts(pts, checker, grid, rng, shortcuts, late)
    pts = _reduce_vertices(pts, checker, grid, late)
    return pts, not late.passed


class _Deadline:
    """A wall-time deadline (or a cancel hook) that remembers whether it was ever passed."""

    def __init__(self, deadline: Optional[float],
                 cancel: Optional[Callable[[], bool]] = None):
        self.deadline = deadline
        self.cancel = cancel
        self.passed = False

    def __call__(self) -> bool:
        if self.deadline is not None and not self.passed:
            self.passed = perf_counter() >= self.deadline
        if self.cancel is not None and not self.passed:
            # A preempted plan stops smoothing too: its answer is dropped anyway, and
            # the next plan waits for this thread (issue 12, goal latency).
            self.passed = bool(self.cancel())
        return self.passed


def _string_pull(pts: np.ndarray, checker: CollisionChecker, grid: Optional[GridTest],
                 late: _Deadline) -> np.ndarray:
    out = [pts[0]]
    i = 0
    n = len(pts)
    while i < n - 1:
        if late():
            out.extend(pts[i + 1:])           # the rest unchanged: it was checked
            break
        j = i + 1
        while j + 1 < n and _free(checker, grid, pts[i], pts[j + 1]):
            j += 1
        out.append(pts[j])
        i = j
    return np.array(out)


def _norm(v: np.ndarray) -> float:
    """Return ``np.linalg.norm(v)`` of a 1-D vector, bit for bit, without its overhead."""
    return math.sqrt(v.dot(v))


def _random_shortcuts(pts: np.ndarray, checker: CollisionChecker, grid: Optional[GridTest],
                      rng: np.random.Generator, tries: int, late: _Deadline) -> np.ndarray:
    # The segment lengths are kept between tries (recomputed only when a shortcut is
    # taken): the loop holds the interpreter, and path_length per try was a third of it.
    # seg[i + 1:j].sum() is path_length(pts[i + 1:j + 1]) bit for bit (same norms, same
    # order), so the paths are the same as before.
    seg = _segment_lengths(pts)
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
        old = (_norm(pts[i + 1] - a) + float(seg[i + 1:j].sum()) + _norm(b - pts[j]))
        if _norm(b - a) >= old - 1e-9:
            continue
        if _free(checker, grid, a, b):
            pts = np.vstack([pts[:i + 1], a[None], b[None], pts[j + 1:]])
            seg = _segment_lengths(pts)
    return drop_zero_segments(pts)


def _segment_lengths(pts: np.ndarray) -> np.ndarray:
    """Return the length of every segment of ``pts`` (N, ndim), as path_length sums them."""
    return np.linalg.norm(np.diff(pts, axis=0), axis=1)


def _reduce_vertices(pts: np.ndarray, checker: CollisionChecker, grid: Optional[GridTest],
                     late: _Deadline) -> np.ndarray:
    changed = True
    while changed and len(pts) > 2:
        changed = False
        k = 1
        while k < len(pts) - 1 and not late():
            if _free(checker, grid, pts[k - 1], pts[k + 1]):
                pts = np.delete(pts, k, axis=0)
                changed = True
            else:
                k += 1
    return pts
