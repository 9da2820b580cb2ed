"""The world model: an n-dimensional (2D or 3D) occupancy grid with its geometry.

The discretisation follows ``docs/world_format.md`` exactly:

* the grid has ``ceil((max - min) / resolution)`` cells per axis and cell ``i``
  has its centre at ``min + (i + 0.5) * resolution``;
* a cell is occupied when its centre lies inside some obstacle box grown by
  ``robot_radius`` on every side (closed intervals); a grown box too thin to
  contain any cell centre along an axis blocks the cells it overlaps on that
  axis instead, so that no grid move can cross it;
* start and goal are snapped to the cell that contains them.

Array axes are the world axes: ``occupied[ix, iy]`` in 2D and
``occupied[ix, iy, iz]`` in 3D.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import math
import os
from typing import Any, Optional, Sequence, Tuple

import numpy as np
from scipy import ndimage

from .errors import (GoalOutsideMapError, InvalidPoseError, StartOutsideMapError,
                     WorldError, WorldTooLargeError)

#: Default upper limit on the number of cells of a world [cells].
DEFAULT_MAX_CELLS = 50_000_000
#: How every WORLD_TOO_LARGE message says the limit can be raised.
MAX_CELLS_HINT = 'raise it with the node parameter max_cells or pfaco_plan --max-cells'

# Tolerance of the closed-interval tests, in cells: a centre that lies on a
# grown box face up to rounding is inside it.
_EPS = 1e-9


def inflation_reach(radius: float, resolution: float) -> int:
    """Return how many cells an obstacle is grown by for ``radius`` [m]: radius / cell, rounded."""
    return int(math.floor(0.5 + radius / resolution + _EPS))


@dataclass(frozen=True, eq=False)
class World:
    """An occupancy grid with the geometry needed to plan and check paths.

    Attributes
    ----------
    occupied : ndarray of bool, shape (nx, ny[, nz])
        True where a cell is blocked after inflation by ``robot_radius``.
    origin : ndarray, shape (ndim,)
        The lower corner of the planning volume (``bounds.min``) [m].
    upper : ndarray, shape (ndim,)
        The upper corner of the planning volume (``bounds.max``) [m].
    resolution : float
        Cell edge length [m].
    robot_radius : float
        Clearance kept from every obstacle [m].
    frame_id : str
        Frame of every coordinate.
    boxes : ndarray, shape (B, 2, ndim) or None
        Axis-aligned obstacle boxes ``[min, max]`` before inflation [m], for
        box worlds; None for voxel worlds.
    raw : ndarray of bool, shape (nx, ny[, nz]) or None
        Obstacle voxels before inflation, for voxel worlds; None for box worlds.
    start, goal : ndarray, shape (ndim,) or None
        Default start and goal positions [m], if the source gave them.
    """

    occupied: np.ndarray
    origin: np.ndarray
    upper: np.ndarray
    resolution: float
    robot_radius: float = 0.0
    frame_id: str = 'map'
    boxes: Optional[np.ndarray] = None
    raw: Optional[np.ndarray] = None
    start: Optional[np.ndarray] = None
    goal: Optional[np.ndarray] = None
    name: str = ''

    # ------------------------------------------------------------------ shape
    @property
    def ndim(self) -> int:
        """Return the number of dimensions (2 or 3)."""
        return self.occupied.ndim

    @property
    def shape(self) -> tuple:
        """Cells per axis."""
        return self.occupied.shape

    @property
    def size(self) -> int:
        """Total number of cells."""
        return int(self.occupied.size)

    @cached_property
    def free_count(self) -> int:
        """Return the number of free cells (computed once)."""
        # cached_property writes the instance __dict__ directly, so it works on a
        # frozen dataclass without a mutable field as a cache.
        return int(self.size - np.count_nonzero(self.occupied))

    def same_geometry(self, other: 'World') -> bool:
        """Return True if ``other`` has the same cells: shape, origin, resolution, frame.

        Cell indices (and so a colony's pheromone, or a path's cells) mean the same
        in both worlds exactly when this holds.
        """
        return (self.shape == other.shape and self.frame_id == other.frame_id
                and self.resolution == other.resolution
                and np.array_equal(self.origin, other.origin)
                and np.array_equal(self.upper, other.upper))

    def same_obstacles(self, other: 'World') -> bool:
        """Return True if ``other`` plans exactly like this world.

        Same geometry, clearance, occupied cells and obstacles (boxes or voxels): a
        map republished unchanged gives such a world.
        """
        if self is other:
            return True
        if not self.same_geometry(other) or self.robot_radius != other.robot_radius:
            return False
        if not np.array_equal(self.occupied, other.occupied):
            return False
        if (self.boxes is None) != (other.boxes is None) or (
                self.raw is None) != (other.raw is None):
            return False
        return ((self.boxes is None or np.array_equal(self.boxes, other.boxes))
                and (self.raw is None or np.array_equal(self.raw, other.raw)))

    # ------------------------------------------------------------ conversions
    def contains(self, point: Sequence[float]) -> bool:
        """Return True if ``point`` [m] lies inside the bounds (closed box)."""
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= self.origin - _EPS) and np.all(p <= self.upper + _EPS))

    def cell_of(self, point: Sequence[float]) -> tuple:
        """Return the index of the cell that contains ``point`` [m].

        A point on the upper bound belongs to the last cell. Raises
        :class:`WorldError` if the point is outside the bounds.
        """
        p = self.check_point(point)
        if not self.contains(p):
            raise WorldError(f'point {p.tolist()} is outside the bounds '
                             f'{self.origin.tolist()}..{self.upper.tolist()}')
        idx = np.floor((p - self.origin) / self.resolution + _EPS).astype(np.int64)
        idx = np.clip(idx, 0, np.asarray(self.shape) - 1)
        return tuple(int(i) for i in idx)

    def point_of(self, cell: Sequence[int]) -> np.ndarray:
        """Return the centre [m] of ``cell``."""
        return self.origin + (np.asarray(cell, dtype=float) + 0.5) * self.resolution

    def points_of(self, cells: np.ndarray) -> np.ndarray:
        """Return the centres [m], shape (N, ndim), of ``cells``, shape (N, ndim)."""
        return self.origin + (np.asarray(cells, dtype=float) + 0.5) * self.resolution

    def is_free(self, cell: Sequence[int]) -> bool:
        """Return True if ``cell`` is inside the grid and not occupied."""
        c = tuple(int(i) for i in cell)
        if len(c) != self.ndim or any(i < 0 or i >= n for i, n in zip(c, self.shape)):
            return False
        return not bool(self.occupied[c])

    def check_point(self, point: Sequence[float], what: str = 'point') -> np.ndarray:
        """Return ``point`` as a float array, or raise :class:`InvalidPoseError`."""
        try:
            p = np.asarray(point, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidPoseError(f'{what} {point!r} is not a list of numbers') from exc
        if p.shape != (self.ndim,):
            raise InvalidPoseError(f'{what} has {p.size} coordinates; this world is '
                                   f'{self.ndim}D')
        if not np.all(np.isfinite(p)):
            raise InvalidPoseError(f'{what} {p.tolist()} has a NaN or infinite coordinate')
        return p

    def endpoint_cell(self, point: Sequence[float], *, is_goal: bool) -> tuple:
        """Snap a start (or goal) to its cell, raising the matching domain error."""
        what = 'goal' if is_goal else 'start'
        p = self.check_point(point, what)
        if not self.contains(p):
            err = GoalOutsideMapError if is_goal else StartOutsideMapError
            raise err(f'{what} {p.tolist()} is outside the map bounds '
                      f'{self.origin.tolist()}..{self.upper.tolist()}')
        return self.cell_of(p)

    # ------------------------------------------------------------ construction
    @classmethod
    def from_boxes(cls, *, bounds_min: Sequence[float], bounds_max: Sequence[float],
                   resolution: float, boxes: Sequence[Any] = (), robot_radius: float = 0.0,
                   frame_id: str = 'map', start: Optional[Sequence[float]] = None,
                   goal: Optional[Sequence[float]] = None, name: str = '',
                   max_cells: int = DEFAULT_MAX_CELLS) -> 'World':
        """Build a world from axis-aligned boxes.

        Parameters
        ----------
        bounds_min, bounds_max : sequence of float, length 2 or 3
            Corners of the planning volume [m].
        resolution : float
            Cell edge length [m].
        boxes : sequence of (min, max) pairs or of ``{'min': ..., 'max': ...}``
            Obstacles [m].
        robot_radius : float
            Clearance [m]; every box is grown by it on every side.
        max_cells : int
            Refuse (before allocating) a world with more cells than this.
        """
        lo, hi, res, radius = _check_geometry(bounds_min, bounds_max, resolution, robot_radius)
        shape = grid_shape(lo, hi, res, max_cells)
        box_arr = _check_boxes(boxes, lo.size)
        occ = np.zeros(shape, dtype=bool)
        top = np.asarray(shape) + 2.0
        for bmin, bmax in box_arr:
            # Clip in floats first: a huge coordinate would overflow the int cast.
            lo_f = np.clip((bmin - radius - lo) / res, -2.0, top)
            hi_f = np.clip((bmax + radius - lo) / res, -2.0, top)
            lo_i = np.ceil(lo_f - 0.5 - _EPS).astype(np.int64)
            hi_i = np.floor(hi_f - 0.5 + _EPS).astype(np.int64)
            # A grown box so thin that no cell centre lies inside it along an axis
            # would be invisible to the centre rule and grid paths would cross it:
            # along such an axis it blocks the cells it overlaps instead.
            thin = hi_i < lo_i
            if thin.any():
                lo_o = np.floor(lo_f).astype(np.int64)
                hi_o = np.ceil(hi_f).astype(np.int64) - 1
                lo_i = np.where(thin, lo_o, lo_i)
                hi_i = np.where(thin, np.maximum(hi_o, lo_o), hi_i)
            lo_i = np.maximum(lo_i, 0)
            hi_i = np.minimum(hi_i, np.asarray(shape) - 1)
            if np.any(hi_i < lo_i):
                continue
            occ[tuple(slice(a, b + 1) for a, b in zip(lo_i, hi_i))] = True
        return cls(occupied=occ, origin=lo, upper=hi, resolution=res, robot_radius=radius,
                   frame_id=frame_id, boxes=box_arr, start=_opt_point(start, lo.size, 'start'),
                   goal=_opt_point(goal, lo.size, 'goal'), name=name)

    @classmethod
    def from_voxels(cls, raw: np.ndarray, *, origin: Sequence[float], resolution: float,
                    robot_radius: float = 0.0, frame_id: str = 'map',
                    start: Optional[Sequence[float]] = None,
                    goal: Optional[Sequence[float]] = None, name: str = '',
                    max_cells: int = DEFAULT_MAX_CELLS) -> 'World':
        """Build a world from obstacle voxels (True = obstacle).

        Each obstacle voxel is a box of edge ``resolution``; inflation follows the
        box rule, so a cell is occupied when its centre is within
        ``resolution / 2 + robot_radius`` (per axis) of an obstacle voxel centre.
        """
        raw = np.asarray(raw)
        if raw.ndim not in (2, 3):
            raise WorldError(f'a voxel world must be 2D or 3D, got {raw.ndim} axes')
        if raw.size == 0:
            raise WorldError('a voxel world must have at least one cell')
        if raw.size > max_cells:
            raise too_large(f'the voxel world has {raw.size} cells {raw.shape}', max_cells)
        raw = raw.astype(bool, copy=False)
        lo, _, res, radius = _check_geometry(origin, np.asarray(origin, float) + 1.0,
                                             resolution, robot_radius)
        if lo.size != raw.ndim:
            raise WorldError(f'origin has {lo.size} coordinates but the grid has '
                             f'{raw.ndim} axes')
        hi = lo + np.asarray(raw.shape, dtype=float) * res
        reach = inflation_reach(radius, res)
        if reach > 0:
            # A window wider than the grid changes nothing more: bound it by the grid, so
            # the work is the grid's, whatever radius / resolution (1e-9 m cells).
            size = [2 * min(reach, n) + 1 for n in raw.shape]
            occ = ndimage.maximum_filter(raw, size=size, mode='constant', cval=False)
        else:
            # No inflation: the occupied cells are the obstacle voxels, one array for
            # both (a world is never changed in place), not a second copy.
            occ = raw
        return cls(occupied=occ, origin=lo, upper=hi, resolution=res, robot_radius=radius,
                   frame_id=frame_id, raw=raw, start=_opt_point(start, lo.size, 'start'),
                   goal=_opt_point(goal, lo.size, 'goal'), name=name)

    def sub_grid(self, occupied: np.ndarray, *, lo: Sequence[int] = (), scale: int = 1,
                 name: str = '') -> 'World':
        """Return an occupancy-only world laid on this one's grid.

        ``occupied`` is a grid of cells ``scale`` times this world's cell edge, whose
        first cell starts at this world's cell ``lo`` (none: its first cell); the
        bounds follow from its shape. The robot radius and frame are this world's
        (the grid is already inflated); no boxes, raw voxels, start or goal.
        """
        res = self.resolution * scale
        shift = np.asarray(lo, dtype=float) if len(lo) else 0.0
        origin = self.origin + shift * self.resolution
        return World(occupied=occupied, origin=origin,
                     upper=origin + np.asarray(occupied.shape, dtype=float) * res,
                     resolution=res, robot_radius=self.robot_radius, frame_id=self.frame_id,
                     name=name)

    def obstacle_boxes(self) -> np.ndarray:
        """Return the obstacles as boxes ``(B, 2, ndim)`` [m] before inflation.

        Box worlds return their boxes; voxel worlds merge runs of obstacle voxels
        along the first axis into one box each.
        """
        if self.boxes is not None:
            return self.boxes
        return _voxel_runs_to_boxes(self.raw, self.origin, self.resolution)


# --------------------------------------------------------------------- files
#: File name endings read as OctoMap files (binary ``.bt``, full ``.ot``).
OCTOMAP_SUFFIXES = ('.bt', '.ot')


def load_world_file(path: str, *, max_cells: int = DEFAULT_MAX_CELLS,
                    robot_radius: float = 0.0, occupied_threshold: int = 65,
                    allow_unknown: bool = True, allow_unknown_3d: bool = False,
                    resolution: Optional[float] = None, frame_id: str = 'map') -> World:
    """Load a world file: this project's YAML, a map_server map or an OctoMap file.

    The format is told by the file (``docs/world_format.md``): ``.bt`` / ``.ot`` are
    OctoMap files; a YAML mapping with an ``image`` key is a map_server map (YAML + image);
    any other YAML is a world file with ``resolution``, ``bounds``, ``boxes``, ...

    Parameters
    ----------
    path : str
        The file.
    max_cells : int
        Refuse (before allocating) a world with more cells than this.
    robot_radius : float
        Clearance [m] for files that carry none (map_server and OctoMap files); a YAML
        world file keeps its own ``robot_radius``.
    occupied_threshold : int
        map_server maps: a cell is an obstacle when its value is at least this (1..100).
    allow_unknown : bool
        map_server maps: plan through unknown cells.
    allow_unknown_3d : bool
        OctoMap files: plan through unknown voxels (default False: never leave the
        scanned space).
    resolution : float, optional
        OctoMap files: the voxel edge [m], rounded down to the tree's resolution times a
        power of two; default the tree's resolution.
    frame_id : str
        Frame of map_server and OctoMap worlds, which name none (a YAML world file has its
        own ``frame_id``, default ``map``).

    Raises
    ------
    WorldError
        If the file cannot be read or parsed, or a key is missing or malformed;
        the message names the file and the problem.
    WorldTooLargeError
        If the world would have more than ``max_cells`` cells.
    """
    from .files import load_yaml

    if str(path).lower().endswith(OCTOMAP_SUFFIXES):
        from .octomap_file import load_octomap
        return load_octomap(path, resolution=resolution, allow_unknown=allow_unknown_3d,
                            robot_radius=robot_radius, frame_id=frame_id,
                            max_cells=max_cells)
    doc = load_yaml(path)
    if isinstance(doc, dict) and 'image' in doc:
        from .map_server import load_map_server
        return load_map_server(path, doc, occupied_threshold=occupied_threshold,
                               allow_unknown=allow_unknown, robot_radius=robot_radius,
                               frame_id=frame_id, max_cells=max_cells)
    try:
        return world_from_dict(doc, name=os.path.basename(path), max_cells=max_cells)
    except WorldTooLargeError as exc:
        raise WorldTooLargeError(f'{path}: {exc}') from exc
    except WorldError as exc:
        raise WorldError(f'{path}: {exc}') from exc


def world_from_dict(doc: Any, *, name: str = '', max_cells: int = DEFAULT_MAX_CELLS) -> World:
    """Build a world from the parsed contents of a world file."""
    if not isinstance(doc, dict):
        raise WorldError('a world file must be a mapping of keys (resolution, bounds, '
                         'robot_radius, boxes, ...) or a map_server map (image, ...)')
    for key in ('resolution', 'bounds'):
        if key not in doc:
            raise WorldError(f"missing key '{key}'")
    bounds = doc['bounds']
    if not isinstance(bounds, dict) or 'min' not in bounds or 'max' not in bounds:
        raise WorldError("'bounds' must be a mapping with keys 'min' and 'max'")
    frame_id = doc.get('frame_id', 'map')
    if not isinstance(frame_id, str) or not frame_id:
        raise WorldError("'frame_id' must be a non-empty string")
    boxes = doc.get('boxes') or []
    if not isinstance(boxes, list):
        raise WorldError("'boxes' must be a list of {min: [...], max: [...]}")
    return World.from_boxes(bounds_min=_vector(bounds['min'], 'bounds.min'),
                            bounds_max=_vector(bounds['max'], 'bounds.max'),
                            resolution=_number(doc['resolution'], 'resolution'),
                            boxes=boxes,
                            robot_radius=_number(doc.get('robot_radius', 0.0), 'robot_radius'),
                            frame_id=frame_id, start=doc.get('start'), goal=doc.get('goal'),
                            name=name, max_cells=max_cells)


# ------------------------------------------------------------------- helpers
def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WorldError(f"'{key}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise WorldError(f"'{key}' must be finite, got {value!r}")
    return float(value)


def _vector(value: Any, key: str) -> np.ndarray:
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise WorldError(f"'{key}' must be a list of 2 or 3 numbers, got {value!r}")
    out = np.array([_number(v, key) for v in value], dtype=float)
    if out.size not in (2, 3):
        raise WorldError(f"'{key}' must have 2 or 3 numbers, got {out.size}")
    return out


def _opt_point(value: Any, ndim: int, key: str) -> Optional[np.ndarray]:
    if value is None:
        return None
    vec = _vector(value, key)
    if vec.size != ndim:
        raise WorldError(f"'{key}' has {vec.size} coordinates; the bounds have {ndim}")
    return vec


def _check_geometry(bounds_min, bounds_max, resolution, robot_radius):
    lo, hi, res = check_bounds(_vector(bounds_min, 'bounds.min'),
                               _vector(bounds_max, 'bounds.max'),
                               _number(resolution, 'resolution'))
    radius = _number(robot_radius, 'robot_radius')
    if radius < 0:
        raise WorldError(f"'robot_radius' must not be negative, got {radius}")
    return lo, hi, res, radius


def check_bounds(bounds_min: Sequence[float], bounds_max: Sequence[float], resolution: float,
                 *, names: Tuple[str, str] = ('bounds.min', 'bounds.max'),
                 ndim: Optional[int] = None) -> Tuple[np.ndarray, np.ndarray, float]:
    """Return the corners and resolution of a grid's volume, or say what is wrong.

    The one rule for every grid volume (world files, clouds, markers, the node's
    ``bounds_min``/``bounds_max``/``resolution`` parameters); with :func:`grid_shape`
    for its cell count.

    Parameters
    ----------
    bounds_min, bounds_max : array_like, shape (ndim,)
        Corners of the volume [m].
    resolution : float
        Cell edge [m].
    names : tuple of str
        How the caller calls the two corners, for the messages.
    ndim : int, optional
        The number of coordinates both corners must have.

    Raises
    ------
    WorldError
        Wrong number of coordinates, a NaN or infinite corner, a corner not below the
        other on every axis, or a resolution that is not a positive number.
    """
    a, b = names
    lo, hi = np.asarray(bounds_min, dtype=float), np.asarray(bounds_max, dtype=float)
    if ndim is not None and (lo.size != ndim or hi.size != ndim):
        raise WorldError(f'{a} and {b} need {ndim} values [x, y, z], got {lo.size} and '
                         f'{hi.size}')
    if lo.size != hi.size:
        raise WorldError(f'{a} has {lo.size} coordinates but {b} has {hi.size}')
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise WorldError(f'{a} and {b} must be finite, got {lo.tolist()} and {hi.tolist()}')
    if np.any(hi <= lo):
        raise WorldError(f'{b} {hi.tolist()} must exceed {a} {lo.tolist()} on every axis')
    res = float(resolution)
    if not math.isfinite(res) or res <= 0:
        raise WorldError(f'resolution must be positive, got {res}')
    return lo, hi, res


def grid_shape(lo: np.ndarray, hi: np.ndarray, res: float,
               max_cells: int = DEFAULT_MAX_CELLS) -> tuple:
    """Return the cells per axis, ``ceil((hi - lo) / res)``, refusing more than ``max_cells``.

    Raises
    ------
    WorldTooLargeError
        Before anything is allocated, if the grid would exceed ``max_cells``.
    """
    with np.errstate(over='ignore', invalid='ignore'):
        spans = [float((np.float64(b) - np.float64(a)) / np.float64(res)) for a, b in zip(lo, hi)]
    if not all(math.isfinite(s) and s < 1e15 for s in spans):
        raise too_large(f'bounds {np.asarray(lo).tolist()}..{np.asarray(hi).tolist()} at '
                        f'resolution {res} give an unbounded number of cells', max_cells)
    shape = tuple(int(max(1, math.ceil(s - _EPS))) for s in spans)
    cells = math.prod(shape)
    if cells > max_cells:
        raise too_large(f'the world would have {cells} cells {shape} (a coarser resolution '
                        'needs fewer)', max_cells)
    return shape


def too_large(what: str, max_cells: int) -> WorldTooLargeError:
    """Return the error of a world of ``what`` cells above ``max_cells``, naming the limit.

    Every loader refuses a large world with this message, so each names the limit and
    how to raise it.
    """
    return WorldTooLargeError(f'{what}, more than the limit max_cells={max_cells} '
                              f'({MAX_CELLS_HINT})')


def _check_boxes(boxes: Sequence[Any], ndim: int) -> np.ndarray:
    if isinstance(boxes, np.ndarray) and boxes.ndim == 3 and boxes.shape[1] == 2:
        # An array of boxes (B, 2, ndim): validated at once.
        arr = boxes.astype(float)
        if arr.shape[2] != ndim:
            raise WorldError(f'boxes must have {ndim} coordinates per corner like the bounds')
        if not np.all(np.isfinite(arr)):
            k = int(np.argmax(~np.all(np.isfinite(arr), axis=(1, 2))))
            raise WorldError(f'boxes[{k}] has a NaN or infinite coordinate')
        bad = np.any(arr[:, 1] < arr[:, 0], axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise WorldError(f'boxes[{k}] has min {arr[k, 0].tolist()} greater than max '
                             f'{arr[k, 1].tolist()} on some axis')
        return arr
    out = np.zeros((len(boxes), 2, ndim), dtype=float)
    for k, box in enumerate(boxes):
        if isinstance(box, dict):
            if 'min' not in box or 'max' not in box:
                raise WorldError(f"boxes[{k}] must have keys 'min' and 'max'")
            bmin, bmax = box['min'], box['max']
        elif isinstance(box, (list, tuple, np.ndarray)) and len(box) == 2:
            bmin, bmax = box
        else:
            raise WorldError(f'boxes[{k}] must be {{min: [...], max: [...]}}, got {box!r}')
        bmin = _vector(bmin, f'boxes[{k}].min')
        bmax = _vector(bmax, f'boxes[{k}].max')
        if bmin.size != ndim or bmax.size != ndim:
            raise WorldError(f'boxes[{k}] must have {ndim} coordinates per corner like the '
                             'bounds')
        if np.any(bmax < bmin):
            raise WorldError(f'boxes[{k}] has min {bmin.tolist()} greater than max '
                             f'{bmax.tolist()} on some axis')
        out[k, 0], out[k, 1] = bmin, bmax
    return out


def _voxel_runs_to_boxes(raw: np.ndarray, origin: np.ndarray, res: float) -> np.ndarray:
    """Cover the True voxels with boxes (B, 2, ndim) [m], exactly.

    Runs along axis 0 are merged first; runs with the same extent on adjacent
    rows of axis 1 (and the same other indices) are then merged into one box.
    """
    ndim = raw.ndim
    moved = np.moveaxis(raw, 0, -1).reshape(-1, raw.shape[0])
    padded = np.zeros((moved.shape[0], moved.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = moved
    diff = np.diff(padded, axis=1)
    rows, starts = np.nonzero(diff == 1)
    _, ends = np.nonzero(diff == -1)
    if rows.size == 0:
        return np.zeros((0, 2, ndim), dtype=float)
    rest = np.array(np.unravel_index(rows, raw.shape[1:])).T.reshape(rows.size, ndim - 1)
    y = rest[:, 0]
    others = rest[:, 1:]
    # Sort by (other axes, run start, run end, y) and cut where a key changes or y jumps.
    keys = [y, ends, starts] + [others[:, k] for k in range(others.shape[1] - 1, -1, -1)]
    order = np.lexsort(keys)
    y, starts, ends, others = y[order], starts[order], ends[order], others[order]
    new = np.ones(y.size, dtype=bool)
    if y.size > 1:
        same = (starts[1:] == starts[:-1]) & (ends[1:] == ends[:-1]) & (y[1:] == y[:-1] + 1)
        if others.shape[1]:
            same &= np.all(others[1:] == others[:-1], axis=1)
        new[1:] = ~same
    first = np.nonzero(new)[0]
    last = np.append(first[1:], y.size) - 1
    lo_idx = np.empty((first.size, ndim), dtype=float)
    hi_idx = np.empty((first.size, ndim), dtype=float)
    lo_idx[:, 0], hi_idx[:, 0] = starts[first], ends[first]
    lo_idx[:, 1], hi_idx[:, 1] = y[first], y[last] + 1
    lo_idx[:, 2:] = others[first]
    hi_idx[:, 2:] = others[first] + 1
    out = np.empty((first.size, 2, ndim), dtype=float)
    out[:, 0] = origin + lo_idx * res
    out[:, 1] = origin + hi_idx * res
    return out
