"""One entry point for every planner: validate, run, smooth, verify.

:class:`Planner` prepares a world once (move graph, connected components,
collision checker) and then answers any number of start-goal queries with A*,
ACO or PFACO. Every path it returns has been checked for collisions: with fcl,
or segment by segment with the smoother's grid test, which is stricter.
"""

from __future__ import annotations

from dataclasses import replace
import threading
import time
from typing import Callable, Optional, Sequence

import numpy as np
from scipy import ndimage

from . import coarse
from .astar import astar, tube_shortest
from .collision import CollisionChecker
from .colony import as_rng, Colony, padded_repulsion, Scratch, WarmStart
from .errors import (GoalOccupiedError, NoPathError, PlanningCancelledError,
                     PlanningError, PlanningTimeoutError, StartOccupiedError)
from .graph import GridGraph
from .polyline import drop_collinear, drop_zero_segments, path_length
from .repair import repaired_warm
from .result import IterationStats, PlanResult
from .settings import Settings
from .smoothing import SegmentTest, smooth_path_within
from .stopping import budget_left, deadline_in, past, remaining, StopFlag
from .world import inflation_reach, World

PLANNERS = ('astar', 'aco', 'pfaco')
#: Share of a plan's time budget kept for smoothing when smoothing is on [-]: the
#: search gets the rest, so the whole plan (search, smoothing, checks) keeps the budget.
SMOOTHING_SHARE = 0.15


class Planner:
    """A prepared world that plans paths.

    Parameters
    ----------
    world : World
        The world to plan in; it is not copied and must not change.
    """

    def __init__(self, world: World):
        t0 = time.perf_counter()
        self.world = world
        self.graph = GridGraph(world)
        t1 = time.perf_counter()
        # Without corner cutting, two free cells are connected by allowed moves
        # exactly when they are face-connected: label the components once.
        self.labels, self.components = component_labels(world.occupied)
        t2 = time.perf_counter()
        self.checker = CollisionChecker(world)
        #: Wall time of each preparation stage [s] (graph, components, checker).
        self.setup_stages = {'graph': t1 - t0, 'components': t2 - t1,
                             'checker': time.perf_counter() - t2}
        self._repulsion = {}
        self._repulsion_lock = threading.Lock()
        self._scratch = Scratch(self.graph.mask.size)
        self._coarse = {}
        self._grid_test: Optional[SegmentTest] = None
        self.setup_time = time.perf_counter() - t0

    def repulsion(self, settings: Settings) -> np.ndarray:
        """Return F_rep for these settings' η and ρ0, computed once per world and kept."""
        key = (settings.eta_rep, settings.repulsion_range)
        with self._repulsion_lock:
            if key not in self._repulsion:
                if len(self._repulsion) >= 4:
                    self._repulsion.pop(next(iter(self._repulsion)))
                self._repulsion[key] = padded_repulsion(
                    self.graph, eta_rep=settings.eta_rep,
                    repulsion_range=settings.repulsion_range)
            return self._repulsion[key]

    # -------------------------------------------------------------- queries
    def snap(self, point: Sequence[float], *, is_goal: bool) -> tuple:
        """Validate an endpoint and return its cell; raise the matching domain error."""
        cell = self.world.endpoint_cell(point, is_goal=is_goal)
        what = 'goal' if is_goal else 'start'
        err = GoalOccupiedError if is_goal else StartOccupiedError
        if self.world.occupied[cell]:
            raise err(f'{what} {np.asarray(point, float).tolist()} is inside an obstacle '
                      f'(or within robot_radius={self.world.robot_radius} m of one)')
        if not self.checker.point_free(point):
            raise err(f'{what} {np.asarray(point, float).tolist()} is closer than '
                      f'robot_radius={self.world.robot_radius} m to an obstacle')
        return cell

    def connected(self, a: tuple, b: tuple) -> bool:
        """Return True if free cells ``a`` and ``b`` are joined by allowed moves."""
        return bool(self.labels[a] == self.labels[b] and self.labels[a] != 0)

    def plan(self, start: Sequence[float], goal: Sequence[float], *, planner: str = 'pfaco',
             settings: Optional[Settings] = None, seed=None, smooth: bool = False,
             cancel: Optional[Callable[[], bool]] = None,
             callback: Optional[Callable[[IterationStats], None]] = None,
             time_budget: Optional[float] = None, warm: Optional[WarmStart] = None,
             improved: Optional[Callable[[np.ndarray, bool], None]] = None) -> PlanResult:
        """Plan from ``start`` to ``goal`` [m].

        Parameters
        ----------
        planner : {'astar', 'aco', 'pfaco'}
        settings : Settings, optional
            Colony settings (default: ``Settings()``); ``algorithm`` is set from
            ``planner``.
        seed : int or numpy.random.Generator, optional
            Same seed, same result.
        smooth : bool
            Shortcut the grid path into an any-angle path.
        cancel : callable, optional
            Polled during the run; when it returns True the run stops with the
            best path so far, not smoothed (the caller that cancels does not wait
            for the smoother).
        callback : callable, optional
            Called with each iteration's :class:`IterationStats`.
        time_budget : float, optional
            Overrides ``settings.time_budget`` [s]: a wall limit of the whole plan,
            smoothing included (the search gets ``1 - SMOOTHING_SHARE`` of it when
            smoothing is on). A plan cut short has ``stopped_by == 'timeout'``.
        warm : WarmStart, optional
            A previous run's :attr:`PlanResult.warm` on the same grid: the colony
            starts from it (if ``settings.warm_start``; docs/algorithm.md), its best
            path first repaired for this start and world (``settings.warm_repair``,
            :func:`~pfaco_ros.core.repair.repaired_warm`).
        improved : callable, optional
            Anytime output: called after each iteration that improved the best path,
            with that path [m], shape (K, ndim): the grid path with the exact
            endpoints joined and every segment checked (not smoothed), and False;
            first, before the colony runs, with a warm run's repaired previous path
            and True. ``warm`` and ``improved`` run the colony at full resolution
            (no coarse to fine).

        Raises
        ------
        PlanningError
            A subclass naming the reason: start/goal outside or occupied, no path,
            or a timeout or cancel before any path was found.
        """
        if planner not in PLANNERS:
            raise PlanningError(f'unknown planner {planner!r}; choose one of {PLANNERS}')
        t0 = time.perf_counter()
        start = self.world.check_point(start, 'start')
        goal = self.world.check_point(goal, 'goal')
        s_cell = self.snap(start, is_goal=False)
        g_cell = self.snap(goal, is_goal=True)
        if not self.connected(s_cell, g_cell):
            raise NoPathError('the goal is not reachable from the start: they lie in '
                              'different free regions of the map')
        g = self.graph
        s_flat, g_flat = g.flat(s_cell), g.flat(g_cell)
        history = []
        warm_out = None
        stopped = None
        first = float('nan')
        steps = 0
        settings = settings or Settings()
        budget = settings.time_budget if time_budget is None else float(time_budget)
        deadline = deadline_in(budget, since=t0)
        handed = [np.inf]              # length [m] of the cell path handed over first

        def hand_first(nodes: np.ndarray) -> None:
            self._hand_over(nodes, start, goal, improved, repaired=True)
            handed[0] = g.path_length(nodes)
        if warm is not None and planner != 'astar' and settings.warm_start:
            # The previous best path, repaired for this start and world, is the first
            # anytime path, before anything else runs; its shortest neighbour in a tube
            # is the colony's first best path (core/repair.py).
            warm = repaired_warm(g, warm, s_flat, g_flat, settings, cancel=cancel,
                                 first=None if improved is None else hand_first)
        if smooth:
            with self._repulsion_lock:            # once per world, before the search's share
                if self._grid_test is None:
                    self._grid_test = SegmentTest(self.world)
        if deadline is not None:
            # What is left of the budget for the search (0 would mean no limit).
            share = 1.0 - SMOOTHING_SHARE if smooth else 1.0
            budget = remaining(t0 + share * budget)
            search_end = time.perf_counter() + budget
        if s_flat == g_flat:
            nodes = np.array([s_flat], dtype=np.int64)
        elif planner == 'astar':
            nodes, _, _ = astar(g, s_flat, g_flat, cancel=cancel, time_budget=budget)
            first = time.perf_counter() - t0
        else:
            settings = settings.replace(algorithm=planner, time_budget=budget)
            t_search = time.perf_counter()
            colony = None
            if warm is None and improved is None:
                colony = self._coarse_to_fine(s_cell, g_cell, settings, seed, cancel, callback)
            if colony is None:
                repulsion = self.repulsion(settings) if planner == 'pfaco' else None
                # What a coarse run and the field (computed once per world) left.
                settings = _remaining(settings, t_search)
                # The shared work arrays serve one run at a time; a concurrent run
                # (another thread planning on the same world) gets its own.
                owned = self._scratch.lock.acquire(blocking=False)
                scratch = self._scratch if owned else Scratch(g.mask.size)
                try:
                    colony = Colony(g, s_flat, g_flat, settings, seed=seed,
                                    repulsion=repulsion, scratch=scratch, warm=warm)
                    on_iteration, on_first = self._anytime(colony, start, goal, callback,
                                                           improved, handed[0])
                    colony.run(cancel=cancel, callback=on_iteration, first=on_first)
                finally:
                    if owned:
                        self._scratch.lock.release()
                self._take_tube(colony, settings, cancel=cancel,
                                until=None if deadline is None else search_end,
                                hand=None if improved is None else
                                (lambda n: self._hand_over(n, start, goal, improved)))
            stopped = colony.stopped_by
            history, steps, first = colony.history, colony.ant_steps, colony.first_path_time
            warm_out = colony.full_warm or colony.warm_start()
            if not np.isfinite(colony.best_length):
                if stopped == 'cancel':
                    raise PlanningCancelledError('cancelled before any ant reached the goal')
                if stopped == 'timeout':
                    raise PlanningTimeoutError(
                        f'no ant reached the goal within {settings.time_budget} s')
                raise NoPathError('no ant reached the goal')  # unreachable: DFS ants
            nodes = colony.best_path
        centres = g.points(nodes)
        t_join = time.perf_counter()
        grid = self._join_endpoints(centres, start, goal)
        # That fcl check of the whole grid path bounds the final check of the smoothed
        # path (no more segments): the smoother stops early enough to leave time for it.
        t_join = time.perf_counter() - t_join
        path = grid
        # A cancelled run is not smoothed (a cancel stops the smoother too): whoever
        # cancelled it waits for nothing more.
        if smooth and stopped != 'cancel':
            rng = as_rng(seed)
            path, complete = smooth_path_within(
                grid, self.checker, rng=rng, grid=self._grid_test,
                deadline=None if deadline is None else deadline - t_join, cancel=cancel)
            if not complete and stopped is None:
                stopped = 'cancel' if cancel is not None and cancel() else 'timeout'
            # Never return an unchecked path; fcl checks what the smoother's test (stricter
            # than fcl) does not pass.
            if not self.checker.path_free(path, sure_free=self._grid_test.settle):
                path = grid
        return PlanResult(planner=planner, path=path, length=path_length(path), grid_path=grid,
                          grid_length=path_length(grid), cell_length=path_length(centres),
                          history=list(history),
                          setup_time=self.setup_time,
                          planning_time=time.perf_counter() - t0, stopped_by=stopped,
                          first_path_time=first, ant_steps=steps, warm=warm_out)

    def _take_tube(self, colony: Colony, settings: Settings, *, cancel=None,
                   until: Optional[float] = None, stop: Optional[StopFlag] = None,
                   hand: Optional[Callable[[np.ndarray], None]] = None) -> None:
        """Settings.refine_tube: the colony's best path becomes the tube's shortest path.

        The tube holds the cells within w = max(``refine_tube``, inflation reach + 1)
        cells of the path (the reach + 1: the coarse blocks' largest edge): the colony
        chose the route, this takes the slack a few cells wide that its last iterations
        left. The path (in this world's flat indices) is in its own tube, so the result
        is never longer; only a shorter one is taken (and handed to ``hand``, and to the
        colony's warm start). A cancel, reaching ``until`` (a ``time.perf_counter()``
        [s], the search's share of the budget) or ``stop`` raised keeps the colony's path.
        """
        nodes = colony.best_path
        if (settings.refine_tube <= 0 or nodes.size < 3 or not np.isfinite(colony.best_length)
                or past(until)):
            return
        reach = inflation_reach(self.world.robot_radius, self.world.resolution)
        try:
            nodes = tube_shortest(self.graph, nodes, width=max(settings.refine_tube, reach + 1),
                                  cancel=cancel, stop=stop,
                                  time_budget=budget_left(until))
        except PlanningError:                  # cancelled or out of time
            return
        length = self.graph.path_length(nodes)
        if length < colony.best_length - 1e-9:        # the tube took slack
            colony.best_path, colony.best_length = nodes, length
            if colony.full_warm is not None:
                colony.full_warm = colony.full_warm.with_path(nodes.copy())
            if hand is not None:
                hand(nodes)

    def _anytime(self, colony: Colony, start: np.ndarray, goal: np.ndarray,
                 callback: Optional[Callable[[IterationStats], None]],
                 improved: Optional[Callable[[np.ndarray, bool], None]],
                 handed: float = np.inf) -> tuple:
        """Return the colony's (iteration callback, first-path hook) for ``improved``.

        The callback wraps ``callback`` to also hand each improved best path to
        ``improved``; the hook hands over the first ant's path the moment it arrives
        (before its iteration ends). ``handed`` is the length [m] of the grid path
        already handed over (a repaired warm path), so that the same path is not
        handed over twice. Without ``improved``: (``callback``, None).
        """
        if improved is None:
            return callback, None
        best = [handed]

        def on_first(nodes: np.ndarray, length: float) -> None:
            if length < best[0]:
                best[0] = length
                self._hand_over(nodes, start, goal, improved)

        def on_iteration(stats: IterationStats) -> None:
            if colony.best_length < best[0]:
                best[0] = colony.best_length
                self._hand_over(colony.best_path, start, goal, improved)
            if callback is not None:
                callback(stats)
        return on_iteration, on_first

    def _hand_over(self, nodes: np.ndarray, start: np.ndarray, goal: np.ndarray,
                   improved: Callable[[np.ndarray, bool], None], repaired: bool = False
                   ) -> None:
        """Join the exact endpoints to a cell path (every segment checked), hand it over.

        The path's straight runs are one segment each (the same polyline, a tenth of the
        checks and poses on a fine map). A path whose endpoint cannot be joined is not
        handed over: wait for a better one.
        """
        try:
            path = self._join_endpoints(drop_collinear(self.graph.points(nodes)), start, goal)
        except PlanningError:
            return
        improved(path, repaired)

    def _coarse_to_fine(self, s_cell: tuple, g_cell: tuple, settings: Settings, seed,
                        cancel, callback) -> Optional[Colony]:
        """Settings.coarse_cell: route on blocks, refined in a corridor (core/coarse.py).

        Returns the refining colony, its ``best_path`` in this world's padded flat
        indices, ``history`` both runs' iterations and ``stopped_by`` the reason
        either stopped; None where coarse to fine does not apply (then the caller
        runs the colony at full resolution).
        """
        span = float(np.linalg.norm(np.subtract(g_cell, s_cell)))
        f = coarse.block_factor(self.world, settings.coarse_cell, span)
        if f < 2:
            return None
        t0 = time.perf_counter()
        if (blocks := self._blocks(s_cell, g_cell, f, settings)) is None:
            return None
        settings = _remaining(settings, t0)       # what preparing the blocks left
        # One watchdog for every colony of the plan: its deadline is theirs (each run's
        # budget is what is left of this one). Started after the exits above, so that a
        # plan without blocks (the full colony then starts its own) never has two.
        with StopFlag(cancel, settings.time_budget) as stop:
            colony = self._route_and_refine(s_cell, g_cell, f, blocks, settings, seed, cancel,
                                            callback, stop)
            if colony is not None:
                self._take_tube(colony, settings, stop=stop)
            return colony

    def _blocks(self, s_cell: tuple, g_cell: tuple, f: int, settings: Settings):
        """Return the blocks of ``f`` cells (graph, fields, start and goal block), or None.

        None when the start or goal has no free block or both are in one.
        """
        with self._repulsion_lock:
            if f not in self._coarse:
                if len(self._coarse) >= 4:
                    self._coarse.pop(next(iter(self._coarse)))
                cw = coarse.coarse_world(self.world, f)
                self._coarse[f] = (cw, GridGraph(cw), component_labels(cw.occupied)[0], {})
            cw, cg, labels, fields = self._coarse[f]
            key = (settings.eta_rep, settings.repulsion_range)
            if settings.algorithm == 'pfaco' and key not in fields:
                fields[key] = padded_repulsion(cg, eta_rep=settings.eta_rep,
                                               repulsion_range=settings.repulsion_range)
        cs = coarse.free_block(cw, labels, s_cell, f)
        cgoal = coarse.free_block(cw, labels, g_cell, f, None if cs is None else labels[cs])
        if cs is None or cgoal is None or cs == cgoal:
            return None
        return cg, fields.get(key), cs, cgoal

    def _route_and_refine(self, s_cell: tuple, g_cell: tuple, f: int, blocks: tuple,
                          settings: Settings, seed, cancel, callback,
                          stop: StopFlag) -> Optional[Colony]:
        """:meth:`_coarse_to_fine` on ``blocks`` (:meth:`_blocks`), stopped by ``stop``."""
        t0 = time.perf_counter()
        cg, block_field, cs, cgoal = blocks
        rng = as_rng(seed)
        route, stopped = self._coarse_routes(cg, cg.flat(cs), cg.flat(cgoal), settings, rng,
                                             block_field, stop, callback)
        if not np.isfinite(route.best_length):
            return None
        if settings.coarse_shortest_route:
            _take_shortest_route(cg, route, stop)
        ends = np.array([s_cell, g_cell])
        routes = cg.cells(coarse.alternatives(route.best_length, route.best_path,
                                              route.routes))
        # Free blocks need not join their free cells (a block is free if any cell is):
        # a corridor that does not join the ends is widened before giving up.
        for width in settings.corridor_cells + np.array(coarse.WIDENING):
            sub, obstacles, lo = coarse.corridor_world(self.world, routes, f, int(width), ends)
            a, b = tuple(ends[0] - lo), tuple(ends[1] - lo)
            if coarse.joined(sub, a, b):
                break
        else:
            return None
        sg = GridGraph(sub)
        first = None
        if settings.coarse_shortest_route:
            # The route's own shortest path (an A* in its own blocks: a third of the
            # corridor's cells, 5 ms on the warehouse where the corridor took 17 ms) is
            # the fine colony's first best path: given the short route, the fine ants
            # still went the long way round in the corridor for some seeds (its
            # pheromone C marks the route, the field's repulsion pulls to the wider
            # side); now they keep another route only if it is shorter.
            tube = coarse.route_tube(cg.cells(route.best_path), f, lo, sub.shape, 0)
            first = _shortest_inside(sg, tube & ~sub.occupied, sg.flat(a), sg.flat(b), stop)
        field = None
        if settings.algorithm == 'pfaco':
            field = padded_repulsion(sg, eta_rep=settings.eta_rep,
                                     repulsion_range=settings.repulsion_range, world=obstacles,
                                     free_only=True)
        fine = _remaining(settings, t0, iterations=settings.refine_iterations)
        colony = Colony(sg, sg.flat(a), sg.flat(b), fine, seed=rng, repulsion=field,
                        scratch=Scratch(sg.mask.size))
        if settings.algorithm == 'pfaco':
            # Eq. (8)'s corridor A, read for the refinement: C on the coarse route's
            # blocks, 1 elsewhere, so the first fine ants follow the chosen route.
            inner = colony.tau.reshape(sg.shape)[tuple(slice(1, -1) for _ in sub.shape)]
            inner[...] = 1.0
            inner[coarse.route_tube(cg.cells(route.best_path), f, lo, sub.shape)] = \
                settings.corridor_pheromone
        if settings.step_limit_factor > 0:
            # The coarse route bounds the fine one: no complete search of the corridor
            # for the first ants (a limit too short doubles, as after any failed iteration).
            colony.initial_limit = int(np.ceil(2.0 * settings.step_limit_factor
                                               * route.best_length / self.world.resolution))
        if first is not None:
            colony.best_path, colony.best_length = first, sg.path_length(first)
        t_fine = time.perf_counter() - t0
        n = len(route.history)

        def renumbered(h):
            return replace(h, iteration=h.iteration + n, elapsed=h.elapsed + t_fine)
        # Out of time already: the refinement still gets its own last millisecond, as
        # every run of a plan gets at least that (_remaining).
        colony.run(cancel=cancel, callback=None if callback is None else
                   (lambda h: callback(renumbered(h))),
                   stop=None if stop.reason == 'timeout' else stop)
        colony.stopped_by = colony.stopped_by or stopped
        colony.history = route.history + [renumbered(h) for h in colony.history]
        colony.ant_steps += route.ant_steps
        colony.first_path_time += t_fine
        if np.isfinite(colony.best_length):
            colony.best_path = self.graph.flat_indices(sg.cells(colony.best_path) + lo)
        # The warm start of a next run is on this world's grid: the corridor's τ in
        # its place, 1 elsewhere (a run's own warm_start() is on the corridor's grid).
        # Built when a replan reads it (WarmStart): most are never read.
        inner = tuple(slice(1, -1) for _ in sub.shape)
        crop = tuple(slice(i + 1, i + 1 + n) for i, n in zip(lo, sub.shape))
        corridor, scale, size, shape = colony.tau, float(colony.scale), self.graph.mask.size, \
            self.graph.shape

        def make() -> np.ndarray:
            tau = np.ones(size)
            tau.reshape(shape)[crop] = (corridor * scale).reshape(sg.shape)[inner]
            return tau
        colony.full_warm = WarmStart(None, colony.best_path.copy(), make=make)
        return colony

    @staticmethod
    def _coarse_routes(cg: GridGraph, start: int, goal: int, settings: Settings, rng,
                       field, stop: StopFlag, callback) -> tuple:
        """Run ``settings.coarse_restarts`` independent colonies on the blocks, in turn.

        They share ``settings.iterations`` (a colony's best path stops improving after
        a few iterations; a fresh colony may take another way round, where one colony
        stays with its first good route). Returns (the colony with the best route, its
        ``history``, ``ant_steps`` and ``routes`` those of all runs, iterations numbered
        on; the reason a run stopped early or None).
        """
        runs = max(1, min(settings.coarse_restarts, settings.iterations))
        t0 = time.perf_counter()
        best, history, steps, routes, stopped = None, [], 0, [], None
        for k in range(runs):
            n, low = len(history), min([h.best_length for h in history] or [np.inf])
            since = time.perf_counter() - t0

            def renumbered(h, n=n, low=low, since=since):
                return replace(h, iteration=h.iteration + n, elapsed=h.elapsed + since,
                               best_length=min(h.best_length, low))
            share = settings.iterations // runs + (k < settings.iterations % runs)
            # Every other colony walks from the goal back to the start: a route the
            # greedy heuristic hides from one end (a lane that looks shorter from the
            # start and ends in a detour) is often plain from the other.
            back = settings.coarse_both_ways and k % 2 == 1
            colony = Colony(cg, goal if back else start, start if back else goal,
                            _remaining(settings, t0, iterations=share),
                            seed=rng, repulsion=field, scratch=Scratch(cg.mask.size))
            colony.keep_routes = True
            stopped = colony.run(stop=stop, callback=None if callback is None else
                                 (lambda h, f=renumbered: callback(f(h))))
            if back:                              # routes start to goal, as the others
                colony.best_path = colony.best_path[::-1].copy()
                colony.routes = [(length, path[::-1].copy()) for length, path in colony.routes]
            history += [renumbered(h) for h in colony.history]
            steps += colony.ant_steps
            routes += colony.routes
            if best is None or colony.best_length < best.best_length:
                best = colony
            if stopped is not None:               # cancelled or out of time: no more runs
                break
        best.history, best.ant_steps, best.routes = history, steps, routes
        return best, stopped

    def _join_endpoints(self, centres: np.ndarray, start: np.ndarray,
                        goal: np.ndarray) -> np.ndarray:
        """Join the exact endpoints to the cell path, checking every segment (see below).

        An endpoint whose segment to its cell centre touches an obstacle (it sits in
        a corner of its cell close to one) is joined to the next centres instead;
        if none of the first few is reachable the endpoint is refused. Segments are
        checked with fcl, or passed by the smoother's grid test (stricter than fcl)
        once a smoothed plan has prepared it for this world.
        """
        grid = _with_endpoints(centres, start, goal)
        # The smoother's grid test, where it is ready, passes most grid segments
        # without fcl (it is stricter than fcl); fcl checks the rest.
        test = self._grid_test.settle if self._grid_test is not None else None
        bad = self.checker.first_collision(grid, test)
        if bad is None:
            return grid
        if len(centres) == 1:                 # same cell: through its centre instead
            cand = np.vstack([start, centres[0], goal])
            if self.checker.first_collision(cand) is None:
                return cand
        for k in range(1, min(4, len(centres))):
            cand = _with_endpoints(centres[k:], start, goal)
            if self.checker.first_collision(cand) is None:
                return cand
        for k in range(1, min(4, len(centres))):
            cand = _with_endpoints(centres[:len(centres) - k], start, goal)
            if self.checker.first_collision(cand) is None:
                return cand
        if bad == 0:
            raise StartOccupiedError(f'start {start.tolist()} is too close to an obstacle to '
                                     'leave its cell without touching it')
        if bad == len(grid) - 2:
            raise GoalOccupiedError(f'goal {goal.tolist()} is too close to an obstacle to be '
                                    'reached without touching it')
        raise PlanningError(f'internal error: grid path segment {bad} collides')


def component_labels(occupied: np.ndarray):
    """Label the face-connected free regions (0 = occupied) in the narrowest dtype that fits.

    Returns (labels, count). uint16 labels (2 bytes a cell instead of int32's 4)
    when fewer than 65,536 regions, as in every map seen so far; int32 otherwise.
    """
    free = ~occupied
    try:
        return ndimage.label(free, output=np.uint16)
    except RuntimeError:                # 'insufficient bit-depth': too many regions
        return ndimage.label(free)


def _take_shortest_route(cg: GridGraph, route: Colony, stop: StopFlag) -> None:
    """Settings.coarse_shortest_route: the blocks' shortest route, if shorter, is refined.

    ``route`` is the coarse colony of :meth:`Planner._coarse_routes`. Every restart can
    go round an obstacle the same long way (the field's repulsion prefers the wider
    side of a pillar), and nothing after the coarse stage changes the way round: the
    A* on the blocks is the check of the route against another. If its route is
    shorter on the blocks it becomes ``route``'s best path, and the colonies' best
    route joins ``route.routes``: it stays a candidate of the corridor, for the fine
    colony to choose between them (block lengths are approximate), only while it is
    within :data:`~pfaco_ros.core.coarse.ROUTE_SLACK` of the A* route's length
    (:func:`~pfaco_ros.core.coarse.alternatives`); a longer one is left out. Out of
    time or cancelled: the colonies' route stays.
    """
    try:
        path, length, _ = astar(cg, int(route.best_path[0]), int(route.best_path[-1]),
                                stop=stop)
    except PlanningError:
        return
    if length < route.best_length - 1e-9:
        route.routes.append((route.best_length, route.best_path))
        route.best_path, route.best_length = path, length


def _shortest_inside(graph: GridGraph, cells: np.ndarray, start: int, goal: int,
                     stop: StopFlag) -> Optional[np.ndarray]:
    """Return the shortest path of ``graph`` through the cells marked in ``cells``, or None.

    ``cells`` (bool, the world's shape) must hold free cells only; None when they do
    not join ``start`` and ``goal`` (padded flat indices) or ``stop`` is raised.
    """
    inside = graph.flat_indices(np.argwhere(cells))        # row-major: sorted
    try:
        return astar(graph, start, goal, inside=inside, stop=stop)[0]
    except PlanningError:
        return None


def _remaining(settings: Settings, since: float, **changes) -> Settings:
    """Return ``settings`` (with ``changes``) whose time budget is what is left since ``since``.

    A budget of 0 (no limit) stays 0; what is left is at least 1 ms, so a run that is
    already late still stops at once instead of running without a limit
    (:func:`~pfaco_ros.core.stopping.budget_left`).
    """
    changes['time_budget'] = budget_left(deadline_in(settings.time_budget, since=since))
    return settings.replace(**changes)


def _with_endpoints(centres: np.ndarray, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Join the exact start and goal to the first and last cell centres.

    Each endpoint lies in the cell of its centre, so the joining segment stays
    inside a free cell; start and goal in one cell are joined directly.
    Zero-length segments are dropped.
    """
    if len(centres) == 1:                 # same cell: straight across it
        centres = centres[:0]
    pts = drop_zero_segments(np.vstack([start, centres, goal]))
    return pts if len(pts) >= 2 else np.vstack([start, goal])
