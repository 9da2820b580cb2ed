"""Shortcut smoothing: a grid path becomes an any-angle path.

Every new segment is checked (the robot's sphere swept along it, with fcl or
the grid test below), so the clearance ``robot_radius`` is kept. Three
passes, each only ever shortening the path:

1. string pulling: from each kept vertex, skip ahead while the straight segment
   stays free;
2. random shortcuts (as OMPL's ``shortcutPath``): join two random points on two
   segments when the joining segment is free;
3. vertex reduction: drop any vertex whose neighbours see each other.

With a ``deadline`` each pass stops when it passes and keeps what it has: every
accepted change was checked, so a smoothing cut short is still collision-free.

The segments are tested by a compiled test (:class:`SegmentTest`): on voxel
worlds on the obstacle voxels (conservative: what it accepts fcl accepts), on box
worlds by the exact distance to the boxes (fcl decides what is within 10 µm of
touching). fcl checks the final path where that test does not pass it (the
planner does).
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np

from scipy import ndimage

from ._kernels import (random_shortcuts, SEGMENT_FREE, SEGMENT_UNSURE, segment_verdict,
                       SegmentArrays, SHORTCUTS_ASK, SHORTCUTS_FEW, TEST_BOXES, TEST_VOXELS)
from .collision import checked_bounds, checked_radius, CollisionChecker
from .polyline import drop_zero_segments
from .stopping import past
from .world import World

#: Extra clearance of every segment the smoother adds [m]: pieces of accepted segments
#: must pass the exact check too, even where a segment grazes an obstacle's corner.
MARGIN = 1e-3


class SegmentTest:
    """The smoother's compiled segment test, on the obstacle voxels or on the boxes.

    One protocol for both kinds of world (:meth:`settle`, and :attr:`arrays` for the
    compiled shortcut pass), so the smoother has one code path.

    Voxel worlds: fcl's obstacles are the obstacle voxels (merged into boxes), so a
    segment is free when each of its points is more than robot_radius from every
    voxel's box. :func:`_kernels.clear_segment` traces the segment from point to
    point: at a point of clearance D the ball of radius D - robot_radius is free, D
    being the exact distance to the voxels nearby, or, far from them, a lower bound
    from the chessboard distance transform (a voxel d cells (L∞) from a cell's
    centre is at least (d - √ndim / 2)·res from it). A point within ``MARGIN`` +
    :attr:`TOLERANCE` of touching counts as a collision: a segment it accepts is
    free for fcl too (checked in test_planner), one it refuses may graze fcl-free by
    < 1/16 of a cell. It decides every segment.

    Box worlds (and worlds without obstacles): :func:`_kernels.boxes_verdict`, the
    exact distance from the segment to each box before inflation (2D boxes in 2D)
    against the checker's radius + ``MARGIN``, endpoints outside the grid colliding
    as for fcl. Within :attr:`BOX_TOLERANCE` of touching it is unsure and
    :meth:`settle` returns None: fcl decides those, so the answers are fcl's.
    """

    #: Voxels: clearance beyond ``robot_radius + MARGIN`` below which a segment is
    #: refused rather than traced on [cells]: tracing steps shrink with the clearance.
    TOLERANCE = 1.0 / 16.0
    #: Boxes: distance from touching [m] within which fcl decides. fcl's capsule-box
    #: test agreed with the exact distance on every one of ~250,000 random segments
    #: 1 µm or more from touching (worlds of 10 m to 3 km), and disagreed at 0.3 µm.
    BOX_TOLERANCE = 1e-5

    def __init__(self, world: World):
        self.world = world
        empty = np.empty(0)
        lower, upper = checked_bounds(world)
        if world.raw is not None and world.raw.any():
            res = world.resolution
            cells = ndimage.distance_transform_cdt(~world.raw, metric='chessboard')
            # Obstacle voxels along the last axis, counted (prefix sums): the test
            # skips the rows of its window that hold none.
            counts = np.cumsum(world.raw, axis=-1, dtype=np.int32)
            pad = [(0, 0)] * (world.ndim - 1) + [(1, 0)]
            no_boxes = np.empty((0, world.ndim))
            self.arrays: SegmentArrays = SegmentArrays(
                kind=TEST_VOXELS, radius=world.robot_radius + MARGIN,
                tol=self.TOLERANCE * res, raw=np.ascontiguousarray(world.raw).reshape(-1),
                rows=np.pad(counts, pad).reshape(-1),
                near=((cells - 0.5 * np.sqrt(world.ndim)) * res).reshape(-1),
                shape=np.asarray(world.shape, dtype=np.int64),
                origin=np.asarray(world.origin, float), res=float(res),
                lower=lower, upper=upper, box_lo=no_boxes, box_hi=no_boxes)
        else:
            boxes = world.obstacle_boxes()               # (B, 2, ndim); none if no voxels
            self.arrays = SegmentArrays(
                kind=TEST_BOXES, radius=checked_radius(world) + MARGIN,
                tol=self.BOX_TOLERANCE, raw=np.empty(0, dtype=bool),
                rows=np.empty(0, dtype=np.int32), near=empty,
                shape=np.empty(0, dtype=np.int64), origin=empty, res=float(world.resolution),
                lower=lower, upper=upper,
                box_lo=np.ascontiguousarray(boxes[:, 0], dtype=float),
                box_hi=np.ascontiguousarray(boxes[:, 1], dtype=float))

    def settle(self, a: np.ndarray, b: np.ndarray) -> Optional[bool]:
        """Return whether segment ``a``-``b`` [m] is free, or None (unsure: ask fcl)."""
        verdict = segment_verdict(self.arrays, np.asarray(a, float), np.asarray(b, float))
        return None if verdict == SEGMENT_UNSURE else verdict == SEGMENT_FREE


def _free(checker: CollisionChecker, grid: Optional[SegmentTest], a, b) -> bool:
    """Test a segment for the smoother: with the compiled test where it decides, else fcl."""
    if grid is not None:
        known = grid.settle(a, b)
        if known is not None:
            return known
    return checker.segment_free(a, b, MARGIN)


def smooth_path_within(points: np.ndarray, checker: CollisionChecker, *,
                       rng: Optional[np.random.Generator] = None, shortcuts: int = 1000,
                       deadline: Optional[float] = None,
                       grid: Optional[SegmentTest] = None,
                       cancel: Optional[Callable[[], bool]] = None) -> tuple:
    """Return (a shortened, collision-free version of ``points`` (N, ndim) [m], complete).

    The endpoints never move. ``shortcuts`` random shortcut attempts are made
    (0 disables the random pass). The input must itself be collision-free.
    ``deadline`` (a ``time.perf_counter()`` value) cuts the work short: ``complete``
    is False when the deadline stopped a pass early, or ``cancel`` returned True
    (polled as often as the deadline); the path is then the partly smoothed one (still
    collision-free). ``grid`` (a :class:`SegmentTest` of the checker's world) tests
    the segments, fcl only those it leaves undecided.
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
        if not self.passed:
            self.passed = past(self.deadline)
        if self.cancel is not None and not self.passed:
            # A preempted plan stops smoothing too: its answer is dropped anyway, and
            # the next plan waits for this thread (issue 12, goal latency).
            self.passed = bool(self.cancel())
        return self.passed


def _string_pull(pts: np.ndarray, checker: CollisionChecker, grid: Optional[SegmentTest],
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


def _random_shortcuts(pts: np.ndarray, checker: CollisionChecker, grid: Optional[SegmentTest],
                      rng: np.random.Generator, tries: int, late: _Deadline) -> np.ndarray:
    # All random numbers in one draw (two segments, a point on each): the pass
    # costs its segment tests, not its bookkeeping.
    draws = rng.random((tries, 4))
    if grid is not None:
        return drop_zero_segments(_compiled_shortcuts(pts, checker, grid, draws, late))
    return drop_zero_segments(_python_shortcuts(pts, checker, grid, draws, late))


def _python_shortcuts(pts: np.ndarray, checker: CollisionChecker, grid: Optional[SegmentTest],
                      draws: np.ndarray, late: _Deadline) -> np.ndarray:
    """Run the random shortcut tries, one :func:`_try_shortcut` per row of ``draws``."""
    seg, cum = _arc_lengths(pts)
    for u, v, ti, tj in draws.tolist():
        if len(pts) < 3 or late():
            break
        if (shorter := _try_shortcut(pts, seg, cum, u, v, ti, tj, checker, grid)) is not None:
            pts = shorter
            seg, cum = _arc_lengths(pts)
    return pts


#: Random shortcut tries per compiled call [-]: the deadline and cancel are polled between
#: calls (a try costs at most one segment test, microseconds).
SHORTCUT_CHUNK = 32


def _compiled_shortcuts(pts: np.ndarray, checker: CollisionChecker, grid: SegmentTest,
                        draws: np.ndarray, late: _Deadline) -> np.ndarray:
    """Run the random shortcut tries compiled (:func:`_kernels.random_shortcuts`).

    The same tries and the same path as the Python loop (test_smoothing): a try whose
    length test is within rounding of its limit, or whose segment the compiled test
    leaves to fcl, is handed back and decided here by :func:`_try_shortcut` (with
    ``math.dist`` and fcl). Only the deadline is polled less often: every
    :data:`SHORTCUT_CHUNK` tries.
    """
    pts = np.ascontiguousarray(pts, dtype=float)
    draws = np.ascontiguousarray(draws)
    k = 0
    while k < len(draws) and not late():
        pts, k, why = random_shortcuts(pts, draws, k, min(k + SHORTCUT_CHUNK, len(draws)),
                                       grid.arrays)
        if why == SHORTCUTS_FEW:
            break
        if why == SHORTCUTS_ASK:
            seg, cum = _arc_lengths(pts)
            u, v, ti, tj = draws[k].tolist()
            if (shorter := _try_shortcut(pts, seg, cum, u, v, ti, tj, checker,
                                         grid)) is not None:
                pts = shorter
            k += 1
    return pts


def _try_shortcut(pts: np.ndarray, seg: list, cum: list, u: float, v: float, ti: float,
                  tj: float, checker: CollisionChecker,
                  grid: Optional[SegmentTest]) -> Optional[np.ndarray]:
    """Return ``pts`` with one random shortcut taken, or None (not shorter, or not free).

    ``u``, ``v`` choose two distinct segments uniformly, ``ti``, ``tj`` a point on each;
    ``seg`` and ``cum`` are :func:`_arc_lengths` of ``pts``.
    """
    n = len(pts)
    i, j = int(u * (n - 1)), int(v * (n - 2))   # two distinct segments, uniform
    j += j >= i
    if i > j:
        i, j, ti, tj = j, i, tj, ti
    old = cum[j] - cum[i] - ti * seg[i] + tj * seg[j]
    a = pts[i] + ti * (pts[i + 1] - pts[i])
    b = pts[j] + tj * (pts[j + 1] - pts[j])
    if math.dist(a.tolist(), b.tolist()) >= old - 1e-9:
        return None
    if not _free(checker, grid, a, b):
        return None
    return np.vstack([pts[:i + 1], a[None], b[None], pts[j + 1:]])


def _arc_lengths(pts: np.ndarray) -> tuple:
    """Return the segment lengths [m] of ``pts`` and the arc length [m] at each vertex."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    return seg.tolist(), np.concatenate([[0.0], np.cumsum(seg)]).tolist()


def _reduce_vertices(pts: np.ndarray, checker: CollisionChecker, grid: Optional[SegmentTest],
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
