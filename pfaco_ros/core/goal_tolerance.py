"""Goal tolerance: move a blocked or unreachable goal to the nearest usable free cell.

This is the meaning of ``nav_msgs/srv/GetPlan``'s ``tolerance`` (and of the node's
``goal_tolerance`` parameter): a goal inside an obstacle, too close to one, or in a free
region the start cannot reach is replaced by the nearest cell centre within
``tolerance`` [m] that is free, clear of obstacles by the robot radius (fcl) and
reachable from the start. ROS-free, like the core it builds on. Each search takes an
optional ``deadline`` (``time.perf_counter`` [s]): past it, it stops with
``PlanningTimeoutError``, so a plan's budget bounds its endpoints too.
"""

from __future__ import annotations

from dataclasses import replace
import math
from typing import Optional, Sequence, Tuple

import numpy as np

from .errors import GoalOccupiedError, InvalidPoseError, NoPathError, StartOccupiedError
from .planner import Planner
from .polyline import path_length
from .result import PlanResult
from .stopping import stop_if_past


def resolve_goal(planner: Planner, start: Sequence[float], goal: Sequence[float],
                 tolerance: float, *,
                 deadline: Optional[float] = None) -> Tuple[np.ndarray, float]:
    """Return the goal to plan to and how far it was moved [m].

    The tolerance must be a finite number >= 0 (``InvalidPoseError``); then the start is
    checked (its errors win). A goal outside the map is refused whatever the tolerance.
    Raises the core's domain errors (``GoalOccupiedError``, ``NoPathError``, ...) when
    no usable goal lies within ``tolerance``, ``PlanningTimeoutError`` when the search
    for one is still under way at ``deadline`` (``time.perf_counter`` [s], None: none).
    """
    if not math.isfinite(tolerance) or tolerance < 0.0:
        raise InvalidPoseError(f'tolerance must be a finite number >= 0, got {tolerance}')
    start_cell = planner.snap(start, is_goal=False)
    goal = planner.world.check_point(goal, 'goal')
    planner.world.endpoint_cell(goal, is_goal=True)
    try:
        goal_cell = planner.snap(goal, is_goal=True)
    except GoalOccupiedError:
        if tolerance <= 0.0:
            raise
        moved = nearest_free(planner, start_cell, goal, tolerance, deadline=deadline)
        if moved is None:
            raise GoalOccupiedError(f'the goal {goal.tolist()} is inside an obstacle and no '
                                    f'reachable free cell lies within {tolerance} m')
        return moved, float(np.linalg.norm(moved - goal))
    if planner.connected(start_cell, goal_cell) or tolerance <= 0.0:
        return goal, 0.0
    moved = nearest_free(planner, start_cell, goal, tolerance, deadline=deadline)
    if moved is None:
        raise NoPathError(f'the goal {goal.tolist()} is not reachable from the start and no '
                          f'reachable free cell lies within {tolerance} m')
    return moved, float(np.linalg.norm(moved - goal))


def nearest_free(planner: Planner, start_cell: tuple, goal: np.ndarray, tolerance: float, *,
                 deadline: Optional[float] = None) -> Optional[np.ndarray]:
    """Return the nearest usable cell centre within ``tolerance`` of ``goal``, or None.

    The search looks at a window of cells around the goal that doubles until it holds
    the answer or covers ``tolerance``, so its memory and time grow with the distance to
    the answer, not with the tolerance (any tolerance, even 1e300 m, is safe). Ties in
    distance go to the lower cell index, as a search of the whole window would. Past
    ``deadline`` (``time.perf_counter`` [s]), polled before each window and each fcl
    check, it raises ``PlanningTimeoutError``.
    """
    world = planner.world
    res = world.resolution
    shape = np.asarray(world.shape)
    # No cell centre is farther from a goal inside the bounds than the diagonal.
    tolerance = min(float(tolerance), float(np.linalg.norm(world.upper - world.origin)))
    reach = int(np.ceil(tolerance / res)) + 1
    centre = np.floor((goal - world.origin) / res).astype(np.int64)
    label = planner.labels[start_cell]
    checked = -1.0   # every candidate at most this far [m] has been tried already
    radius = 1
    while True:
        radius = min(2 * radius, reach)
        # Every cell whose centre is within (radius - 1) cells of the goal is inside
        # the window centre +- radius: the window is complete up to that distance.
        complete = tolerance if radius >= reach else min(tolerance, (radius - 1) * res)
        lo = np.maximum(centre - radius, 0)
        hi = np.minimum(centre + radius + 1, shape)
        stop_if_past(deadline, 'the search for a free goal within tolerance')
        if np.all(hi > lo):
            found = _nearest_in_window(planner, label, goal, lo, hi, checked, complete,
                                       deadline)
            if found is not None:
                return found
        if radius >= reach:
            return None
        checked = complete


def _nearest_in_window(planner: Planner, label: int, goal: np.ndarray, lo: np.ndarray,
                       hi: np.ndarray, farther_than: float, within: float,
                       deadline: Optional[float]) -> Optional[np.ndarray]:
    """Return the nearest usable cell centre of the window lo..hi in the distance range."""
    world = planner.world
    window = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))
    axes = [world.origin[k] + (np.arange(lo[k], hi[k]) + 0.5) * world.resolution - goal[k]
            for k in range(world.ndim)]
    dist = np.sqrt(sum(np.square(a).reshape([-1 if j == k else 1 for j in range(len(axes))])
                       for k, a in enumerate(axes)))
    ok = ((dist <= within + 1e-9) & (dist > farther_than + 1e-9)
          & ~world.occupied[window] & (planner.labels[window] == label))
    candidates = np.flatnonzero(ok)
    for k in candidates[np.argsort(dist.reshape(-1)[candidates], kind='stable')]:
        stop_if_past(deadline, 'the search for a free goal within tolerance')
        cell = lo + np.array(np.unravel_index(k, dist.shape))
        point = world.point_of(cell)
        if planner.checker.point_free(point):
            return point
    return None


def resolve_start(planner: Planner, start: Sequence[float], reach: float, *,
                  deadline: Optional[float] = None) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """Return where a replan from a flying vehicle starts, and the leg to prepend.

    A vehicle on an any-angle path can be where its cell counts as occupied (the cell's
    centre lies within ``robot_radius`` of an obstacle) although the vehicle itself is
    clear (fcl). Planning from there would fail with ``START_OCCUPIED``; instead the
    nearest free cell centre within ``reach`` [m] that the vehicle reaches on a straight,
    fcl-checked leg becomes the start. Past ``deadline`` (``time.perf_counter`` [s]),
    polled before each candidate's fcl checks, it raises ``PlanningTimeoutError``.

    Returns
    -------
    start : ndarray, shape (ndim,)
        The start to plan from [m].
    leg : ndarray, shape (ndim,) or None
        The vehicle's position, to put before the plan's first point (None: the plan
        starts at the vehicle).

    Raises
    ------
    StartOccupiedError
        The vehicle itself is within ``robot_radius`` of an obstacle, or no such cell.
    """
    start = planner.world.check_point(start, 'start')
    try:
        planner.snap(start, is_goal=False)
        return start, None
    except StartOccupiedError:
        if not planner.checker.point_free(start):
            raise
    world = planner.world
    res = world.resolution
    centre = np.floor((start - world.origin) / res).astype(np.int64)
    radius = int(np.ceil(reach / res)) + 1
    lo = np.maximum(centre - radius, 0)
    hi = np.minimum(centre + radius + 1, np.asarray(world.shape))
    window = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))
    cells = lo + np.argwhere(~world.occupied[window])
    points = world.points_of(cells)
    dist = np.linalg.norm(points - start, axis=1)
    for k in np.argsort(dist, kind='stable'):
        if dist[k] > reach:
            break
        stop_if_past(deadline, 'the search for a free start near the vehicle')
        if (planner.checker.point_free(points[k])
                and planner.checker.segment_free(start, points[k])):
            return points[k], start
    raise StartOccupiedError(f'start {start.tolist()} is in an occupied cell and no free cell '
                             f'centre within {reach} m is reachable on a straight line')


def with_leg(result: PlanResult, leg: np.ndarray) -> PlanResult:
    """Return ``result`` with its paths starting at ``leg`` [m] (see :func:`resolve_start`)."""
    path = np.vstack([leg, result.path])
    grid = np.vstack([leg, result.grid_path])
    return replace(result, path=path, length=path_length(path), grid_path=grid,
                   grid_length=path_length(grid))
