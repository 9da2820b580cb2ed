"""Route quality on a real map: a crop of Nav2's depot (test/data/nav2/depot_crop.yaml).

Behaviour, not timing: every PFACO path is collision-free and ends exactly at the
requested points, and its length is close to the grid optimum (A* on the same graph)
on pairs around the racks, with the node's robot_radius of a small robot.
"""

import os

import numpy as np
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.settings import PRESETS
from pfaco_ros.core.world import load_world_file
import pytest

CROP = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data', 'nav2',
                    'depot_crop.yaml')
#: Pairs [m] across the rack rows of the crop: each optimum is 7-18 % longer than the
#: straight line (a detour round a rack).
PAIRS = [((21.58, 7.42), (14.07, 2.68)), ((19.52, 6.97), (18.02, 0.78)),
         ((16.27, 6.42), (14.72, 0.68)), ((14.93, 4.17), (20.62, 2.23)),
         ((21.27, 0.57), (16.43, 3.18)), ((22.73, 4.77), (13.53, 1.83))]


@pytest.fixture(scope='module')
def depot():
    return Planner(load_world_file(CROP, robot_radius=0.2))


def test_the_crop_is_the_real_map(depot):
    w = depot.world
    assert w.shape == (200, 150) and w.resolution == pytest.approx(0.05)
    assert 0.05 < w.raw.mean() < 0.4          # racks and walls, not an empty image


def test_pfaco_paths_are_valid_and_near_the_grid_optimum(depot):
    grid_ratio, smooth_ratio = [], []
    for k, (a, b) in enumerate(PAIRS):
        opt = depot.plan(a, b, planner='astar').grid_length
        r = depot.plan(a, b, planner='pfaco', settings=PRESETS['default'], seed=k,
                       smooth=True)
        assert depot.checker.path_free(r.path) and depot.checker.path_free(r.grid_path)
        assert np.allclose(r.path[0], a) and np.allclose(r.path[-1], b)
        assert r.stopped_by is None
        # The warm start's whole-grid pheromone waits for a replan that reads it, also
        # when the tube refinement shortened the path (no whole-grid write per plan).
        assert not r.warm.built
        grid_ratio.append(r.grid_length / opt)
        smooth_ratio.append(r.length / opt)
    assert max(smooth_ratio) <= 1.03, smooth_ratio
    assert np.median(grid_ratio) <= 1.01 and max(grid_ratio) <= 1.05, grid_ratio


SANDBOX = os.path.join(os.path.dirname(CROP), 'tb3_sandbox.yaml')
#: Pairs [m] across Nav2's TurtleBot3 sandbox, round its pillars: many ways round, a few
#: of them within 10 % of the optimum; one colony on the blocks often kept one of those.
SANDBOX_PAIRS = [((2.08, 0.43), (-2.17, -0.17)), ((-1.57, -1.57), (-0.57, 1.62)),
                 ((1.73, -1.12), (-1.47, 1.33)), ((0.62, -2.17), (-1.53, 0.68))]


def test_the_coarse_route_is_the_best_of_independent_colonies():
    """Coarse restarts: the route round the pillars is the short one for nearly every seed."""
    p = Planner(load_world_file(SANDBOX, robot_radius=0.2))
    grid_ratio, smooth_ratio = [], []
    for a, b in SANDBOX_PAIRS:
        opt = p.plan(a, b, planner='astar').grid_length
        for seed in range(4):
            r = p.plan(a, b, settings=PRESETS['default'], seed=seed, smooth=True)
            assert p.checker.path_free(r.path)
            grid_ratio.append(r.grid_length / opt)
            smooth_ratio.append(r.length / opt)
    assert max(smooth_ratio) <= 1.03, smooth_ratio
    assert np.median(grid_ratio) <= 1.01, grid_ratio
    assert sum(x > 1.05 for x in grid_ratio) <= 1, grid_ratio


#: Pairs [m] of tb3_sandbox where every coarse colony of a plan can go round a pillar the
#: long way (grid length 1.08-1.20 x the optimum; seeds 3, 0 and 4 below without
#: coarse_shortest_route): the fine colony and the tube keep the way round they are given.
SANDBOX_TRAPS = [((1.78, 0.68), (-1.82, 0.18)), ((2.08, 0.43), (-2.17, -0.17)),
                 ((-0.47, -1.72), (2.08, 0.43))]


def test_the_blocks_shortest_route_keeps_the_colony_off_the_long_way_round():
    """coarse_shortest_route: the route round the pillars is short for every seed."""
    p = Planner(load_world_file(SANDBOX, robot_radius=0.2))
    without = PRESETS['default'].replace(coarse_shortest_route=False)
    ratio, ratio_without = [], []
    for a, b in SANDBOX_TRAPS:
        opt = p.plan(a, b, planner='astar').grid_length
        for seed in range(5):
            r = p.plan(a, b, settings=PRESETS['default'], seed=seed)
            assert p.checker.path_free(r.grid_path) and p.graph.is_valid_path(r.warm.best_path)
            assert np.allclose(r.path[0], a) and np.allclose(r.path[-1], b)
            ratio.append(r.grid_length / opt)
            ratio_without.append(p.plan(a, b, settings=without, seed=seed).grid_length / opt)
    assert max(ratio_without) > 1.05, ratio_without      # the trap is there ...
    assert max(ratio) <= 1.05, ratio                     # ... and the check avoids it
    assert np.median(ratio) <= 1.01, ratio
    assert not any(PRESETS[n].coarse_shortest_route
                   for n in ('paper_pfaco', 'paper_aco', 'aco_goal'))


GEB079 = os.path.join(os.path.dirname(os.path.dirname(CROP)), 'octomap', 'geb079.bt')
#: Pairs [m] along the OctoMap corridor scan geb079 (0.08 m voxels, unknown space free as
#: in a cloud of its occupied cells), 13-26 m apart. The first crosses the corridor: from
#: the start its near lane looks shorter and ends in a detour round the far end (1.25-1.31
#: x the optimum for three seeds of four when every coarse colony walked from the start).
GEB_PAIRS = [((15.64, -4.76, 0.84), (26.28, 2.76, 1.0)), ((1.4, -3.72, 1.72), (22.84, 0.36, 2.36)),
             ((7.64, 0.28, 0.52), (24.44, -3.48, 1.8)), ((24.04, -0.36, 1.08), (1.4, -2.76, 0.92))]


def test_3d_scan_routes_are_valid_and_near_the_grid_optimum():
    """A real 3D map: the coarse route and the tube refinement (docs/algorithm.md)."""
    p = Planner(load_world_file(GEB079, allow_unknown_3d=True, robot_radius=0.25))
    ratio = []
    for a, b in GEB_PAIRS:
        opt = p.plan(a, b, planner='astar').grid_length
        for seed in range(3):
            r = p.plan(a, b, settings=PRESETS['default'], seed=seed)
            assert p.checker.path_free(r.grid_path)
            assert np.allclose(r.path[0], a) and np.allclose(r.path[-1], b)
            ratio.append(r.grid_length / opt)
    assert max(ratio) <= 1.05, ratio
    assert np.median(ratio) <= 1.005, ratio
    # Departures from the paper, off in its presets (coarse_both_ways acts only with
    # coarse_cell, which is 0 there: test_coarse).
    assert all(PRESETS[n].refine_tube == 0 for n in ('paper_pfaco', 'paper_aco', 'aco_goal'))
