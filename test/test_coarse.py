"""Coarse to fine (core/coarse.py): blocks, the reach cap, the corridor, the fallback."""

import numpy as np
from pfaco_ros.core import coarse
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.settings import PRESETS, Settings
from pfaco_ros.core.world import World
import pytest
from scipy import ndimage


def _world(raw, res=0.05, radius=0.2):
    return World.from_voxels(raw, origin=[0.0, 0.0], resolution=res, robot_radius=radius)


def test_a_block_is_free_if_any_of_its_cells_is():
    occ = np.ones((6, 4), dtype=bool)
    occ[4, 1] = False                          # one free cell in block (2, 0)
    w = World(occupied=occ, origin=np.zeros(2), upper=np.array([0.3, 0.2]), resolution=0.05)
    cw = coarse.coarse_world(w, 2)
    assert cw.shape == (3, 2) and cw.resolution == pytest.approx(0.1)
    assert cw.occupied.tolist() == [[True, True], [True, True], [False, True]]


def test_blocks_never_exceed_the_inflation_reach():
    w = _world(np.zeros((40, 40), dtype=bool), res=0.05, radius=0.2)      # reach 4 cells
    assert coarse.block_factor(w, 0.25) == 5
    assert coarse.block_factor(w, 1.0) == 5
    assert coarse.block_factor(_world(np.zeros((9, 9), bool), radius=0.0), 1.0) == 1
    assert coarse.block_factor(w, 0.0) == 1
    assert coarse.block_factor(w, 0.25, span=3 * coarse.MIN_ROUTE_BLOCKS) == 3   # short route
    assert all(PRESETS[p].coarse_cell == 0.0 for p in ('paper_pfaco', 'paper_aco', 'aco_goal'))


def test_a_thin_wall_stays_closed_and_a_narrow_door_stays_open():
    raw = np.zeros((120, 80), dtype=bool)
    raw[60, :] = True                        # a 1-cell wall across the map ...
    raw[60, 36:45] = False                   # ... with a door 1 cell wide after inflation
    w = _world(raw)
    cw = coarse.coarse_world(w, coarse.block_factor(w, 0.25))
    assert ndimage.label(~cw.occupied)[1] == 1           # the door joins both halves
    raw[60, 36:45] = True
    cw = coarse.coarse_world(_world(raw), 5)
    assert ndimage.label(~cw.occupied)[1] == 2           # and the wall has no hole


def test_coarse_to_fine_goes_through_the_door_near_the_optimum():
    raw = np.zeros((120, 80), dtype=bool)
    raw[60, :] = True
    raw[60, 36:45] = False
    p = Planner(_world(raw))
    a, b = (1.0, 1.0), (5.0, 3.0)
    opt = p.plan(a, b, planner='astar').grid_length
    r = p.plan(a, b, seed=0, settings=Settings())
    assert r.iterations == Settings().iterations + Settings().refine_iterations
    assert p.checker.path_free(r.grid_path) and r.grid_length <= 1.05 * opt


def test_a_corridor_that_misses_the_ends_falls_back_to_the_full_colony():
    raw = np.zeros((40, 40), dtype=bool)
    w = _world(raw)
    p = Planner(w)
    # No route at all: the start and goal share a block, so the full colony runs.
    r = p.plan((0.51, 0.51), (0.59, 0.59), seed=0)
    assert r.iterations == Settings().iterations and np.allclose(r.path[-1], (0.59, 0.59))
