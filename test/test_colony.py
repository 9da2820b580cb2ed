"""ACO and PFACO: update steps by hand, the transition rule, stuck ants, stops, invariants."""

import os

import numpy as np
from numpy.testing import assert_allclose

from pfaco_ros.core.colony import Colony, Scratch
from pfaco_ros.core.errors import PlanningCancelledError, SettingsError
from pfaco_ros.core.graph import GridGraph
from pfaco_ros.core.heuristic import pfaco_heuristic, transition_weights
from pfaco_ros.core.movingai import load_map, load_scenarios
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.polyline import path_length
from pfaco_ros.core.settings import PAPER_ACO, PAPER_PFACO, PRESETS, Settings
from pfaco_ros.core.world import World
import pytest

SMALL = Settings(ants=10, iterations=8)


def corridor():
    w = World.from_boxes(bounds_min=[0, 0], bounds_max=[5, 1], resolution=1.0)
    g = GridGraph(w)
    return g, g.flat((0, 0)), g.flat((4, 0))


def test_local_and_global_update_one_step_by_hand():
    g, s, t = corridor()
    st = PAPER_PFACO.replace(ants=1, iterations=1, initial_jitter=0.0, corridor_pheromone=3.0,
                             local_rate=0.02, tau0=0.01, Q=1.0, rho=0.3)
    c = Colony(g, s, t, st, seed=0)
    assert_allclose(c.pheromone(), 3.0)                        # eq. (8): all of A
    stats = c.iterate(np.zeros(1, np.uint8))
    assert stats.arrived == 1 and stats.best_length == 4.0
    local = (1 - 0.02) * 3.0 + 0.02 * 0.01                     # eq. (10)
    expect = (1 - 0.3) * local + 0.3 * 1.0 / 4.0               # eqs. (3)-(4) with L_best
    assert_allclose(c.pheromone()[:, 0], expect)
    assert c.rho == pytest.approx(0.3 * st.rho_decay)          # eq. (11b)


def test_worst_path_weakened_eq11():
    w = World.from_boxes(bounds_min=[0, 0], bounds_max=[5, 3], resolution=1.0)
    g = GridGraph(w)
    st = PAPER_PFACO.replace(corridor_pheromone=1.0, initial_jitter=0.0, Q=1.0,
                             worst_penalty=0.05)
    c = Colony(g, g.flat((0, 0)), g.flat((4, 0)), st, seed=0)
    best = np.array([g.flat((x, 0)) for x in range(5)])
    worst = np.array([g.flat(p) for p in [(0, 0), (1, 1), (2, 2), (3, 1), (4, 0)]])
    c.best_path, c.best_length = best, 4.0
    lengths = np.array([4.0, 6.0])
    c.global_update(lengths, [best, worst], np.array([True, True]), 0.3)
    tau = c.pheromone()
    assert_allclose(tau[2, 0], 0.7 + 0.3 / 4.0)                # best: reinforced
    assert_allclose(tau[2, 2], 0.7 - 0.05 * 6.0 / 4.0)         # worst only: weakened
    assert_allclose(tau[0, 2], 0.7)                            # elsewhere: evaporated


def test_aco_update_by_hand():
    g, s, t = corridor()
    c = Colony(g, s, t, PAPER_ACO.replace(ants=1, iterations=1, Q=1.0, rho=0.3), seed=0)
    c.iterate(np.zeros(1, np.uint8))
    assert_allclose(c.pheromone()[:, 0], 0.7 + 0.3 / 4.0)      # eqs. (3)-(4)


def test_bound_rules_on_update():
    g, s, t = corridor()
    st = PAPER_PFACO.replace(ants=1, iterations=1, initial_jitter=0.0, Q=1000.0, rho=0.3)
    c = Colony(g, s, t, st, seed=0)
    c.iterate(np.zeros(1, np.uint8))
    # 0.7 * 2.94 + 0.3 * 1000 / 4 = 77 > tau_max: shrunk by 0.6 until <= 15.
    tau = c.pheromone()[0, 0]
    raw = 0.7 * (0.98 * 3.0 + 0.02 * 0.01) + 75.0
    while raw > 15.0:
        raw *= 0.6
    assert_allclose(tau, raw)


def test_kernel_greedy_choice_is_the_eq9_argmax():
    w = World.from_boxes(bounds_min=[0, 0], bounds_max=[6, 4], resolution=1.0)
    g = GridGraph(w)
    start, goal = (0, 0), (5, 2)
    st = PAPER_PFACO.replace(ants=1, iterations=1, q0=1.0, corridor_pheromone=1.0,
                             initial_jitter=0.0, eta_rep=0.0)
    c = Colony(g, g.flat(start), g.flat(goal), st, seed=0)
    c.iterate(np.zeros(1, np.uint8))
    first = tuple(g.cells(c.best_path[1:2])[0])
    moves = np.array([[1, 0], [0, 1], [1, 1]])
    cand = np.array(start) + moves
    d = np.linalg.norm(moves, axis=1)
    L = np.linalg.norm(cand - np.array(goal), axis=1)
    force = (np.array(goal) - np.array(start)) / np.linalg.norm(np.array(goal) - start)
    cos = (moves / d[:, None]) @ force
    weights = transition_weights(np.ones(3), pfaco_heuristic(d, L, cos, st.K), 0.5, 0.5)
    assert first == tuple(cand[np.argmax(weights)])


def test_same_seed_same_result(paper_city):
    p = Planner(paper_city)
    a = p.plan(paper_city.start, paper_city.goal, settings=SMALL, seed=7, smooth=True)
    b = p.plan(paper_city.start, paper_city.goal, settings=SMALL, seed=7, smooth=True)
    assert_allclose(a.path, b.path)
    assert a.convergence == b.convergence


@pytest.mark.parametrize('preset', sorted(PRESETS))
def test_paths_collision_free_with_exact_endpoints(paper_city, preset):
    p = Planner(paper_city)
    settings = PRESETS[preset].replace(ants=15, iterations=6)
    for seed in (0, 1):
        r = p.plan(paper_city.start, paper_city.goal, planner=settings.algorithm,
                   settings=settings, seed=seed, smooth=True)
        for path in (r.path, r.grid_path):
            assert p.checker.path_free(path)
            assert_allclose(path[0], paper_city.start)
            assert_allclose(path[-1], paper_city.goal)
        assert r.length <= r.grid_length + 1e-9
        best = r.convergence
        assert all(b2 <= b1 for b1, b2 in zip(best, best[1:]))   # best never worsens
        assert r.cell_length >= 37.1227 - 1e-4                   # never beats the optimum


def trap_world():
    # A cup open to the left around the start; the goal is to the right.
    boxes = [([6, 2], [7, 10]), ([3, 9], [7, 10]), ([3, 2], [7, 3])]
    return World.from_boxes(bounds_min=[0, 0], bounds_max=[14, 12], resolution=0.5,
                            boxes=boxes, robot_radius=0.1)


def test_stuck_ants_backtrack_and_arrive():
    w = trap_world()
    p = Planner(w)
    st = PAPER_PFACO.replace(ants=5, iterations=3, q0=1.0)   # fully greedy: into the cup
    r = p.plan([5.0, 6.0], [12.0, 6.0], planner='pfaco', settings=st, seed=0)
    assert p.checker.path_free(r.path)
    moves = len(r.grid_path) - 1
    assert r.ant_steps > 5 * moves            # the ants had to step back out of the cup
    assert all(h.arrived == 5 for h in r.history[:1])


def test_moving_ai_maze_always_returns_a_path(benchmarks):
    path = os.path.join(benchmarks, '2d', 'den312d.map')
    w = load_map(path)
    p = Planner(w)
    scen = load_scenarios(path + '.scen')
    for s in scen[::60]:
        r = p.plan(s.start, s.goal, planner='pfaco', settings=SMALL, seed=1)
        assert r.cell_length >= s.optimal - 1e-6
        assert p.checker.path_free(r.path)


def test_cancel_and_time_budget(paper_city):
    p = Planner(paper_city)
    seen = []

    def cancel():
        return len(seen) >= 2

    r = p.plan(paper_city.start, paper_city.goal, settings=SMALL.replace(iterations=50),
               seed=0, cancel=cancel, callback=seen.append)
    assert r.stopped_by == 'cancel' and 2 <= r.iterations <= 3
    assert np.isfinite(r.length) and p.checker.path_free(r.path)
    with pytest.raises(PlanningCancelledError):
        p.plan(paper_city.start, paper_city.goal, settings=SMALL, seed=0,
               cancel=lambda: True)
    r = p.plan(paper_city.start, paper_city.goal, seed=0, time_budget=0.3,
               settings=Settings(iterations=100_000, patience=0))
    assert r.stopped_by == 'timeout' and r.iterations < 100_000
    assert r.planning_time < 5.0 and p.checker.path_free(r.path)


@pytest.mark.parametrize('bad', [
    {'ants': 0}, {'iterations': -1}, {'tau_min': 20.0}, {'q0': 1.5}, {'rho': 0.0},
    {'rho_min': 0.5, 'rho': 0.3}, {'local_rate': 1.0}, {'decay': 0.5},
    {'corridor_pheromone': 0.5}, {'algorithm': 'dijkstra'}, {'alpha': float('nan')},
    {'ants': 2.5},
])
def test_invalid_settings_are_refused(bad):
    with pytest.raises(SettingsError):
        Settings(**bad)
    with pytest.raises(SettingsError):
        Settings().replace(no_such_field=1)


def test_random_box_worlds_invariants():
    rng = np.random.default_rng(5)
    for k in range(6):
        ndim = 2 + k % 2
        hi = np.full(ndim, 8.0)
        boxes = []
        for _ in range(6):
            lo = rng.uniform(0, 7, ndim)
            boxes.append((lo, lo + rng.uniform(0.3, 2.0, ndim)))
        w = World.from_boxes(bounds_min=np.zeros(ndim), bounds_max=hi, resolution=0.5,
                             boxes=boxes, robot_radius=0.1)
        p = Planner(w)
        free = np.argwhere(~w.occupied)
        a, b = free[rng.choice(len(free), 2, replace=False)]
        pa, pb = w.point_of(a), w.point_of(b)
        if not p.connected(tuple(a), tuple(b)):
            continue
        r = p.plan(pa, pb, settings=SMALL.replace(ants=5, iterations=3), seed=k, smooth=True)
        opt = p.plan(pa, pb, planner='astar')
        assert r.cell_length >= opt.cell_length - 1e-9
        assert p.checker.path_free(r.path)
        assert_allclose(r.path[[0, -1]], [pa, pb])


def test_astar_cancel_and_budget():
    from pfaco_ros.core.errors import PlanningTimeoutError
    # A wall across the world with its only gap at the far end: A* must search
    # most of the first half (hundreds of thousands of cells) before it finds it.
    w = World.from_boxes(bounds_min=[0, 0, 0], bounds_max=[150, 150, 4], resolution=0.5,
                         boxes=[([0, 74, 0], [149, 76, 4])])
    p = Planner(w)
    with pytest.raises(PlanningCancelledError):
        p.plan([1, 1, 1], [149, 149, 2], planner='astar', cancel=lambda: True)
    with pytest.raises(PlanningTimeoutError):
        p.plan([1, 1, 1], [149, 149, 2], planner='astar', time_budget=1e-3)


@pytest.mark.parametrize('bad', [{'q0': '0.5'}, {'alpha': None}, {'local_search': 1},
                                 {'algorithm': 3}, {'ants': 10 ** 9}])
def test_settings_types_and_budget_limits(bad):
    with pytest.raises(SettingsError):
        Settings(**bad)


def test_stamps_reset_before_overflow(paper_city):
    g = GridGraph(paper_city)
    scratch = Scratch(g.mask.size)
    scratch.stamp = 2 ** 31 - 3        # a scratch reused for long: int32 stamps nearly out
    c = Colony(g, g.flat(paper_city.cell_of(paper_city.start)),
               g.flat(paper_city.cell_of(paper_city.goal)), SMALL, seed=0, scratch=scratch)
    c.run()
    assert all(h.arrived > 0 for h in c.history)
    assert scratch.stamp < 1000


def test_start_and_goal_in_one_cell_near_an_obstacle():
    w = World.from_boxes(bounds_min=[0, 0], bounds_max=[3, 3], resolution=1.0,
                         boxes=[([0.6, 0.6], [2, 2])])
    p = Planner(w)
    r = p.plan([0.95, 0.55], [0.55, 0.95], planner='pfaco', settings=SMALL, seed=0)
    assert p.checker.path_free(r.path)
    assert_allclose(r.path[[0, -1]], [[0.95, 0.55], [0.55, 0.95]])


def test_huge_and_degenerate_geometry_gives_domain_errors():
    from pfaco_ros.core.errors import WorldTooLargeError
    w = World.from_boxes(bounds_min=[0, 0], bounds_max=[10, 10], resolution=1.0,
                         boxes=[([4, -1e30], [5, 1e30])])
    assert w.occupied[4].all() and w.occupied.sum() == 10
    with pytest.raises(WorldTooLargeError):
        World.from_boxes(bounds_min=[0, 0], bounds_max=[1, 1], resolution=1e-320)
    with pytest.raises(WorldTooLargeError):
        World.from_boxes(bounds_min=[-1e308, 0], bounds_max=[1e308, 1], resolution=1.0)


@pytest.mark.parametrize('reverse', [False, True])
def test_first_path_hook_comes_at_the_first_arrival_and_changes_nothing(paper_city, reverse):
    # An anytime plan's first path is handed over when the first ant arrives: the first
    # iteration walks in chunks, which must give the same run as one call (same random
    # stream, stamps and local updates). From the paper's goal the first iteration takes
    # ~4x the later ones, so its first ant is what an anytime plan publishes first.
    g = GridGraph(paper_city)
    ends = [g.flat(paper_city.cell_of(p)) for p in (paper_city.start, paper_city.goal)]
    if reverse:
        ends.reverse()
    events = []
    hooked = Colony(g, *ends, SMALL, seed=5)

    def first(nodes, length):
        events.append(('first', len(hooked.history), nodes, length))

    hooked.run(first=first, callback=lambda st: events.append(('iteration', st.iteration)))
    plain = Colony(g, *ends, SMALL, seed=5)
    plain.run()
    kinds = [e[0] for e in events]
    assert kinds.count('first') == 1 and kinds[0] == 'first', kinds[:3]
    _, done, nodes, length = events[0]
    assert done == 0, 'handed over inside the first iteration'
    assert nodes[0] == ends[0] and nodes[-1] == ends[1] and len(set(nodes)) == len(nodes)
    assert length == pytest.approx(path_length(g.points(nodes)))
    assert length >= hooked.history[0].iteration_best - 1e-9
    assert_allclose(hooked.best_path, plain.best_path)
    assert hooked.ant_steps == plain.ant_steps
    assert [h.best_length for h in hooked.history] == [h.best_length for h in plain.history]


def test_first_path_hook_runs_before_the_other_ants_walk(paper_city):
    # Stopping the iteration from inside the hook leaves the other ants unwalked: the
    # hook came at the first arrival, not after the iteration's walks.
    g = GridGraph(paper_city)
    ends = [g.flat(paper_city.cell_of(p)) for p in (paper_city.goal, paper_city.start)]
    stop = np.zeros(1, dtype=np.uint8)
    hooked = Colony(g, *ends, SMALL, seed=5)

    def first(nodes, length):
        stop[0] = 1

    assert hooked.iterate(stop, first) is None, 'stopped mid-way'
    plain = Colony(g, *ends, SMALL, seed=5)
    assert plain.iterate(np.zeros(1, dtype=np.uint8)) is not None
    assert 0 < hooked.ant_steps < plain.ant_steps / 2


def _idle_runs(lengths):
    """Per iteration, how many iterations in a row (so far) found no shorter best path."""
    idle, out = 0, []
    for k in range(len(lengths)):
        better = k == 0 or lengths[k] < lengths[k - 1] - 1e-9
        idle = 0 if better or not np.isfinite(lengths[k]) else idle + 1
        out.append(idle)
    return out


@pytest.mark.parametrize('patience', [1, 3])
def test_a_cold_run_stops_after_patience_idle_iterations(paper_city, patience):
    """settings.patience ends a cold run at its first idle streak of that length."""
    planner = Planner(paper_city)
    many = SMALL.replace(iterations=60, patience=patience)
    r = planner.plan(paper_city.start, paper_city.goal, settings=many, seed=3)
    idle = _idle_runs([h.best_length for h in r.history])
    assert len(r.history) < 60 and r.stopped_by is None
    assert idle[-1] == patience and max(idle[:-1], default=0) < patience
    full = planner.plan(paper_city.start, paper_city.goal, settings=many.replace(patience=0),
                        seed=3)
    assert len(full.history) == 60
    # The same run up to the stop: the stop changes when it ends, nothing before.
    assert [h.best_length for h in full.history[:len(r.history)]] == \
        [h.best_length for h in r.history]


def test_the_patience_stop_waits_for_the_first_path():
    """Iterations without any arrival are not idle: the run goes on until a path exists."""
    g, s, t = corridor()
    c = Colony(g, s, t, SMALL.replace(iterations=20, patience=1), seed=0)
    c.initial_limit = 1          # 1 step for a 4-step corridor, doubled after each miss
    c.run()
    lengths = [h.best_length for h in c.history]
    misses = next(k for k, x in enumerate(lengths) if np.isfinite(x))
    assert misses >= 2, 'the case must have iterations without a path before the first'
    assert lengths[-1] == 4.0 and len(lengths) == misses + 2   # then one idle iteration


def test_the_paper_presets_run_every_iteration():
    assert all(PRESETS[name].patience == 0 for name in ('paper_pfaco', 'paper_aco', 'aco_goal'))
    assert Settings().patience > 0
