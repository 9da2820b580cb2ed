"""Goal tolerance: a blocked or unreachable goal moves to the nearest usable free cell."""

from hypothesis import given, settings, strategies as st
import numpy as np
from pfaco_ros.core.errors import GoalOccupiedError, GoalOutsideMapError, NoPathError
from pfaco_ros.core.goal_tolerance import nearest_free, resolve_goal
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.world import World
import pytest

# 10 x 10 cells of 1 m: a wall x in [4, 5] (cells 4) for y < 8, and a closed pocket
# around cell (8, 1).
WORLD = World.from_boxes(bounds_min=[0.0, 0.0], bounds_max=[10.0, 10.0], resolution=1.0,
                         boxes=[([4.0, 0.0], [4.9, 7.9]),
                                ([7.0, 0.0], [7.9, 2.9]), ([7.0, 2.0], [9.9, 2.9])])
PLANNER = Planner(WORLD)
START = [0.5, 0.5]


def test_free_reachable_goal_unchanged():
    goal, moved = resolve_goal(PLANNER, START, [2.5, 5.5], 3.0)
    assert list(goal) == [2.5, 5.5] and moved == 0.0


def test_goal_in_wall_moves_within_tolerance():
    goal, moved = resolve_goal(PLANNER, START, [4.5, 2.5], 1.0)
    assert list(goal) in ([3.5, 2.5], [5.5, 2.5]) and moved == pytest.approx(1.0)
    with pytest.raises(GoalOccupiedError):
        resolve_goal(PLANNER, START, [4.5, 2.5], 0.0)
    with pytest.raises(GoalOccupiedError, match='within 0.5 m'):
        resolve_goal(PLANNER, START, [4.5, 2.5], 0.5)


def test_unreachable_goal_moves_out_of_the_pocket():
    goal, moved = resolve_goal(PLANNER, START, [8.5, 1.5], 0.0)
    assert list(goal) == [8.5, 1.5] and moved == 0.0
    with pytest.raises(NoPathError):
        PLANNER.plan(START, goal, planner='astar')
    goal, moved = resolve_goal(PLANNER, START, [8.5, 1.5], 2.0)
    assert PLANNER.connected(WORLD.cell_of(START), WORLD.cell_of(goal))
    assert 0.0 < moved <= 2.0


def test_outside_is_refused_whatever_the_tolerance():
    with pytest.raises(GoalOutsideMapError):
        resolve_goal(PLANNER, START, [12.0, 1.0], 5.0)


def _nearest_by_brute_force(planner, start_cell, goal, tolerance):
    """Search every cell within tolerance at once (the reference)."""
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
    ok = ((dist <= tolerance + 1e-9) & ~world.occupied[index]
          & (planner.labels[index] == planner.labels[start_cell]))
    for k in np.flatnonzero(ok)[np.argsort(dist[ok], kind='stable')]:
        if planner.checker.point_free(points[k]):
            return points[k]
    return None


@settings(max_examples=150, deadline=None)
@given(ndim=st.sampled_from([2, 3]), seed=st.integers(0, 2 ** 32 - 1),
       tolerance=st.floats(0.0, 6.0))
def test_growing_search_finds_what_a_full_search_finds(ndim, seed, tolerance):
    rng = np.random.default_rng(seed)
    extent = rng.uniform(2.0, 7.0, ndim)
    boxes = []
    for _ in range(rng.integers(0, 8)):
        lo = rng.uniform(-1.0, extent)
        boxes.append((lo, lo + rng.uniform(0.0, 4.0, ndim)))
    world = World.from_boxes(bounds_min=[0.0] * ndim, bounds_max=extent,
                             resolution=float(rng.choice([0.5, 1.0])), boxes=boxes,
                             robot_radius=float(rng.choice([0.0, 0.2, 0.4])))
    planner = Planner(world)
    free = np.argwhere(~world.occupied)
    if not len(free):
        return
    start_cell = tuple(int(i) for i in free[rng.integers(len(free))])
    goal = rng.uniform(0.0, extent)
    got = nearest_free(planner, start_cell, goal, tolerance)
    want = _nearest_by_brute_force(planner, start_cell, goal, tolerance)
    assert (got is None) == (want is None)
    if got is not None:
        np.testing.assert_allclose(got, want)


def test_huge_tolerance_is_safe():
    # Formerly: reach = tolerance / resolution overflowed int64 (an internal error).
    for tolerance in (1e6, 1e30, 1e300):
        goal, moved = resolve_goal(PLANNER, START, [4.5, 2.5], tolerance)
        assert moved == pytest.approx(1.0)
    big = World.from_boxes(bounds_min=[0.0, 0.0, 0.0], bounds_max=[60.0, 60.0, 30.0],
                           resolution=0.25, boxes=[([20.0, 20.0, 0.0], [40.0, 40.0, 20.0])])
    goal, moved = resolve_goal(Planner(big), [1.0, 1.0, 1.0], [30.0, 30.0, 10.0], 1e30)
    assert moved == pytest.approx(10.0 + 0.125, abs=0.2)
