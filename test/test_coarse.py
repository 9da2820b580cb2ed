"""Coarse to fine (core/coarse.py): blocks, the reach cap, the corridor, the fallback."""

from types import SimpleNamespace

import numpy as np
from pfaco_ros.core import coarse
from pfaco_ros.core.astar import astar
from pfaco_ros.core.graph import GridGraph
from pfaco_ros.core.planner import _take_shortest_route, Planner
from pfaco_ros.core.settings import PRESETS, Settings
from pfaco_ros.core.stopping import StopFlag
from pfaco_ros.core.world import World
import pytest
from scipy import ndimage


def _world(raw, res=0.05, radius=0.2):
    return World.from_voxels(raw, origin=[0.0, 0.0], resolution=res, robot_radius=radius)


def _door_grid():
    """Return 120 x 80 free cells and a 1-cell wall across them with a door (1 cell inflated)."""
    raw = np.zeros((120, 80), dtype=bool)
    raw[60, :] = True                        # a 1-cell wall across the map ...
    raw[60, 36:45] = False                   # ... with a door 1 cell wide after inflation
    return raw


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
    raw = _door_grid()
    w = _world(raw)
    cw = coarse.coarse_world(w, coarse.block_factor(w, 0.25))
    assert ndimage.label(~cw.occupied)[1] == 1           # the door joins both halves
    raw[60, 36:45] = True
    cw = coarse.coarse_world(_world(raw), 5)
    assert ndimage.label(~cw.occupied)[1] == 2           # and the wall has no hole


def test_coarse_to_fine_goes_through_the_door_near_the_optimum():
    raw = _door_grid()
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
    r = p.plan((0.51, 0.51), (0.59, 0.59), settings=Settings(patience=0), seed=0)
    assert r.iterations == Settings().iterations and np.allclose(r.path[-1], (0.59, 0.59))


def test_coarse_to_fine_paths_are_valid_moves_on_random_maps():
    """The refined path, mapped back from the corridor's crop, is a path of the full graph."""
    rng = np.random.default_rng(11)
    fast = Settings(ants=10, iterations=10, refine_iterations=3)
    refined = 0
    for _ in range(4):
        raw = rng.random((300, 200)) < 0.002
        p = Planner(_world(ndimage.binary_dilation(raw, iterations=2)))
        free = np.argwhere(~p.world.occupied & (p.labels == 1))
        for _ in range(3):
            a, b = p.world.points_of(free[rng.integers(len(free), size=2)])
            if np.linalg.norm(b - a) < 6.0:
                continue
            r = p.plan(a, b, seed=0, settings=fast, smooth=True)
            refined += r.iterations == fast.iterations + fast.refine_iterations
            assert p.checker.path_free(r.grid_path) and p.checker.path_free(r.path)
            assert np.allclose(r.path[0], a) and np.allclose(r.path[-1], b)
    assert refined >= 4                  # coarse to fine ran, not only the fallback


def test_a_coarse_to_fine_result_warm_starts_a_run_on_the_same_grid():
    raw = _door_grid()
    p = Planner(_world(raw))
    r = p.plan((1.0, 1.0), (5.0, 3.0), seed=0)
    assert r.iterations == Settings().iterations + Settings().refine_iterations
    # The whole-grid pheromone is built when a replan reads it, not per plan (most
    # plans' warm starts are never read); then it is the corridor's τ in its place.
    assert not r.warm.built
    assert r.warm.pheromone.shape == p.graph.mask.shape and r.warm.built
    assert p.graph.is_valid_path(r.warm.best_path)
    assert r.warm.pheromone.max() > 1.0
    assert np.count_nonzero(r.warm.pheromone != 1.0) < 0.5 * p.graph.mask.size   # a crop
    again = p.plan((1.0, 1.0), (5.0, 3.0), seed=0)
    warm = p.plan((1.0, 1.0), (5.0, 3.0), seed=1, warm=again.warm)
    assert again.warm.built and p.checker.path_free(warm.path)


def test_the_plans_one_watchdog_still_stops_the_refinement_on_cancel():
    """The restarts and the refinement poll one stop flag: a cancel reaches both."""
    raw = _door_grid()
    p = Planner(_world(raw))
    coarse_iterations, cancelled = Settings().iterations, []

    def seen(stats):                       # cancel once the refinement iterates
        if stats.iteration > coarse_iterations + 2:
            cancelled.append(stats.iteration)
    r = p.plan((1.0, 1.0), (5.0, 3.0), seed=0, settings=Settings(), time_budget=30.0,
               cancel=lambda: bool(cancelled), callback=seen)
    assert cancelled and r.stopped_by == 'cancel'
    assert r.iterations < coarse_iterations + Settings().refine_iterations, 'cut short'
    # Uncancelled, the same plan runs both colonies to their end.
    r = p.plan((1.0, 1.0), (5.0, 3.0), seed=0, settings=Settings(), time_budget=30.0,
               cancel=lambda: False)
    assert r.iterations == coarse_iterations + Settings().refine_iterations
    assert r.stopped_by is None


def _slice_tube(route, f, lo, shape, width=0):
    """route_tube as first written (81de5d6): one slice per route block, the reference."""
    tube = np.zeros(shape, dtype=bool)
    top = np.asarray(shape)
    for c in route:
        a = np.clip((c - width) * f - lo, 0, top)
        b = np.clip((c + width + 1) * f - lo, 0, top)
        tube[tuple(slice(i, j) for i, j in zip(a, b))] = True
    return tube


def test_route_tube_marks_the_cells_the_slice_loop_did():
    rng = np.random.default_rng(7)
    for _ in range(200):
        nd = int(rng.integers(1, 4))
        f = int(rng.integers(2, 6))
        blocks = rng.integers(2, 9, size=nd)           # the world in blocks
        route = rng.integers(0, blocks, size=(int(rng.integers(1, 12)), nd))
        lo = rng.integers(0, blocks * f - 1)           # a crop anywhere in the world
        shape = tuple(int(k) for k in rng.integers(1, blocks * f - lo + 1))
        width = int(rng.integers(0, 3))
        got = coarse.route_tube(route, f, lo, shape, width)
        assert got.shape == shape
        assert np.array_equal(got, _slice_tube(route, f, lo, shape, width)), \
            (nd, f, route.tolist(), lo.tolist(), shape, width)


def _pillar_graph():
    """Return a 12 x 12 graph with a pillar (rows 3-8) between its start and goal."""
    occ = np.zeros((12, 12), dtype=bool)
    occ[3:9, 4:6] = True
    g = GridGraph(World(occupied=occ, origin=np.zeros(2), upper=np.array([1.2, 1.2]),
                        resolution=0.1))
    return g, g.flat((6, 1)), g.flat((6, 10))


def test_a_route_longer_than_the_blocks_shortest_gives_way_past_the_slack_leaves_it():
    """coarse_shortest_route: the A* route on the blocks replaces a longer colony route."""
    g, start, goal = _pillar_graph()
    # A long way round: two rows past the pillar's end where one would do.
    cells = [(6, 1)] + [(r, 2) for r in range(7, 10)] + [(10, 3), (10, 4), (10, 5), (10, 6)] \
        + [(r, 7) for r in range(9, 6, -1)] + [(6, 8), (6, 9), (6, 10)]
    long = g.flat_indices(np.array(cells))
    assert g.is_valid_path(long)
    shortest = astar(g, start, goal)[1]
    route = SimpleNamespace(best_path=long, best_length=g.path_length(long), routes=[])
    assert route.best_length > shortest + 0.1
    with StopFlag(lambda: True) as stop:            # cancelled: the colonies' route stays
        _take_shortest_route(g, route, stop)
    assert route.best_path is long and route.routes == []
    with StopFlag() as stop:
        _take_shortest_route(g, route, stop)
    assert route.best_length == pytest.approx(shortest) and g.is_valid_path(route.best_path)
    assert route.best_path[0] == start and route.best_path[-1] == goal
    assert len(route.routes) == 1 and route.routes[0][1] is long
    # 1.21 x the A* route, past ROUTE_SLACK: a route of step 3 no longer (alternatives).
    assert route.routes[0][0] > (1.0 + coarse.ROUTE_SLACK) * route.best_length
    kept = coarse.alternatives(route.best_length, route.best_path, route.routes)
    assert np.isin(route.best_path, kept).all() and not np.isin(long, kept).all()
    best = route.best_path
    with StopFlag() as stop:                        # already the shortest: nothing changes
        _take_shortest_route(g, route, stop)
    assert route.best_path is best and len(route.routes) == 1


def test_a_colony_route_within_the_slack_of_the_blocks_shortest_stays_in_the_corridor():
    """The colonies' route stays a candidate of the corridor within ROUTE_SLACK of A*'s."""
    g, start, goal = _pillar_graph()
    top = g.flat_indices(np.argwhere(np.indices(g.shape)[0] <= 6))   # rows 0-6
    other = astar(g, start, goal, inside=top)[0]   # round the pillar's far (top) end
    route = SimpleNamespace(best_path=other, best_length=g.path_length(other), routes=[])
    with StopFlag() as stop:
        _take_shortest_route(g, route, stop)
    assert len(route.routes) == 1 and route.routes[0][1] is other, 'not the longer way'
    assert route.routes[0][0] <= (1.0 + coarse.ROUTE_SLACK) * route.best_length
    kept = coarse.alternatives(route.best_length, route.best_path, route.routes)
    assert np.isin(other, kept).all() and np.isin(route.best_path, kept).all()
