"""One entry point for every planner: validate, run, smooth, verify.

:class:`Planner` prepares a world once (move graph, connected components,
collision checker) and then answers any number of start-goal queries with A*,
ACO or PFACO. Every path it returns has been checked with fcl.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Optional, Sequence

import numpy as np
from scipy import ndimage

from .astar import astar
from .collision import CollisionChecker
from .colony import Colony, padded_repulsion, Scratch, WarmStart
from .errors import (GoalOccupiedError, NoPathError, PlanningCancelledError,
                     PlanningError, PlanningTimeoutError, StartOccupiedError)
from .graph import GridGraph
from .result import IterationStats, PlanResult
from .settings import Settings
from .smoothing import path_length, smooth_path
from .world import World

PLANNERS = ('astar', 'aco', 'pfaco')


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
        # Without corner cutting, two free cells are connected by allowed moves
        # exactly when they are face-connected: label the components once.
        self.labels, self.components = ndimage.label(~world.occupied)
        self.checker = CollisionChecker(world)
        self._repulsion = {}
        self._repulsion_lock = threading.Lock()
        self._scratch = Scratch(self.graph.mask.size)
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
             improved: Optional[Callable[[np.ndarray], None]] = None) -> PlanResult:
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
            best path so far.
        callback : callable, optional
            Called with each iteration's :class:`IterationStats`.
        time_budget : float, optional
            Overrides ``settings.time_budget`` [s].
        warm : WarmStart, optional
            A previous run's :attr:`PlanResult.warm` on the same grid: the colony
            starts from it (if ``settings.warm_start``; docs/algorithm.md).
        improved : callable, optional
            Anytime output: called after each iteration that improved the best path,
            with that path [m], shape (K, ndim): the grid path with the exact
            endpoints joined and every segment checked with fcl (not smoothed).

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
        if s_flat == g_flat:
            nodes = np.array([s_flat], dtype=np.int64)
        elif planner == 'astar':
            nodes, _, _ = astar(g, s_flat, g_flat, cancel=cancel, time_budget=budget)
            first = time.perf_counter() - t0
        else:
            settings = settings.replace(algorithm=planner, time_budget=budget)
            repulsion = self.repulsion(settings) if planner == 'pfaco' else None
            # The shared work arrays serve one run at a time; a concurrent run
            # (another thread planning on the same world) gets its own.
            owned = self._scratch.lock.acquire(blocking=False)
            scratch = self._scratch if owned else Scratch(g.mask.size)
            try:
                colony = Colony(g, s_flat, g_flat, settings, seed=seed, repulsion=repulsion,
                                scratch=scratch, warm=warm)
                stopped = colony.run(cancel=cancel, callback=self._anytime(
                    colony, start, goal, callback, improved))
            finally:
                if owned:
                    self._scratch.lock.release()
            history, steps, first = colony.history, colony.ant_steps, colony.first_path_time
            warm_out = colony.warm_start()
            if not np.isfinite(colony.best_length):
                if stopped == 'cancel':
                    raise PlanningCancelledError('cancelled before any ant reached the goal')
                if stopped == 'timeout':
                    raise PlanningTimeoutError(
                        f'no ant reached the goal within {settings.time_budget} s')
                raise NoPathError('no ant reached the goal')  # unreachable: DFS ants
            nodes = colony.best_path
        centres = g.points(nodes)
        grid = self._join_endpoints(centres, start, goal)
        path = grid
        if smooth:
            rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
            path = smooth_path(grid, self.checker, rng=rng)
            if not self.checker.path_free(path):      # never return an unchecked path
                path = grid
        return PlanResult(planner=planner, path=path, length=path_length(path), grid_path=grid,
                          grid_length=path_length(grid), cell_length=path_length(centres),
                          history=list(history),
                          setup_time=self.setup_time,
                          planning_time=time.perf_counter() - t0, stopped_by=stopped,
                          first_path_time=first, ant_steps=steps, warm=warm_out)

    def _anytime(self, colony: Colony, start: np.ndarray, goal: np.ndarray,
                 callback: Optional[Callable[[IterationStats], None]],
                 improved: Optional[Callable[[np.ndarray], None]]
                 ) -> Optional[Callable[[IterationStats], None]]:
        """Wrap ``callback`` to also hand each improved best path to ``improved``."""
        if improved is None:
            return callback
        best = [np.inf]

        def on_iteration(stats: IterationStats) -> None:
            if colony.best_length < best[0]:
                best[0] = colony.best_length
                try:
                    path = self._join_endpoints(self.graph.points(colony.best_path),
                                                start, goal)
                except PlanningError:       # an endpoint cannot be joined: wait for more
                    path = None
                if path is not None:
                    improved(path)
            if callback is not None:
                callback(stats)
        return on_iteration

    def _join_endpoints(self, centres: np.ndarray, start: np.ndarray,
                        goal: np.ndarray) -> np.ndarray:
        """Join the exact endpoints to the cell path, checking every segment with fcl.

        An endpoint whose segment to its cell centre touches an obstacle (it sits in
        a corner of its cell close to one) is joined to the next centres instead;
        if none of the first few is reachable the endpoint is refused.
        """
        grid = _with_endpoints(centres, start, goal)
        bad = self.checker.first_collision(grid)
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


def _with_endpoints(centres: np.ndarray, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Join the exact start and goal to the first and last cell centres.

    Each endpoint lies in the cell of its centre, so the joining segment stays
    inside a free cell; start and goal in one cell are joined directly.
    Zero-length segments are dropped.
    """
    if len(centres) == 1:                 # same cell: straight across it
        centres = centres[:0]
    pts = np.vstack([start, centres, goal])
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-12
    pts = pts[keep]
    return pts if len(pts) >= 2 else np.vstack([start, goal])
