"""The planner facade: A* optimum, endpoints, domain errors, smoothing, the CLI."""

import json
import os

import numpy as np
from numpy.testing import assert_allclose

from pfaco_ros.core import smoothing
from pfaco_ros.core.astar import astar, tube_cells, tube_shortest
from pfaco_ros.core.errors import (GoalOccupiedError, NoPathError, StartOccupiedError,
                                   StartOutsideMapError)
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.polyline import path_length
from pfaco_ros.core.settings import MAX_ITERATIONS, Settings
from pfaco_ros.core.smoothing import smooth_path_within
from pfaco_ros.core.warmup import warm_up
from pfaco_ros.core.world import World
from pfaco_ros.plan import main as cli_main
import pytest

PAPER_CITY = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                          'config', 'worlds', 'paper_city.yaml')


@pytest.fixture(scope='module')
def city(paper_city):
    return Planner(paper_city)


def test_astar_optimum_on_paper_city(city, paper_city):
    r = city.plan(paper_city.start, paper_city.goal, planner='astar')
    assert abs(r.cell_length - 37.1227) < 1e-4
    assert_allclose(r.path[0], paper_city.start)
    assert_allclose(r.path[-1], paper_city.goal)
    assert city.checker.path_free(r.path)


def test_smoothing_shortens_and_stays_free(city, paper_city):
    r = city.plan(paper_city.start, paper_city.goal, planner='astar', smooth=True, seed=3)
    assert r.length < r.grid_length - 3.0
    assert r.length >= np.linalg.norm(paper_city.goal - paper_city.start)
    assert city.checker.path_free(r.path)
    assert_allclose(r.path[0], paper_city.start)
    assert_allclose(r.path[-1], paper_city.goal)


def test_hand_checkable_2d_astar():
    w = World.from_boxes(bounds_min=[0, 0], bounds_max=[3, 3], resolution=1.0,
                         boxes=[([1.2, 0.0], [1.8, 1.8])])
    r = Planner(w).plan([0.5, 0.5], [2.5, 0.5], planner='astar')
    # (0,0) -> (0,1) -> (1,2) is corner-cut free? (1,1) is blocked, so go round the top:
    # (0,0) (0,1) (0,2) (1,2) (2,2) (2,1) (2,0): no diagonal around the blocked (1,1).
    assert abs(r.cell_length - 6.0) < 1e-9


def test_astar_in_a_tube_is_the_optimum_of_the_tube():
    """A* confined to cells (``inside``): the tube's shortest path, valid, in the tube."""
    rng = np.random.default_rng(4)
    w = World.from_voxels(rng.random((30, 24, 12)) < 0.15, origin=[0.0, 0.0, 0.0],
                          resolution=1.0)
    g = Planner(w).graph
    free = np.argwhere(~w.occupied)
    done = 0
    for a, b in free[rng.integers(len(free), size=(12, 2))]:
        try:
            path, length, _ = astar(g, g.flat(a), g.flat(b))
        except NoPathError:
            continue
        whole = tube_cells(g, path, 40)            # covers the grid: the same optimum
        assert whole.size == w.size
        assert astar(g, g.flat(a), g.flat(b), inside=whole)[1] == pytest.approx(length)
        # A path of detours: its tube's shortest path is valid, never longer, in the tube.
        detour = path if len(path) < 3 else tube_shortest(g, path, width=0)
        assert np.array_equal(detour, path) or g.path_length(detour) <= length + 1e-9
        for width in (1, 2):
            tube = tube_cells(g, path, width)
            near = np.abs(g.cells(tube)[:, None, :] - g.cells(path)[None]).max(axis=2)
            assert (near.min(axis=1) <= width).all()          # cells within width ...
            assert set(path.tolist()) <= set(tube.tolist())   # ... and the path itself
            best = tube_shortest(g, path, width=width)
            assert g.is_valid_path(best) and best[0] == path[0] and best[-1] == path[-1]
            assert set(best.tolist()) <= set(tube.tolist())
            assert g.path_length(best) == pytest.approx(length)   # A*'s path is optimal
        done += 1
    assert done >= 6
    # A detour two cells out in an empty room: a tube 0 wide only cuts its corners, one
    # cell wide it comes one cell closer, two cells wide it holds the straight line.
    room = Planner(World.from_voxels(np.zeros((12, 12), dtype=bool), origin=[0.0, 0.0],
                                     resolution=1.0)).graph
    detour = room.flat_indices(np.array([[0, 0], [0, 1]] + [[x, 2] for x in range(11)]
                                        + [[10, 1], [10, 0]]))
    assert room.is_valid_path(detour) and room.path_length(detour) == pytest.approx(14.0)
    assert room.path_length(tube_shortest(room, detour, width=0)) == pytest.approx(
        10.0 + 2.0 * np.sqrt(2.0))
    assert room.path_length(tube_shortest(room, detour, width=1)) == pytest.approx(
        8.0 + 2.0 * np.sqrt(2.0))
    assert room.path_length(tube_shortest(room, detour, width=2)) == pytest.approx(10.0)


@pytest.mark.parametrize('ndim', [2, 3])
def test_tube_cells_marked_in_the_box_are_the_cells_within_width_of_a_node(ndim, monkeypatch):
    """tube_cells' two ways (marks in the path's box, sorted repeats) give the same cells."""
    from pfaco_ros.core import astar as astar_module
    rng = np.random.default_rng(ndim)
    for _ in range(40):
        shape = tuple(rng.integers(3, 25, size=ndim))
        g = Planner(World.from_voxels(np.zeros(shape, dtype=bool), origin=[0.0] * ndim,
                                      resolution=1.0)).graph
        cells = np.stack([rng.integers(0, n, size=12) for n in shape], axis=1)
        path, width = g.flat_indices(cells), int(rng.integers(0, 5))
        # The reference: every cell within width (per axis) of a node, by brute force.
        every = np.argwhere(np.ones(shape, dtype=bool))
        near = np.abs(every[:, None, :] - cells[None]).max(axis=2).min(axis=1) <= width
        expected = np.sort(g.flat_indices(every[near]))
        for factor in (0, 10 ** 9):                # sorted repeats only, box marks only
            monkeypatch.setattr(astar_module, '_BOX_FACTOR', factor)
            assert np.array_equal(tube_cells(g, path, width), expected)


def test_endpoint_errors(city):
    with pytest.raises(StartOutsideMapError):
        city.plan([50, 0, 1], [5, 17, 3], planner='astar')
    with pytest.raises(StartOccupiedError):
        city.plan([3, 1, 1], [5, 17, 3], planner='astar')          # inside box 1
    with pytest.raises(GoalOccupiedError):
        city.plan([1, -4, 1], [5, 2.2, 1], planner='astar')       # 0.2 m from box 1


def test_unreachable_goal_fails_fast():
    w = World.from_boxes(bounds_min=[0, 0], bounds_max=[10, 6], resolution=0.5,
                         boxes=[([4.0, 0.0], [5.0, 6.0])], robot_radius=0.2)
    p = Planner(w)
    with pytest.raises(NoPathError, match='not reachable'):
        p.plan([1, 3], [8, 3], planner='pfaco', seed=0)


def test_start_equals_goal(city):
    r = city.plan([1, -4, 1], [1, -4, 1], planner='pfaco', seed=0)
    assert r.length == 0.0 and len(r.path) == 2


def test_cli_json(capsys):
    rc = cli_main(['--world', PAPER_CITY, '--planner', 'astar', '--json', '--smooth'])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out['success'] and out['error'] is None
    assert abs(out['cell_length'] - 37.1227) < 1e-4
    assert out['path'][0] == [1.0, -4.0, 1.0] and out['path'][-1] == [5.0, 17.0, 3.0]
    for key in ('planner', 'length', 'grid_length', 'iterations', 'convergence', 'setup_s',
                'time_s'):
        assert key in out


def test_cli_reports_domain_errors(capsys):
    rc = cli_main(['--world', PAPER_CITY, '--planner', 'pfaco', '--start', '3', '1', '1',
                   '--json'])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and not out['success'] and out['error'] == 'START_OCCUPIED'


def test_cli_colony_and_plot(capsys, tmp_path):
    png = tmp_path / 'plan.png'
    rc = cli_main(['--world', PAPER_CITY, '--planner', 'aco', '--ants', '8',
                   '--iterations', '5', '--plot', str(png)])
    assert rc == 0 and png.stat().st_size > 10_000
    assert 'aco: length' in capsys.readouterr().out


def test_cli_moving_ai_map(capsys, benchmarks):
    rc = cli_main(['--map', os.path.join(benchmarks, '2d', 'den201d.map'), '--start', '11',
                   '23', '--goal', '8', '23', '--planner', 'astar', '--json'])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and abs(out['cell_length'] - 3.0) < 1e-9


def test_smoothed_paths_stay_free_where_they_graze_corners(city, paper_city):
    # The soak found smoothed paths whose string-pulled segments grazed a building's
    # corner at exactly robot_radius, so a piece of them failed the exact check. The
    # smoother now keeps a millimetre more, and the planner falls back to the grid path.
    from pfaco_ros.core.errors import PlanningError
    from pfaco_ros.core.settings import Settings
    rng = np.random.default_rng(1)
    planned = 0
    while planned < 40:
        a = np.round(rng.uniform(paper_city.origin, paper_city.upper), 3)
        b = np.round(rng.uniform(paper_city.origin, paper_city.upper), 3)
        try:
            r = city.plan(a, b, settings=Settings(ants=5, iterations=3), seed=planned,
                          smooth=True)
        except PlanningError:
            continue
        planned += 1
        assert city.checker.path_free(r.path), (a, b)
        assert city.checker.path_free(r.path[-2:]) and city.checker.path_free(r.path[:2])


@pytest.mark.parametrize('extreme', [
    # Every gain, bound and exponent at the top of its range at once ...
    dict(tau_max=1e6, tau_min=1e-6, alpha=10.0, beta=10.0, K=1e6, xi_att=1e6, eta_rep=1e6,
         Q=1e9, corridor_pheromone=1e6, tau0=1e6, decay=1e6),
    # ... and a flat field with sharp pheromone contrast (the ants walk almost at random).
    dict(tau_max=1e6, tau_min=1e-6, alpha=10.0, beta=10.0, K=0.0, xi_att=0.0, eta_rep=1e6),
], ids=['all at the top', 'flat field'])
def test_values_at_the_ends_of_their_ranges_keep_the_colony_finite_and_stoppable(
        city, paper_city, extreme):
    """colony.tau_max = 1e308 stalled the ants for good; the ranges now keep them going."""
    settings = Settings(ants=10, iterations=MAX_ITERATIONS, patience=0).replace(**extreme)
    result = city.plan(paper_city.start, paper_city.goal, settings=settings, seed=0,
                       time_budget=0.3, smooth=False)
    assert result.stopped_by == 'timeout' and np.isfinite(result.length)
    assert city.checker.path_free(result.path)


def test_time_budget_covers_smoothing(paper_city, monkeypatch):
    """max_planning_time is a wall limit of the whole plan: smoothing is cut short too."""
    p = Planner(paper_city)
    warm_up()                                     # no kernel loading inside the budget
    endless = Settings(iterations=1_000_000, patience=0)
    r = p.plan(paper_city.start, paper_city.goal, seed=0, smooth=True, time_budget=0.3,
               settings=endless)
    assert r.stopped_by == 'timeout' and p.checker.path_free(r.path)
    assert r.planning_time < 0.3 + 0.25           # generous: the machine is shared
    grid = p.plan(paper_city.start, paper_city.goal, planner='astar').grid_path
    full, complete = smooth_path_within(grid, p.checker)
    assert complete and path_length(full) < path_length(grid)
    # The smoother's deadline rule says the plan's deadline has passed: the A* path
    # (found well within its budget) comes back unsmoothed, reported as cut short.
    monkeypatch.setattr(smoothing, 'past', lambda deadline: deadline is not None)
    r = p.plan(paper_city.start, paper_city.goal, planner='astar', smooth=True,
               time_budget=30.0)
    assert r.stopped_by == 'timeout' and np.array_equal(r.path, r.grid_path)
    r = p.plan(paper_city.start, paper_city.goal, planner='astar', smooth=True)
    assert r.stopped_by is None and r.length < r.grid_length     # no budget, no deadline


def _posts_and_wall(ndim: int) -> World:
    """Return a voxel world of random posts and a wall (2D at 0.1 m or 3D at 0.2 m)."""
    rng = np.random.default_rng(5)
    shape = (60, 50) if ndim == 2 else (30, 25, 12)
    raw = np.zeros(shape, dtype=bool)
    raw[tuple(rng.integers(0, n, 12 * ndim) for n in shape)] = True
    raw[shape[0] // 2, 5:shape[1] - 5] = True
    res = 0.1 if ndim == 2 else 0.2
    return World.from_voxels(raw, origin=[0.0] * ndim, resolution=res,
                             robot_radius=1.5 * res + 0.1)


@pytest.mark.parametrize('ndim', [2, 3])
def test_the_smoothers_grid_test_accepts_only_what_fcl_accepts(ndim):
    """The grid test (used instead of fcl) accepts no colliding segment, refuses few free."""
    world = _posts_and_wall(ndim)
    p = Planner(world)
    grid = smoothing.SegmentTest(world)
    rng = np.random.default_rng(ndim)
    counts = {(True, True): 0, (False, True): 0, (False, False): 0}
    for _ in range(3000):
        a = rng.uniform(world.origin, world.upper)
        b = np.clip(a + rng.normal(0.0, 1.0, ndim), world.origin, world.upper)
        known, exact = grid.settle(a, b), p.checker.segment_free(a, b, smoothing.MARGIN)
        assert known is not None and (exact or not known), (a, b)
        counts[known, exact] += 1
    # Refused although free: only segments that graze a corner within 1/16 cell.
    assert counts[False, True] <= 0.05 * counts[True, True], counts
    assert counts[True, True] > 500 and counts[False, False] > 500, counts
