"""Goal tolerance: a blocked or unreachable goal moves to the nearest usable free cell."""

from pfaco_ros.core.errors import GoalOccupiedError, GoalOutsideMapError, NoPathError
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.world import World
from pfaco_ros.goal_tolerance import resolve_goal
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
