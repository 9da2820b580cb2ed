"""Conversions between ROS messages and the planner core's types, in one place.

Everything the node receives is turned into core types here (``World``, points as
``ndarray``) and everything it sends is built here from core results (``PlanResult``,
``IterationStats``, ``World``). Malformed input raises a domain error of
``pfaco_ros.core.errors`` (``WorldError``, ``InvalidPoseError``, ...) with a message a
user can act on; nothing here logs or touches a node.

The rules (also in docs/ros_interface.md):

* Frames: there is no tf2, so every message must be in the map frame; an empty
  ``frame_id`` is taken to mean the map frame. Any other frame raises
  :class:`FrameMismatchError` naming both frames.
* ``OccupancyGrid`` -> 2D voxel world: a cell is an obstacle when its value is at least
  ``occupied_threshold``; unknown (-1) is free if ``allow_unknown`` else an obstacle;
  values outside -1..100, a data length other than width x height, a non-positive
  resolution, an extent that is not a finite number, a rotated origin and worlds above
  ``max_cells`` (checked before allocating) are refused.
* ``PointCloud2`` -> 3D voxel world: each finite point inside the bounds marks its voxel;
  NaN/inf points and points outside the bounds are dropped and counted.
* A grid or cloud without any obstacle gives an obstacle-free world.
* ``MarkerArray`` -> 3D box world: CUBE and CUBE_LIST markers are boxes, kept by
  ``(ns, id)`` across messages as RViz does; DELETE removes one, DELETEALL removes all;
  rotated cubes are replaced by their axis-aligned bounding box (conservative);
  other marker types are ignored and counted; boxes are clipped to the bounds.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Dict, List, Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from nav_msgs.msg import OccupancyGrid, Path
from nav_msgs.srv import GetPlan
import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from .core.errors import InvalidPoseError, PlanningError, WorldError, WorldTooLargeError
from .core.occupancy import occupancy_to_world
from .core.result import IterationStats, PlanResult
from .core.runner import format_point  # noqa: F401 - statuses and tests use it from here
from .core.scheduler import WorldState
from .core.world import (check_bounds, DEFAULT_MAX_CELLS, grid_shape, load_world_file,
                         too_large, World)

#: A quaternion whose norm differs from 1 by more than this is refused [-].
QUATERNION_TOLERANCE = 1e-2
#: A unit quaternion whose vector part is longer than this is a rotation [-] (2e-9 rad).
ROTATION_TOLERANCE = 1e-9
#: At most this many voxels are drawn as obstacle markers (evenly subsampled above).
MAX_MARKER_VOXELS = 200_000
#: Layout of one ``~/convergence`` message (``std_msgs/Float64MultiArray``).
CONVERGENCE_FIELDS = ('plan_id', 'iteration', 'best_length', 'iteration_best', 'mean_length',
                      'worst_length', 'arrived', 'rho', 'elapsed')

#: Points of a cloud converted at a time.
CLOUD_CHUNK = 1 << 20
_EPS = 1e-9
_FLOAT_TYPES = {PointField.FLOAT32: 'f4', PointField.FLOAT64: 'f8'}


class FrameMismatchError(InvalidPoseError):
    """A message is in a frame other than the map frame (no tf2 to transform it)."""

    code = 'TF_ERROR'


# --------------------------------------------------------------------- frames
def check_frame(frame_id: str, map_frame: str, what: str) -> None:
    """Raise :class:`FrameMismatchError` unless ``frame_id`` is ``map_frame`` (or empty)."""
    if frame_id and frame_id != map_frame:
        raise FrameMismatchError(
            f"{what} is in frame '{frame_id}' but the planner works in the map frame "
            f"'{map_frame}' (no tf2 here: send it in '{map_frame}')")


def _finite(values: Sequence[float], what: str, error=WorldError) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise error(f'{what} has a NaN or infinite value: {arr.tolist()}')
    return arr


def _quaternion(q: Quaternion, what: str, error=InvalidPoseError) -> np.ndarray:
    """Return ``q`` as a unit array (x, y, z, w), or raise ``error``."""
    arr = _finite([q.x, q.y, q.z, q.w], f'{what} orientation', error)
    norm = float(np.linalg.norm(arr))
    if norm < _EPS:
        raise error(f'{what} orientation is a zero quaternion (set w=1 for no rotation)')
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise error(f'{what} orientation is not a unit quaternion (norm {norm:.6g})')
    return arr / norm


# ---------------------------------------------------------------------- poses
def pose_to_point(msg: PoseStamped, *, map_frame: str, ndim: int, what: str) -> np.ndarray:
    """Return the position of ``msg`` [m] as an array of ``ndim`` coordinates.

    A 2D world uses x and y and ignores z. Raises :class:`FrameMismatchError` or
    :class:`InvalidPoseError` for another frame, a NaN/inf coordinate or a zero or
    non-unit quaternion.
    """
    check_pose(msg, map_frame=map_frame, what=what)
    return _position(msg, ndim)


def _position(msg: PoseStamped, ndim: int) -> np.ndarray:
    p = msg.pose.position
    return np.array([p.x, p.y, p.z][:ndim], dtype=float)


def check_pose(msg: PoseStamped, *, map_frame: str, what: str) -> np.ndarray:
    """Validate ``msg`` (frame, finite position, unit quaternion); return its unit quaternion."""
    check_frame(msg.header.frame_id, map_frame, what)
    p = msg.pose.position
    _finite([p.x, p.y, p.z], f'{what} position', InvalidPoseError)
    return _quaternion(msg.pose.orientation, what)


def request_points(goal: PoseStamped, start: Optional[PoseStamped], *, map_frame: str,
                   ndim: int, default_start: Optional[np.ndarray]
                   ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return a request's start and goal [m] and the goal's unit quaternion (x, y, z, w).

    No start pose: the world's default start. Each pose is checked once, here.
    """
    goal_q = check_pose(goal, map_frame=map_frame, what='goal')
    goal_point = _position(goal, ndim)
    if start is not None:
        start_point = pose_to_point(start, map_frame=map_frame, ndim=ndim, what='start')
    elif default_start is None:
        raise InvalidPoseError('no start: publish start_pose first (this world has no '
                               'default start)')
    else:
        start_point = np.asarray(default_start, dtype=float)
    return start_point, goal_point, goal_q


def point_to_pose(point: Sequence[float], frame_id: str, stamp: Time) -> PoseStamped:
    """Return a PoseStamped at ``point`` [m] (2 or 3 coordinates) with no rotation."""
    p = [float(v) for v in point] + [0.0] * (3 - len(point))
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.pose.position = Point(x=p[0], y=p[1], z=p[2])
    return msg


def plan_request(start: Sequence[float], goal: Sequence[float], *, frame_id: str,
                 stamp: Time, tolerance: float = 0.0) -> GetPlan.Request:
    """Return a ``plan_path`` request from ``start`` to ``goal`` [m], both stamped ``stamp``."""
    return GetPlan.Request(start=point_to_pose(start, frame_id, stamp),
                           goal=point_to_pose(goal, frame_id, stamp), tolerance=float(tolerance))


def format_stamp(stamp: Time) -> str:
    """Format a stamp as ``sec.nanosec``, the key plan_client matches diagnostics on."""
    return f'{stamp.sec}.{stamp.nanosec:09d}'


# ---------------------------------------------------------------- world_file
def file_to_world(path: str, *, map_frame: str, **options) -> World:
    """Return the world of the file ``path``, refused unless it is in ``map_frame``.

    ``options`` are those of :func:`pfaco_ros.core.world.load_world_file` (``frame_id`` is
    ``map_frame``). Every failure raises a domain error: the loaders turn each known one
    into a :class:`WorldError`, and anything else (out of memory, a library's own
    exception) becomes one too, so whatever a file holds the node starts and says why.
    """
    try:
        world = load_world_file(path, frame_id=map_frame, **options)
    except PlanningError:
        raise
    except Exception as exc:  # noqa: B902 - see above
        raise WorldError(f'{path}: cannot load world file: {type(exc).__name__}: {exc}') from exc
    check_frame(world.frame_id, map_frame, f'world file {path}')
    return world


# ------------------------------------------------------------- OccupancyGrid
def grid_to_world(msg: OccupancyGrid, *, map_frame: str = 'map', occupied_threshold: int = 65,
                  allow_unknown: bool = True, robot_radius: float = 0.0,
                  max_cells: int = DEFAULT_MAX_CELLS) -> World:
    """Return the 2D world of an ``OccupancyGrid``.

    Cell ``(ix, iy)`` is ``data[iy * width + ix]``; it is an obstacle when its value is
    at least ``occupied_threshold`` (1..100), or unknown (-1) and not ``allow_unknown``.
    Obstacles are then inflated by ``robot_radius`` [m].
    """
    check_frame(msg.header.frame_id, map_frame, 'the map')
    info = msg.info
    width, height = int(info.width), int(info.height)
    # The field is a float32: 0.05 arrives as 0.0500000007. The shortest decimal with
    # the same float32 is the resolution the publisher meant (map_server's YAML says
    # 0.05), so the same map from a file and from the topic has the same cells, and the
    # flight loop's first replan after the switch keeps its warm start (it was a cold
    # replan, 1 of 20 drops on bench/flight.py's depot). A value that is no float32 (a
    # message built in this process) is taken as it is.
    res = float(info.resolution)
    with np.errstate(over='ignore', under='ignore'):
        single = np.float32(res)
    if math.isfinite(res) and float(single) == res:
        res = float(str(single))
    if not math.isfinite(res) or res <= 0.0:
        raise WorldError(f'the map resolution must be positive, got {res}')
    if width == 0 or height == 0:
        raise WorldError(f'the map has zero size ({width} x {height} cells)')
    if width * height > max_cells:
        raise too_large(f'the map has {width} x {height} = {width * height} cells', max_cells)
    data = np.frombuffer(msg.data, dtype=np.int8) if len(msg.data) else np.zeros(0, np.int8)
    if data.size != width * height:
        raise WorldError(f'the map data has {data.size} values but width x height is '
                         f'{width} x {height} = {width * height}')
    origin = info.origin
    pos = _finite([origin.position.x, origin.position.y], 'the map origin')
    q = _quaternion(origin.orientation, 'the map origin', WorldError)
    # Any rotation at all: the test on the vector part, not on w (w = cos(angle / 2)
    # hides angles below ~0.16 degree, 0.28 m at the edge of a 100 m map).
    axis = float(np.linalg.norm(q[:3]))
    if axis > ROTATION_TOLERANCE:
        angle = math.degrees(2.0 * math.atan2(axis, abs(float(q[3]))))
        raise WorldError(f'the map origin is rotated by {angle:.3g} degrees; only maps '
                         'aligned with their frame (identity origin orientation) are '
                         'supported')
    # The rule itself (thresholds, unknown cells, inflation) is shared with map files.
    return occupancy_to_world(data.reshape(height, width), origin=pos, resolution=res,
                              occupied_threshold=occupied_threshold,
                              allow_unknown=allow_unknown, robot_radius=robot_radius,
                              frame_id=map_frame, name='OccupancyGrid', max_cells=max_cells)


# ---------------------------------------------------------------- PointCloud2
def cloud_to_points(msg: PointCloud2) -> np.ndarray:
    """Return the x, y, z of every point of ``msg`` [m], shape (N, 3), NaN rows included.

    Fields x, y and z must be FLOAT32 or FLOAT64 (any offsets, any ``point_step``,
    either byte order); ``point_step``, ``row_step`` and the data length must agree.
    """
    return np.stack([c.astype(np.float64) for c in _cloud_columns(msg)], axis=1)


def _cloud_columns(msg: PointCloud2) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the x, y and z columns of a cloud, each shape (N,): strided views, no copy."""
    names = [f.name for f in msg.fields]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:   # which one is meant is ambiguous: refuse rather than pick one
        raise WorldError(f'the cloud has duplicate fields {", ".join(twice)} '
                         f'(fields: {names}); each field name must appear once')
    by_name = {f.name: f for f in msg.fields}
    missing = [n for n in 'xyz' if n not in by_name]
    if missing:
        raise WorldError(f'the cloud has no field {", ".join(missing)} '
                         f'(fields: {sorted(by_name) or "none"})')
    width, height = int(msg.width), int(msg.height)
    step, row_step = int(msg.point_step), int(msg.row_step)
    order = '>' if msg.is_bigendian else '<'
    formats, offsets = [], []
    for n in 'xyz':
        f = by_name[n]
        if f.datatype not in _FLOAT_TYPES:
            raise WorldError(f"the cloud's field {n} has datatype {f.datatype}; only "
                             f'FLOAT32 ({PointField.FLOAT32}) and FLOAT64 '
                             f'({PointField.FLOAT64}) are supported')
        size = 4 if f.datatype == PointField.FLOAT32 else 8
        if f.offset + size > step:
            raise WorldError(f"the cloud's field {n} (offset {f.offset}, {size} bytes) does "
                             f'not fit in point_step={step}')
        formats.append(order + _FLOAT_TYPES[f.datatype])
        offsets.append(int(f.offset))
    count = width * height
    nbytes = len(msg.data)
    if count == 0:
        if nbytes:
            raise WorldError(f'the cloud declares 0 points but carries {nbytes} bytes')
        empty = np.zeros(0)
        return empty, empty, empty
    if row_step < width * step:
        raise WorldError(f'row_step={row_step} is smaller than width x point_step = '
                         f'{width} x {step}')
    if nbytes != row_step * height:
        raise WorldError(f'the cloud data has {nbytes} bytes but row_step x height is '
                         f'{row_step} x {height} = {row_step * height}')
    buf = np.frombuffer(msg.data, dtype=np.uint8)
    if row_step != width * step:
        buf = np.ascontiguousarray(buf.reshape(height, row_step)[:, :width * step])
    cols = []
    for fmt, off in zip(formats, offsets):
        # A strided view of one field over every point: no per-point work in Python.
        view = np.ndarray((count,), dtype=np.dtype(fmt), buffer=buf, offset=off,
                          strides=(step,))
        cols.append(view)
    return cols[0], cols[1], cols[2]


@dataclass(frozen=True)
class CloudSummary:
    """What became of a cloud's points."""

    points: int
    """Points in the message."""
    used: int
    """Finite points inside the bounds, voxelised."""
    non_finite: int
    """Points with a NaN or infinite coordinate, dropped."""
    outside: int
    """Finite points outside the bounds, dropped."""

    def __str__(self) -> str:
        """Return a one-line account for the log."""
        return (f'{self.points} points: {self.used} used, {self.non_finite} NaN/inf dropped, '
                f'{self.outside} outside the bounds dropped')


def cloud_to_world(msg: PointCloud2, *, map_frame: str = 'map', bounds_min: Sequence[float],
                   bounds_max: Sequence[float], resolution: float, robot_radius: float = 0.0,
                   max_cells: int = DEFAULT_MAX_CELLS) -> Tuple[World, CloudSummary]:
    """Return the 3D voxel world of a cloud of occupied points, and what was dropped.

    The grid spans ``bounds_min``..``bounds_max`` [m] at ``resolution`` [m]; each finite
    point inside the (closed) bounds marks the voxel that contains it. An empty cloud
    gives an obstacle-free world.
    """
    check_frame(msg.header.frame_id, map_frame, 'the obstacle cloud')
    lo, hi, res, shape = _grid_geometry(bounds_min, bounds_max, resolution, max_cells)
    cols = _cloud_columns(msg)
    count = len(cols[0])
    raw = np.zeros(shape, dtype=bool)
    flat_raw = raw.reshape(-1)
    strides = np.cumprod((1,) + shape[:0:-1])[::-1]
    n_finite = used = 0
    # In chunks: the work and the extra memory stay proportional to a chunk, not to the
    # cloud (10^7 points: 3 float64 columns alone would be 240 MB).
    for first in range(0, count, CLOUD_CHUNK):
        chunk = [c[first:first + CLOUD_CHUNK].astype(np.float64) for c in cols]
        finite = np.isfinite(chunk[0]) & np.isfinite(chunk[1]) & np.isfinite(chunk[2])
        inside = finite.copy()
        for c, a, b in zip(chunk, lo, hi):
            inside &= (c >= a - _EPS) & (c <= b + _EPS)
        flat = np.zeros(int(inside.sum()), dtype=np.int64)
        for c, a, n, stride in zip(chunk, lo, shape, strides):
            i = np.floor((c[inside] - a) / res + _EPS).astype(np.int64)
            np.clip(i, 0, n - 1, out=i)
            flat += i * int(stride)
        flat_raw[flat] = True
        n_finite += int(finite.sum())
        used += len(flat)
    summary = CloudSummary(points=count, used=used, non_finite=count - n_finite,
                           outside=n_finite - used)
    world = World.from_voxels(raw, origin=lo, resolution=res, robot_radius=robot_radius,
                              frame_id=map_frame, name='PointCloud2', max_cells=max_cells)
    return world, summary


def _grid_geometry(bounds_min, bounds_max, resolution, max_cells):
    lo, hi, res = check_bounds(bounds_min, bounds_max, resolution,
                               names=('bounds_min', 'bounds_max'), ndim=3)
    try:
        shape = grid_shape(lo, hi, res, max_cells)
    except WorldTooLargeError as exc:
        raise WorldTooLargeError(f'the bounds at resolution {res} m: {exc}') from exc
    return lo, hi, res, shape


# ------------------------------------------------------------------ MarkerArray
@dataclass(frozen=True)
class MarkerObstacles:
    """Box obstacles received as markers, keyed by ``(ns, id)`` like RViz keeps them."""

    boxes: Tuple[Tuple[Tuple[str, int], np.ndarray], ...] = ()
    """Per marker key, its boxes, shape (B, 2, 3) [m]."""

    def apply(self, msg: MarkerArray, *,
              map_frame: str = 'map') -> Tuple['MarkerObstacles', int]:
        """Return the obstacles after ``msg`` and how many markers were ignored.

        Markers are applied in order: ADD/MODIFY of a CUBE or CUBE_LIST sets that key's
        boxes, DELETE removes the key, DELETEALL removes every key. Other types are
        ignored (counted). The message is applied as a whole: any invalid marker raises
        :class:`WorldError` and nothing changes.
        """
        current: Dict[Tuple[str, int], np.ndarray] = dict(self.boxes)
        ignored = 0
        for k, m in enumerate(msg.markers):
            what = f"marker {k} (ns '{m.ns}', id {m.id})"
            if m.action == Marker.DELETEALL:
                current.clear()
                continue
            if m.action == Marker.DELETE:
                current.pop((m.ns, m.id), None)
                continue
            if m.action != Marker.ADD:
                raise WorldError(f'{what} has unknown action {m.action}')
            if m.type not in (Marker.CUBE, Marker.CUBE_LIST):
                ignored += 1
                continue
            check_frame(m.header.frame_id, map_frame, what)
            current[(m.ns, m.id)] = marker_boxes(m, what)
        return MarkerObstacles(tuple(current.items())), ignored

    def all_boxes(self) -> np.ndarray:
        """Return every box, shape (B, 2, 3) [m]."""
        if not self.boxes:
            return np.zeros((0, 2, 3))
        return np.concatenate([b for _, b in self.boxes], axis=0)


def marker_boxes(m: Marker, what: str = 'marker') -> np.ndarray:
    """Return the axis-aligned boxes (B, 2, 3) [m] of a CUBE or CUBE_LIST marker.

    A rotated cube is replaced by its axis-aligned bounding box, which contains it, so
    the planner stays clear of it (conservatively). A zero quaternion means no rotation,
    as in RViz. Zero, negative or non-finite scales raise :class:`WorldError`.
    """
    scale = _finite([m.scale.x, m.scale.y, m.scale.z], f'{what} scale')
    if np.any(scale <= 0.0):
        raise WorldError(f'{what} has a zero or negative scale {scale.tolist()}')
    pos = _finite([m.pose.position.x, m.pose.position.y, m.pose.position.z],
                  f'{what} position')
    o = m.pose.orientation
    q = _finite([o.x, o.y, o.z, o.w], f'{what} orientation')
    norm = float(np.linalg.norm(q))
    rot = np.eye(3) if norm < _EPS else _rotation_matrix(q / norm)
    if m.type == Marker.CUBE:
        centres = np.zeros((1, 3))
    else:
        centres = np.array([[p.x, p.y, p.z] for p in m.points], dtype=float).reshape(-1, 3)
        _finite(centres, f'{what} points')
    centres = centres @ rot.T + pos
    half = np.abs(rot) @ (scale / 2.0)
    return np.stack([centres - half, centres + half], axis=1)


def _rotation_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def markers_to_world(obstacles: MarkerObstacles, *, map_frame: str = 'map',
                     bounds_min: Sequence[float], bounds_max: Sequence[float],
                     resolution: float, robot_radius: float = 0.0,
                     max_cells: int = DEFAULT_MAX_CELLS) -> World:
    """Return the 3D box world of ``obstacles`` inside the given bounds [m].

    Boxes are first clipped to the bounds grown by ``robot_radius`` and one cell
    (:func:`clip_boxes`): the world is the same, and the boxes handed to fcl and drawn
    as markers stay finite and small whatever their size (a cube of 1e19 m once made
    the core drop it, see docs/robustness.md).
    """
    lo, hi, res, _ = _grid_geometry(bounds_min, bounds_max, resolution, max_cells)
    radius = float(robot_radius)
    boxes = clip_boxes(obstacles.all_boxes(), lo - radius - res, hi + radius + res)
    return World.from_boxes(bounds_min=lo, bounds_max=hi, resolution=res,
                            boxes=boxes, robot_radius=robot_radius,
                            frame_id=map_frame, name='MarkerArray', max_cells=max_cells)


def clip_boxes(boxes: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Return the boxes (B, 2, D) [m] intersected with ``lower``..``upper``.

    Boxes that do not reach into the region are dropped. Used with the planning bounds
    grown by the robot radius and a cell, where it changes no cell of the world.
    """
    b = np.asarray(boxes, dtype=float).reshape(-1, 2, len(lower))
    if not np.all(np.isfinite(b)):
        k = int(np.argmax(~np.all(np.isfinite(b), axis=(1, 2))))
        raise WorldError(f'box {k} has a NaN or infinite coordinate')
    keep = np.all(b[:, 1] >= lower, axis=1) & np.all(b[:, 0] <= upper, axis=1)
    b = b[keep]
    return np.stack([np.maximum(b[:, 0], lower), np.minimum(b[:, 1], upper)], axis=1)


# ------------------------------------------------------------------------ Path
def travel_orientations(path: np.ndarray, *, pitch: bool = True) -> np.ndarray:
    """Return one unit quaternion (x, y, z, w) per segment start of ``path`` (N, 2|3) [m].

    Pose ``i`` faces from waypoint ``i`` to ``i + 1``: yaw about z, then (if ``pitch``)
    pitch about the new y so the x axis points along the climb (REP 103: climbing is a
    negative pitch). A zero-length segment keeps the previous orientation. Returns shape
    (N - 1, 4).
    """
    p = np.asarray(path, dtype=float)
    d = np.diff(p, axis=0)
    if p.shape[1] == 2:
        d = np.hstack([d, np.zeros((len(d), 1))])
    length = np.linalg.norm(d, axis=1)
    # Carry the last non-degenerate direction over zero-length segments.
    valid = length > 1e-12
    if len(d) and not valid.any():
        d[:] = [1.0, 0.0, 0.0]
        valid[:] = True
    idx = np.where(valid, np.arange(len(d)), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(valid)) if len(d) else 0
    idx[:first] = first
    d = d[idx]
    yaw = np.arctan2(d[:, 1], d[:, 0])
    theta = -np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])) if pitch else np.zeros(len(d))
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(theta / 2), np.sin(theta / 2)
    # q = q_z(yaw) * q_y(pitch)
    return np.stack([-sy * sp, cy * sp, sy * cp, cy * cp], axis=1)


def path_to_msg(path: np.ndarray, *, frame_id: str, stamp: Time,
                goal_orientation: Optional[Sequence[float]] = None,
                pitch: bool = True) -> Path:
    """Return a ``nav_msgs/Path`` through ``path`` (N, 2|3) [m] (z = 0 for 2D).

    Each pose faces the direction of travel (:func:`travel_orientations`); the last takes
    ``goal_orientation`` (x, y, z, w) if given, else the last segment's.
    """
    p = np.asarray(path, dtype=float)
    msg = Path()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    if p.size == 0:
        return msg
    xyz = np.hstack([p, np.zeros((len(p), 3 - p.shape[1]))])
    quats = np.zeros((len(p), 4))
    quats[:, 3] = 1.0
    if len(p) > 1:
        seg = travel_orientations(p, pitch=pitch)
        quats[:-1] = seg
        quats[-1] = seg[-1]
    if goal_orientation is not None:
        quats[-1] = goal_orientation
    poses = []
    for (x, y, z), (qx, qy, qz, qw) in zip(xyz.tolist(), quats.tolist()):
        pose = PoseStamped()
        pose.header = msg.header
        pose.pose = Pose(position=Point(x=x, y=y, z=z),
                         orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))
        poses.append(pose)
    msg.poses = poses
    return msg


def path_to_points(msg: Path) -> np.ndarray:
    """Return the positions of a ``nav_msgs/Path`` [m], shape (N, 3)."""
    return np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z]
                     for q in msg.poses], dtype=float).reshape(-1, 3)


# ------------------------------------------------------------------ convergence
def convergence_msg(plan_id: int, stats: IterationStats) -> Float64MultiArray:
    """Return one ``~/convergence`` sample: the fields of :data:`CONVERGENCE_FIELDS`.

    Lengths are [m], ``elapsed`` [s]; a length no ant has reached yet is NaN (not inf),
    so plotting tools leave a gap.
    """
    values = [float(plan_id), float(stats.iteration), stats.best_length, stats.iteration_best,
              stats.mean_length, stats.worst_length, float(stats.arrived), stats.rho,
              stats.elapsed]
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=','.join(CONVERGENCE_FIELDS),
                                          size=len(CONVERGENCE_FIELDS),
                                          stride=len(CONVERGENCE_FIELDS))]
    msg.data = [v if math.isfinite(v) else math.nan for v in map(float, values)]
    return msg


def convergence_from_msg(msg: Float64MultiArray) -> Tuple[int, IterationStats]:
    """Return ``(plan_id, stats)`` of a ``~/convergence`` sample (NaN lengths as inf)."""
    v = list(msg.data)
    if len(v) != len(CONVERGENCE_FIELDS):
        raise ValueError(f'a convergence sample has {len(CONVERGENCE_FIELDS)} values, '
                         f'got {len(v)}')
    inf = [x if math.isfinite(x) else math.inf for x in v]
    return int(v[0]), IterationStats(iteration=int(v[1]), best_length=inf[2],
                                     iteration_best=inf[3], mean_length=inf[4],
                                     worst_length=inf[5], arrived=int(v[6]), rho=v[7],
                                     elapsed=v[8])


# ------------------------------------------------------------------ diagnostics
def diagnostic_status(*, level: int, name: str, hardware_id: str, message: str,
                      values: Optional[Dict[str, object]] = None) -> DiagnosticStatus:
    """Return one ``/diagnostics`` status; ``values`` become key-values (``str`` of each)."""
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=str(v))
                                    for k, v in (values or {}).items()])


def plan_status(*, name: str, hardware_id: str, values: Dict[str, object],
                result: Optional[PlanResult] = None,
                error: Optional[PlanningError] = None) -> DiagnosticStatus:
    """Return the ``/diagnostics`` status of one plan.

    OK: the colony completed; WARN: a path was returned but the run stopped early (time
    budget), the goal was moved within tolerance or a newer world blocks the path
    (``blocked_in``), or the plan was cancelled (preempted, shutdown); ERROR: no path
    (``error_code`` holds the reason). ``values`` are extra key-values (plan id, source,
    start, goal, ...).
    """
    kv = dict(values)
    if error is not None:
        level = DiagnosticStatus.WARN if error.code == 'CANCELLED' else DiagnosticStatus.ERROR
        message = f'{error.code}: {error}'
        kv['error_code'] = error.code
    else:
        assert result is not None
        stopped = result.stopped_by
        moved = float(values.get('goal_moved_m', 0.0) or 0.0)
        blocked_in = values.get('blocked_in')
        level = (DiagnosticStatus.WARN if (stopped or moved > 0.0 or blocked_in)
                 else DiagnosticStatus.OK)
        message = f'path of {result.length:.3f} m, {len(result.path)} waypoints'
        if stopped:
            message += f' (stopped early by {stopped}: best path so far)'
        if moved > 0.0:
            message += f' (goal moved {moved:.3f} m to a free cell)'
        if blocked_in:
            message += (f' (free in world {values.get("world")}, blocked in the newest world '
                        f'{blocked_in}: no path there in what was left of the time budget)')
        kv.update(
            error_code='NONE', length_m=f'{result.length:.4f}',
            grid_length_m=f'{result.grid_length:.4f}', waypoints=str(len(result.path)),
            iterations=str(result.iterations),
            best_length_m=(f'{result.history[-1].best_length:.4f}' if result.history
                           else f'{result.cell_length:.4f}'),
            convergence_iteration=str(result.convergence_iteration()),
            planning_time_s=f'{result.planning_time:.4f}',
            first_path_time_s=f'{result.first_path_time:.4f}',
            stopped_by=str(stopped or ''))
    return diagnostic_status(level=level, name=name, hardware_id=hardware_id, message=message,
                             values=kv)


def world_values(state: WorldState, setup_time: float) -> Dict[str, object]:
    """Return the key-values of the status of a world the node has prepared."""
    world = state.world
    return {'source': state.label, 'version': state.version, 'frame_id': world.frame_id,
            'cells': 'x'.join(map(str, world.shape)), 'free_cells': world.free_count,
            'resolution_m': world.resolution, 'robot_radius_m': world.robot_radius,
            'summary': state.summary, 'setup_time_s': f'{setup_time:.4f}'}


def status_values(status: DiagnosticStatus) -> Dict[str, str]:
    """Return the key-values of a status as a dict."""
    return {kv.key: kv.value for kv in status.values}


# ---------------------------------------------------------------------- markers
def _color(r: float, g: float, b: float, a: float) -> ColorRGBA:
    return ColorRGBA(r=r, g=g, b=b, a=a)


def world_markers(world: World, *, stamp: Time) -> List[Marker]:
    """Return markers of the world as the planner sees it (before inflation).

    Namespace ``bounds``: the planning volume as a wireframe. Namespace ``obstacles``:
    one CUBE per box (box worlds) or one CUBE_LIST of obstacle voxels (voxel worlds; at
    most :data:`MAX_MARKER_VOXELS`, evenly subsampled beyond). 2D worlds lie at z = 0.
    """
    frame = world.frame_id
    lo3 = np.append(world.origin, 0.0)[:3] if world.ndim == 2 else world.origin
    hi3 = np.append(world.upper, world.resolution)[:3] if world.ndim == 2 else world.upper
    out = []
    bounds = Marker(ns='bounds', id=0, type=Marker.LINE_LIST, action=Marker.ADD)
    bounds.header.frame_id, bounds.header.stamp = frame, stamp
    bounds.pose.orientation.w = 1.0
    bounds.scale.x = max(world.resolution * 0.05, 0.01)
    bounds.color = _color(0.5, 0.5, 0.5, 0.8)
    corners = np.array([[(lo3, hi3)[i >> k & 1][k] for k in range(3)] for i in range(8)])
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8)
             if bin(a ^ b).count('1') == 1]
    bounds.points = [Point(x=float(c[0]), y=float(c[1]), z=float(c[2]))
                     for a, b in edges for c in (corners[a], corners[b])]
    out.append(bounds)
    grey = _color(0.55, 0.55, 0.6, 0.6)
    if world.boxes is not None:
        for k, (bmin, bmax) in enumerate(world.boxes):
            m = Marker(ns='obstacles', id=k, type=Marker.CUBE, action=Marker.ADD)
            m.header.frame_id, m.header.stamp = frame, stamp
            c, s = (bmin + bmax) / 2.0, np.maximum(bmax - bmin, 1e-3)
            if world.ndim == 2:
                c, s = np.append(c, world.resolution / 2), np.append(s, world.resolution)
            m.pose.position = Point(x=float(c[0]), y=float(c[1]), z=float(c[2]))
            m.pose.orientation.w = 1.0
            m.scale.x, m.scale.y, m.scale.z = (float(v) for v in s)
            m.color = grey
            out.append(m)
    else:
        cells = np.argwhere(world.raw)
        if len(cells) > MAX_MARKER_VOXELS:
            cells = cells[np.linspace(0, len(cells) - 1, MAX_MARKER_VOXELS).astype(np.int64)]
        centres = world.points_of(cells) if len(cells) else np.zeros((0, world.ndim))
        if world.ndim == 2:
            centres = np.hstack([centres, np.full((len(centres), 1), world.resolution / 2)])
        m = Marker(ns='obstacles', id=0, type=Marker.CUBE_LIST, action=Marker.ADD)
        m.header.frame_id, m.header.stamp = frame, stamp
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = float(world.resolution)
        m.color = grey
        m.points = [Point(x=x, y=y, z=z) for x, y, z in centres.tolist()]
        out.append(m)
    return out


def plan_markers(path: np.ndarray, *, frame_id: str, stamp: Time,
                 resolution: float) -> List[Marker]:
    """Return markers of a plan: a LINE_STRIP (ns ``plan``, id 0), start and goal spheres."""
    p = np.asarray(path, dtype=float).reshape(len(path), -1)
    if p.shape[1] == 2:
        p = np.hstack([p, np.zeros((len(p), 1))])
    pts = [Point(x=x, y=y, z=z) for x, y, z in p.tolist()]
    line = Marker(ns='plan', id=0, type=Marker.LINE_STRIP, action=Marker.ADD)
    line.scale.x = max(resolution * 0.15, 0.02)
    line.color = _color(0.9, 0.1, 0.1, 1.0)
    line.points = pts
    out = [line]
    for k, (pt, colour) in enumerate(((pts[0], _color(0.1, 0.8, 0.1, 1.0)),
                                      (pts[-1], _color(0.1, 0.1, 0.1, 1.0))), start=1):
        m = Marker(ns='plan', id=k, type=Marker.SPHERE, action=Marker.ADD)
        m.pose.position = pt
        m.scale.x = m.scale.y = m.scale.z = max(resolution * 0.6, 0.05)
        m.color = colour
        out.append(m)
    for m in out:
        m.header.frame_id, m.header.stamp = frame_id, stamp
        m.pose.orientation.w = 1.0
    return out


def marker_array(world_part: List[Marker], plan_part: List[Marker]) -> MarkerArray:
    """Return one self-contained array: DELETEALL, then the world, then the plan."""
    clear = Marker(action=Marker.DELETEALL)
    if world_part or plan_part:
        clear.header = (world_part or plan_part)[0].header
    return MarkerArray(markers=[clear] + list(world_part) + list(plan_part))
