"""Warm start and anytime output of the core planner (no DDS)."""

import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros.core.astar import astar
from pfaco_ros.core.colony import Colony, WarmStart
from pfaco_ros.core.errors import InvalidPoseError, StartOccupiedError
from pfaco_ros.core.goal_tolerance import resolve_goal, resolve_start, with_leg
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.polyline import drop_collinear, path_length
from pfaco_ros.core.repair import repair_path, repaired_warm, tube_shortest_within
from pfaco_ros.core.settings import PAPER_PFACO, Settings
from pfaco_ros.core.world import World
import pytest

SMALL = Settings(ants=10, iterations=15)


def _world(boxes=()):
    return World.from_boxes(bounds_min=[0.0, 0.0, 0.0], bounds_max=[12.0, 12.0, 3.0],
                            resolution=0.5, robot_radius=0.2,
                            boxes=[([4.0, 0.0, 0.0], [5.0, 9.0, 3.0])] + list(boxes))


START, GOAL = [1.0, 1.0, 1.0], [11.0, 1.0, 1.0]


def test_a_warm_replan_starts_from_the_previous_best_path():
    planner = Planner(_world())
    cold = planner.plan(START, GOAL, settings=SMALL, seed=1)
    warm = planner.plan(START, GOAL, settings=SMALL, seed=2, warm=cold.warm)
    # The previous best path is the first best: never worse from iteration 1 on.
    assert warm.history[0].best_length <= cold.history[-1].best_length + 1e-9
    assert warm.history[-1].best_length <= cold.history[-1].best_length + 1e-9
    assert planner.checker.path_free(warm.path)
    # What the colony starts from: the previous best path and the evaporated pheromone.
    g = planner.graph
    colony = Colony(g, g.flat(planner.snap(START, is_goal=False)),
                    g.flat(planner.snap(GOAL, is_goal=True)), SMALL, seed=2, warm=cold.warm)
    assert np.array_equal(colony.best_path, cold.warm.best_path)
    assert colony.best_length == g.path_length(cold.warm.best_path)
    free = g.mask != 0
    assert_allclose(colony.tau[free], np.clip(cold.warm.pheromone[free] * 0.5, SMALL.tau_min,
                                              SMALL.tau_max))


def test_warm_start_is_off_in_the_paper_presets_and_ignored_there():
    planner = Planner(_world())
    first = planner.plan(START, GOAL, settings=PAPER_PFACO.replace(ants=10, iterations=5),
                         seed=1)
    again = planner.plan(START, GOAL, settings=PAPER_PFACO.replace(ants=10, iterations=5),
                         seed=3, warm=first.warm)
    cold = planner.plan(START, GOAL, settings=PAPER_PFACO.replace(ants=10, iterations=5),
                        seed=3)
    assert not PAPER_PFACO.warm_start
    assert_allclose(again.path, cold.path)
    assert again.convergence == cold.convergence


def test_a_blocked_previous_path_is_dropped_and_the_warm_plan_is_free():
    planner = Planner(_world())
    cold = planner.plan(START, GOAL, settings=SMALL, seed=1)
    # Block the previous route where it passes the wall's end.
    top = cold.grid_path[np.argmax(cold.grid_path[:, 1])]
    blocked = Planner(_world([(top - 0.6, top + 0.6)]))
    assert not blocked.checker.path_free(cold.grid_path)
    warm = blocked.plan(START, GOAL, settings=SMALL, seed=2, warm=cold.warm)
    assert blocked.checker.path_free(warm.path)
    assert_allclose(warm.path[0], START)
    assert_allclose(warm.path[-1], GOAL)


def test_warm_start_from_another_grid_is_ignored():
    planner = Planner(_world())
    cold = planner.plan(START, GOAL, settings=SMALL, seed=1)
    other = Planner(World.from_boxes(bounds_min=[0.0, 0.0, 0.0], bounds_max=[12.0, 12.0, 3.0],
                                     resolution=1.0, robot_radius=0.2))
    with_warm = other.plan(START, GOAL, settings=SMALL, seed=2, warm=cold.warm)
    without = other.plan(START, GOAL, settings=SMALL, seed=2)
    assert_allclose(with_warm.path, without.path)


def test_anytime_hands_over_each_improved_checked_path():
    planner = Planner(_world())
    seen = []
    result = planner.plan(START, GOAL, settings=SMALL, seed=1,
                          improved=lambda path, repaired: seen.append(path))
    assert seen, 'the first path is handed over'
    lengths = [path_length(p) for p in seen]
    assert all(b < a for a, b in zip(lengths, lengths[1:])), 'each one shorter'
    for p in seen:
        assert planner.checker.path_free(p)
        assert_allclose(p[0], START)
        assert_allclose(p[-1], GOAL)
    # The last is the final grid path, its straight runs one segment each.
    assert_allclose(seen[-1], drop_collinear(result.grid_path))
    assert len(seen[-1]) < len(result.grid_path)
    assert path_length(seen[-1]) == pytest.approx(path_length(result.grid_path))


def test_a_replan_from_a_vehicle_in_a_grazed_cell_starts_at_the_nearest_free_centre():
    world = World.from_boxes(bounds_min=[0.0, 0.0], bounds_max=[10.0, 10.0], resolution=1.0,
                             robot_radius=0.6, boxes=[([4.0, 0.0], [5.0, 7.0])])
    planner = Planner(world)
    vehicle = np.array([3.2, 1.5])       # 0.8 m from the box, in a cell whose centre is not
    assert planner.checker.point_free(vehicle) and world.occupied[world.cell_of(vehicle)]
    with pytest.raises(StartOccupiedError):
        planner.plan(vehicle, [8.0, 1.5], settings=SMALL, seed=0)
    start, leg = resolve_start(planner, vehicle, 2.0)
    assert_allclose(start, [2.5, 1.5]) and leg is not None
    assert_allclose(leg, vehicle)
    result = with_leg(planner.plan(start, [8.0, 1.5], settings=SMALL, seed=0), leg)
    assert_allclose(result.path[0], vehicle)
    assert planner.checker.path_free(result.path)
    assert result.length == pytest.approx(path_length(result.path))
    free = np.array([1.5, 1.5])
    assert resolve_start(planner, free, 2.0)[1] is None, 'a free cell: plan from the vehicle'
    with pytest.raises(StartOccupiedError):
        resolve_start(planner, [3.6, 1.5], 2.0)   # the vehicle itself is too close


def test_a_tolerance_that_is_not_a_finite_number_at_least_0_is_refused():
    planner = Planner(_world())
    for bad in (-1.0, float('nan'), float('inf')):
        with pytest.raises(InvalidPoseError, match='tolerance must be a finite number'):
            resolve_goal(planner, START, GOAL, bad)


def test_request_points_take_the_default_start_without_a_start_pose():
    from messages import pose
    from pfaco_ros import conversions as conv
    start, goal, goal_q = conv.request_points(pose(GOAL), None, map_frame='map', ndim=3,
                                              default_start=np.array(START))
    assert_allclose(start, START)
    assert_allclose(goal, GOAL)
    assert_allclose(goal_q, [0.0, 0.0, 0.0, 1.0])
    start, goal, _ = conv.request_points(pose(GOAL), pose([2.0, 2.0, 1.0]), map_frame='map',
                                         ndim=2, default_start=None)
    assert_allclose(start, [2.0, 2.0])
    assert_allclose(goal, GOAL[:2])
    with pytest.raises(InvalidPoseError, match='no start'):
        conv.request_points(pose(GOAL), None, map_frame='map', ndim=3, default_start=None)


def test_a_blocked_warm_replan_hands_over_its_repaired_path_before_any_iteration():
    planner = Planner(_world())
    cold = planner.plan(START, GOAL, settings=SMALL, seed=1)
    top = cold.grid_path[np.argmax(cold.grid_path[:, 1])]
    blocked = Planner(_world([(top - 0.6, top + 0.6)]))
    for repair in (True, False):
        events = []
        result = blocked.plan(START, GOAL, settings=SMALL.replace(warm_repair=repair), seed=2,
                              warm=cold.warm, callback=lambda s: events.append(('iteration',)),
                              improved=lambda p, r: events.append(('path', r, p)))
        paths = [e for e in events if e[0] == 'path']
        assert [e[1] for e in paths] == [repair] + [False] * (len(paths) - 1)
        if repair:                    # the repaired path comes first, before any iteration
            assert events[0][0] == 'path' and blocked.checker.path_free(events[0][2])
            assert_allclose(events[0][2][[0, -1]], [START, GOAL])
        assert blocked.checker.path_free(result.path)


def test_repair_reroutes_only_the_blocked_stretch_and_the_tube_gives_the_shortest_near_it():
    world = World.from_boxes(bounds_min=[0.0, 0.0], bounds_max=[20.0, 11.0], resolution=1.0,
                             boxes=[([9.0, 4.0], [11.0, 7.0])])
    g = Planner(world).graph
    old = g.flat_indices(np.array([[x, 5] for x in range(1, 19)]))   # straight along y = 5
    assert not g.is_valid_path(old)
    start, goal = g.flat([1, 5]), g.flat([18, 5])
    path = repair_path(g, old, start, goal, margin=1.0)
    assert path[0] == start and path[-1] == goal and g.is_valid_path(path)
    assert len(set(path.tolist())) == path.size, 'no node twice'
    assert_allclose(g.cells(path)[-7:], g.cells(old)[-7:]), 'the rest of the path is kept'
    assert np.all(g.cells(path)[:, 1] >= 2) and np.all(g.cells(path)[:, 1] <= 8), 'a window'
    # A vehicle off the path, a valid path: only the way back onto it is new.
    back = repair_path(g, old[11:], g.flat([13, 8]), goal, margin=1.0)
    assert g.is_valid_path(back) and back[0] == g.flat([13, 8])
    assert_allclose(g.cells(back)[-3:], g.cells(old)[-3:])
    assert repair_path(g, old[:-1], start, goal, margin=1.0) is None, 'another goal'
    # A detour far out, then its shortest neighbour: the optimum, which lies near it.
    detour = g.flat_indices(np.array([[1, y] for y in range(5, 10)]
                                     + [[x, 9] for x in range(2, 18)]
                                     + [[18, y] for y in range(9, 4, -1)]))
    assert g.is_valid_path(detour)
    best = tube_shortest_within(g, detour, margin=4.0)
    assert best[0] == start and best[-1] == goal and g.is_valid_path(best)
    assert g.path_length(best) == pytest.approx(astar(g, start, goal)[1])
    assert g.path_length(tube_shortest_within(g, detour, margin=1.0)) < g.path_length(detour)


def test_a_cancelled_plan_returns_its_grid_path_unsmoothed():
    planner = Planner(_world())
    done = []
    result = planner.plan(START, GOAL, settings=SMALL, seed=1, smooth=True,
                          cancel=lambda: bool(done), callback=done.append)
    assert result.stopped_by == 'cancel' and len(result.history) == 1
    assert_allclose(result.path, result.grid_path)
    smoothed = planner.plan(START, GOAL, settings=SMALL.replace(iterations=1), seed=1,
                            smooth=True)
    assert len(smoothed.path) < len(smoothed.grid_path), 'a finished run is smoothed'


def test_a_deferred_warm_start_is_built_once_and_stays_deferred_with_a_new_path():
    calls = []
    warm = WarmStart(None, np.array([1, 2]), make=lambda: calls.append(1) or np.arange(3.0))
    moved = warm.with_path(np.array([3]))           # the tube refinement's shorter path
    assert not warm.built and not moved.built and calls == []
    assert_allclose(moved.pheromone, np.arange(3.0))
    assert warm.built and moved.pheromone is warm.pheromone and calls == [1]
    assert moved.best_path.tolist() == [3] and warm.best_path.tolist() == [1, 2]


def test_a_warm_run_stops_after_warm_patience_iterations_without_a_shorter_path():
    """settings.warm_patience ends a warm-started run, never a cold one; 0 runs them all."""
    planner = Planner(_world())
    many = SMALL.replace(iterations=40, patience=0)    # patience: the cold runs' own stop
    cold = planner.plan(START, GOAL, settings=many.replace(warm_patience=1), seed=1)
    assert len(cold.history) == 40                     # a cold run: every iteration
    for patience in (1, 2, 4):
        warm = planner.plan(START, GOAL, settings=many.replace(warm_patience=patience),
                            seed=2, warm=cold.warm)
        g = planner.graph
        start = repaired_warm(g, cold.warm, g.flat(planner.snap(START, is_goal=False)),
                              g.flat(planner.snap(GOAL, is_goal=True)), many).best_path
        lengths = [g.path_length(start)] + [h.best_length for h in warm.history]
        # It stopped at the first run of `patience` iterations that found nothing shorter.
        idle = 0
        for k in range(1, len(lengths)):
            idle = idle + 1 if lengths[k] >= lengths[k - 1] - 1e-9 else 0
            assert idle < patience or k == len(lengths) - 1
        assert idle == patience and len(warm.history) < 40
        assert warm.stopped_by is None
        assert warm.length <= cold.length + 1e-9
    full = planner.plan(START, GOAL, settings=many.replace(warm_patience=0), seed=2,
                        warm=cold.warm)
    assert len(full.history) == 40
    assert PAPER_PFACO.warm_patience == 0
