"""The occupancy-grid rule: cell values -1..100 (as in ``nav_msgs/OccupancyGrid``) to a world.

One rule for every 2D occupancy source, the ``map`` topic and map_server map files alike:
a cell is an obstacle when its value is at least ``occupied_threshold`` (1..100), or
unknown (-1) and not ``allow_unknown``; obstacles are then inflated by ``robot_radius``
with the voxel rule of :meth:`World.from_voxels`. Row 0 of the values is the map's bottom
row (lowest y), as in an ``OccupancyGrid``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .errors import WorldError
from .world import DEFAULT_MAX_CELLS, too_large, World

#: Cell value of an unknown cell.
UNKNOWN = -1
#: Default ``occupied_threshold`` (the node's default) [0..100].
DEFAULT_OCCUPIED_THRESHOLD = 65


def occupancy_to_world(values: np.ndarray, *, origin: Sequence[float], resolution: float,
                       occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD,
                       allow_unknown: bool = True, robot_radius: float = 0.0,
                       frame_id: str = 'map', name: str = '',
                       max_cells: int = DEFAULT_MAX_CELLS) -> World:
    """Return the 2D world of an occupancy grid.

    Parameters
    ----------
    values : ndarray of int, shape (height, width)
        Cell values -1 (unknown) or 0..100; ``values[iy, ix]``, row 0 at the lowest y.
    origin : sequence of 2 float
        Lower-left corner of cell (0, 0) [m].
    resolution : float
        Cell edge [m].
    occupied_threshold : int
        A cell is an obstacle when its value is at least this (1..100).
    allow_unknown : bool
        Plan through unknown cells (True) or treat them as obstacles (False).
    robot_radius : float
        Clearance kept from obstacles [m].
    max_cells : int
        Refuse a grid with more cells than this.

    Raises
    ------
    WorldError
        Values outside -1..100, a threshold outside 1..100, an extent that is not finite.
    WorldTooLargeError
        More than ``max_cells`` cells.
    """
    values = np.asarray(values)
    if values.ndim != 2 or values.size == 0:
        raise WorldError(f'an occupancy grid must be a non-empty 2D array, got shape '
                         f'{values.shape}')
    height, width = values.shape
    if values.size > max_cells:
        raise too_large(f'the map has {width} x {height} = {values.size} cells', max_cells)
    if isinstance(occupied_threshold, bool) or not 1 <= occupied_threshold <= 100:
        raise WorldError(f'occupied_threshold must be in 1..100, got {occupied_threshold}')
    bad = (values < UNKNOWN) | (values > 100)
    if bad.any():
        k = int(np.argmax(bad.reshape(-1)))
        raise WorldError(f'the map has {int(bad.sum())} values outside -1..100 '
                         f'(first: {int(values.reshape(-1)[k])} at index {k})')
    pos = np.asarray(origin, dtype=float)
    res = float(resolution)
    with np.errstate(over='ignore', invalid='ignore'):
        upper = pos + np.array([width, height], dtype=float) * res
    if (pos.shape != (2,) or not np.all(np.isfinite(pos)) or not np.isfinite(res) or res <= 0
            or not np.all(np.isfinite(upper)) or np.any(upper <= pos)):
        raise WorldError(f'the map extent is not representable: origin {pos.tolist()} + '
                         f'{width} x {height} cells of {res} m')
    raw = values >= occupied_threshold
    if not allow_unknown:
        raw |= values == UNKNOWN
    return World.from_voxels(raw.T, origin=pos, resolution=res, robot_radius=robot_radius,
                             frame_id=frame_id, name=name, max_cells=max_cells)
