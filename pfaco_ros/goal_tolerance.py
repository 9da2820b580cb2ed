"""Goal tolerance: move a blocked or unreachable goal to the nearest usable free cell.

This is the meaning of ``nav_msgs/srv/GetPlan``'s ``tolerance`` (and of the node's
``goal_tolerance`` parameter): a goal inside an obstacle, too close to one, or in a free
region the start cannot reach is replaced by the nearest cell centre within
``tolerance`` [m] that is free, clear of obstacles by the robot radius (fcl) and
reachable from the start. ROS-free, like the core it builds on.
"""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np

from .core.errors import GoalOccupiedError, NoPathError
from .core.planner import Planner


def resolve_goal(planner: Planner, start: Sequence[float], goal: Sequence[float],
                 tolerance: float) -> Tuple[np.ndarray, float]:
    """Return the goal to plan to and how far it was moved [m].

    The start is checked first (its errors win). A goal outside the map is refused
    whatever the tolerance. Raises the core's domain errors (``GoalOccupiedError``,
    ``NoPathError``, ...) when no usable goal lies within ``tolerance``.
    """
    start_cell = planner.snap(start, is_goal=False)
    goal = planner.world.check_point(goal, 'goal')
    planner.world.endpoint_cell(goal, is_goal=True)
    try:
        goal_cell = planner.snap(goal, is_goal=True)
    except GoalOccupiedError:
        if tolerance <= 0.0:
            raise
        moved = nearest_free(planner, start_cell, goal, tolerance)
        if moved is None:
            raise GoalOccupiedError(f'the goal {goal.tolist()} is inside an obstacle and no '
                                    f'reachable free cell lies within {tolerance} m')
        return moved, float(np.linalg.norm(moved - goal))
    if planner.connected(start_cell, goal_cell) or tolerance <= 0.0:
        return goal, 0.0
    moved = nearest_free(planner, start_cell, goal, tolerance)
    if moved is None:
        raise NoPathError(f'the goal {goal.tolist()} is not reachable from the start and no '
                          f'reachable free cell lies within {tolerance} m')
    return moved, float(np.linalg.norm(moved - goal))


def nearest_free(planner: Planner, start_cell: tuple, goal: np.ndarray,
                 tolerance: float) -> Optional[np.ndarray]:
    """Return the nearest usable cell centre within ``tolerance`` of ``goal``, or None."""
    world = planner.world
    reach = int(np.ceil(tolerance / world.resolution)) + 1
    centre = np.floor((goal - world.origin) / world.resolution).astype(np.int64)
    lo = np.maximum(centre - reach, 0)
    hi = np.minimum(centre + reach + 1, np.asarray(world.shape))
    if np.any(hi <= lo):
        return None
    axes = [np.arange(a, b) for a, b in zip(lo, hi)]
    cells = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, world.ndim)
    points = world.points_of(cells)
    dist = np.linalg.norm(points - goal, axis=1)
    index = tuple(cells.T)
    label = planner.labels[start_cell]
    ok = (dist <= tolerance + 1e-9) & ~world.occupied[index] & (planner.labels[index] == label)
    for k in np.flatnonzero(ok)[np.argsort(dist[ok], kind='stable')]:
        if planner.checker.point_free(points[k]):
            return points[k]
    return None
