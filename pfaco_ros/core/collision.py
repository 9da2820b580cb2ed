"""Collision checking with python-fcl.

The robot is a sphere of ``robot_radius``; swept along a segment it is a
capsule. Obstacles are the world's boxes before inflation (box worlds) or its
obstacle voxels merged into boxes (voxel worlds), held in one fcl broad-phase
manager (a dynamic AABB tree). 2D worlds are embedded in the plane z = 0 with
obstacles extruded through it. Leaving the grid counts as a collision; the grid
is the bounds, except that a partial last layer of cells (when the bounds are
not a multiple of the resolution) reaches up to one cell past ``bounds.max``,
as the discretisation rule makes those cells part of the grid.

No fcl object is freed while the process runs: python-fcl 0.7.0.11 leaks 32 bytes for
each one it frees. A checker moves and resizes one sphere and one capsule for all its
queries, and its boxes and query objects go back to a pool for the next checker.
"""

from __future__ import annotations

import collections
import math
import threading
from typing import Optional, Sequence
import weakref

import fcl
import numpy as np

from .errors import PlanningTimeoutError
from .stopping import past
from .world import World

# A capsule of radius 0 is degenerate in fcl: a point robot is checked as a very
# thin capsule instead [m].
_MIN_RADIUS = 1e-6


class Pool:
    """fcl objects kept for reuse by the checkers built later.

    python-fcl 0.7.0.11 frees a ``CollisionObject`` with ``free()`` instead of
    ``delete``, which leaks its geometry's ``shared_ptr`` control block (32 bytes of
    heap) every time. A node builds a new checker for every map update; with new
    objects per box it would leak 32 bytes per box per update (2.7 MB per update of a
    noisy 1000 x 1000 grid). Instead a checker's objects return here when it is
    garbage, and the next checker resizes and moves them: a pool never holds more
    items than were once in use at the same time.

    Parameters
    ----------
    make : callable
        Returns a new item when the pool has none left.
    """

    def __init__(self, make) -> None:
        self._make = make
        # No lock: give() runs in weakref finalizers, which the garbage collector may
        # start on any thread at any point, also inside a take() of that same thread;
        # a lock held by take() would then deadlock. deque append/pop are atomic.
        self._free: collections.deque = collections.deque()
        self._count_lock = threading.Lock()     # give() never takes it
        self.created = 0

    def take(self, count: int) -> list:
        """Return ``count`` items, reused where possible."""
        taken, made = [], 0
        try:
            pop = self._free.pop
            while len(taken) < count:
                try:
                    taken.append(pop())
                except IndexError:           # pool empty: make the rest
                    taken.append(self._make())
                    made += 1
        except BaseException:                # e.g. KeyboardInterrupt: keep what we had
            self.give(taken)
            raise
        finally:
            with self._count_lock:
                self.created += made
        return taken

    def give(self, items) -> None:
        """Keep ``items`` for later takes (safe inside a take, from a finalizer)."""
        self._free.extend(items)

    @property
    def available(self) -> int:
        """Return how many items wait for reuse."""
        return len(self._free)


def _new_box():
    geometry = fcl.Box(1.0, 1.0, 1.0)
    return geometry, fcl.CollisionObject(geometry, fcl.Transform())


def _new_probe():
    """Return the query objects: (sphere, its object, capsule, its object)."""
    sphere, capsule = fcl.Sphere(1.0), fcl.Capsule(1.0, 1.0)
    return (sphere, fcl.CollisionObject(sphere, fcl.Transform()),
            capsule, fcl.CollisionObject(capsule, fcl.Transform()))


#: The fcl boxes of every checker (``available`` and ``created`` tell the reuse).
BOXES = Pool(_new_box)
#: The query objects of every checker.
PROBES = Pool(_new_probe)


def _release(manager, boxes, probes) -> None:
    manager.clear()                         # the tree forgets the objects first
    BOXES.give(boxes)
    PROBES.give(probes)


class CollisionChecker:
    """Answers whether the robot swept along segments touches any obstacle.

    Its fcl objects return to a pool when the checker is garbage: do not copy a
    checker or keep its private members beyond its own lifetime.
    """

    def __init__(self, world: World):
        self.world = world
        self.radius = checked_radius(world)
        self._bounds = checked_bounds(world)
        # The same bounds as Python floats: _inside runs twice per segment query and
        # holds the interpreter (numpy's comparisons took 5.6 us a point, these 1 us).
        self._box = tuple(zip(*(side.tolist() for side in self._bounds)))
        boxes = world.obstacle_boxes()                       # (B, 2, ndim)
        self.box_count = len(boxes)
        lo, hi = boxes[:, 0], boxes[:, 1]
        if world.ndim == 2:              # extruded through the plane z = 0
            lo = np.column_stack([lo, np.full(len(lo), -1.0)])
            hi = np.column_stack([hi, np.full(len(hi), 1.0)])
        # Sizes and centres for all boxes at once: the Python loop only sets up the fcl
        # objects (a noisy 1000 x 1000 grid has ~84,000 boxes).
        sizes = np.maximum(hi - lo, 1e-9)
        centres = 0.5 * (lo + hi)
        # One sphere and one capsule, moved and resized for every query (python-fcl
        # leaks 32 bytes per object it frees, see Pool: an object per query grew a
        # long-running node by ~30 KB per smoothed plan). The lock keeps a query's
        # resize, move and collide together when several threads (service and topic
        # plans) share the checker.
        self._lock = threading.Lock()
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        pairs = BOXES.take(self.box_count)
        try:
            probes = PROBES.take(1)
        except BaseException:
            BOXES.give(pairs)
            raise
        # From here on the boxes and probes go back to their pools once this checker
        # is garbage, even if the rest of the constructor raises.
        release = weakref.finalize(self, _release, self._manager, pairs, probes)
        release.atexit = False
        self._sphere, self._sphere_obj, self._capsule, self._capsule_obj = probes[0]
        self._sphere.radius = self.radius
        self._sphere.computeLocalAABB()
        for (geometry, obj), size, centre in zip(pairs, sizes.tolist(), centres):
            geometry.side = size
            geometry.computeLocalAABB()
            obj.setTranslation(centre)           # also recomputes the object's AABB
        if pairs:
            self._manager.registerObjects([obj for _, obj in pairs])
        self._manager.setup()
        self._tf = fcl.Transform()
        self._request = fcl.CollisionRequest()

    # --------------------------------------------------------------- queries
    def point_free(self, point: Sequence[float]) -> bool:
        """Return True if the robot centred at ``point`` [m] touches nothing."""
        p = np.asarray(point, dtype=float)
        if not self._inside(p):
            return False
        if not self.box_count:
            return True
        return not self._sphere_collides(_to3(p, 0.0), self.radius)

    def segment_free(self, a: Sequence[float], b: Sequence[float], margin: float = 0.0) -> bool:
        """Return True if the robot swept from ``a`` to ``b`` [m] touches nothing.

        ``margin`` [m] grows the robot's radius for this query (the smoother keeps a
        millimetre, so that any piece of a segment it accepts also passes the exact
        check, whatever fcl's rounding when a segment grazes a corner).
        """
        if not (self._inside(a) and self._inside(b)):
            return False
        if not self.box_count:
            return True
        return not self._capsule_collides(_to3(np.asarray(a, float), 0.0),
                                          _to3(np.asarray(b, float), 0.0),
                                          self.radius + margin)

    def first_collision(self, path: np.ndarray, sure_free=None,
                        deadline: Optional[float] = None) -> Optional[int]:
        """Index of the first colliding segment of ``path`` (N, ndim), or None.

        ``sure_free(a, b)``, optional, is a stricter test than fcl's (True only for
        segments fcl finds free, as ``smoothing.SegmentTest.settle``): fcl checks only
        the segments it does not pass. ``deadline`` (``time.perf_counter`` [s]),
        optional, bounds the check: past it, before the last segment is checked,
        :class:`~pfaco_ros.core.errors.PlanningTimeoutError` is raised (one segment's
        query late at most).
        """
        path = np.asarray(path, dtype=float)
        if len(path) == 1:
            return None if self.point_free(path[0]) else 0
        for i in range(len(path) - 1):
            if past(deadline):
                raise PlanningTimeoutError(f'collision check stopped by its deadline after '
                                           f'{i} of {len(path) - 1} segments')
            if sure_free is not None and sure_free(path[i], path[i + 1]) is True:
                continue
            if not self.segment_free(path[i], path[i + 1]):
                return i
        return None

    def path_free(self, path: np.ndarray, deadline: Optional[float] = None,
                  sure_free=None) -> bool:
        """Return True if every segment of ``path`` (N, ndim) [m] is collision-free.

        ``deadline`` and ``sure_free`` as in :meth:`first_collision` (past the deadline:
        ``PlanningTimeoutError``).
        """
        return len(path) > 0 and self.first_collision(path, sure_free, deadline) is None

    def _inside(self, p) -> bool:
        q = p.tolist() if isinstance(p, np.ndarray) else list(p)
        if len(q) != len(self._box):
            p = np.asarray(p, dtype=float)      # numpy says what a wrong shape means
            lower, upper = self._bounds
            return bool(np.all(p >= lower) and np.all(p <= upper))
        for x, (lo, hi) in zip(q, self._box):
            if not lo <= float(x) <= hi:         # NaN is outside, as with numpy
                return False
        return True

    def _sphere_collides(self, centre: np.ndarray, radius: float) -> bool:
        with self._lock:
            if self._sphere.radius != radius:
                self._sphere.radius = radius
                self._sphere.computeLocalAABB()
            self._sphere_obj.setTranslation(centre)    # a sphere is never rotated
            return self._collides(self._sphere_obj)

    def _capsule_collides(self, a: np.ndarray, b: np.ndarray, radius: float) -> bool:
        """Collide the robot's sphere swept from ``a`` to ``b``: a capsule along it."""
        ax, ay, az = float(a[0]), float(a[1]), float(a[2])
        dx, dy, dz = float(b[0]) - ax, float(b[1]) - ay, float(b[2]) - az
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        centre = np.array([ax + 0.5 * dx, ay + 0.5 * dy, az + 0.5 * dz])
        if length < 1e-12:
            return self._sphere_collides(centre, radius)
        with self._lock:
            self._capsule.radius = radius
            self._capsule.lz = length
            self._capsule.computeLocalAABB()
            self._tf.setQuatRotation(capsule_rotation(dx / length, dy / length, dz / length))
            self._tf.setTranslation(centre)
            self._capsule_obj.setTransform(self._tf)
            return self._collides(self._capsule_obj)

    def _collides(self, obj: fcl.CollisionObject) -> bool:
        data = fcl.CollisionData(request=self._request)
        self._manager.collide(obj, data, fcl.defaultCollisionCallback)
        return bool(data.result.is_collision)


def checked_radius(world: World) -> float:
    """Return the radius [m] of the robot's sphere as the checker collides it."""
    return max(world.robot_radius, _MIN_RADIUS)


def checked_bounds(world: World) -> tuple:
    """Return (lowest, highest) coordinates [m], (ndim,) each, of a point inside the grid.

    The grid's corners with 1 nm of slack (a path's ends sit on ``bounds.max``); a
    segment whose endpoints are outside collides (:meth:`CollisionChecker.segment_free`).
    """
    upper = world.origin + np.asarray(world.shape, float) * world.resolution
    return world.origin - 1e-9, upper + 1e-9


def capsule_rotation(ux: float, uy: float, uz: float) -> np.ndarray:
    """Return the quaternion (w, x, y, z) turning a capsule's axis z onto unit ``u``.

    The rotation is about the axis z × u by the angle acos(u_z): the quaternion
    normalise(1 + u_z, −u_y, u_x, 0).
    """
    w = 1.0 + uz
    if w < 1e-9:                              # u = −z: half a turn about x
        return np.array([0.0, 1.0, 0.0, 0.0])
    n = math.sqrt(w * w + uy * uy + ux * ux)
    return np.array([w / n, -uy / n, ux / n, 0.0])


def _to3(v: np.ndarray, fill: float) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.size == 3:
        return v
    return np.array([v[0], v[1], fill], dtype=float)
