"""The ant colony: classic ACO (section III) and PFACO (sections V-VI).

One iteration walks all ants in one compiled kernel
(:func:`pfaco_ros.core._kernels.walk_ants`); the pheromone updates between
iterations are small kernels too. Pheromone lives on
nodes (cells), as in eq. (8). Evaporation is lazy: the stored values are scaled
by one factor, so an iteration costs the same whatever the size of the world.

Every ant is a randomised depth-first search: a cell it has visited is tabu for
it, and an ant with no allowed neighbour steps back (backtracks) instead of
dying. An ant therefore reaches the goal whenever the goal is reachable and its
step limit allows; see docs/algorithm.md.
"""

from __future__ import annotations

from contextlib import nullcontext
import threading
import time
from typing import Callable, Optional

import numpy as np

from . import _kernels as kn
from ._kernels import MODE_ACO_GOAL, MODE_ACO_STEP, MODE_PFACO
from .graph import GridGraph
from .potential import sparse_repulsion
from .result import IterationStats
from .settings import Settings
from .stopping import StopFlag

#: How far ahead along a path the local search tries a straight line [nodes].
LS_WINDOW = 200
#: Cells of initial pheromone drawn at a time [cells] (8 MB of float64).
_JITTER_CELLS = 2 ** 20


def as_rng(seed) -> np.random.Generator:
    """Return ``seed`` if it is a Generator, else a new Generator seeded with it."""
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


class WarmStart:
    """What a run learned, to start the next run on the same grid from (an extension).

    The pheromone may be given as ``make``, a function that builds it: most runs' warm
    starts are never used (a plan_path call, a goal that is not replanned), and on a
    warehouse map the whole-grid array is 13.6 MB to write per plan. It is built at the
    first read of :attr:`pheromone`, once, from the run's final state (nobody runs that
    colony again), so the values are those an eager copy would hold.

    Attributes
    ----------
    pheromone : ndarray, shape (graph.mask.size,)
        τ at every padded flat index at the end of the run [-].
    best_path : ndarray of int64, shape (K,)
        Padded flat indices of the run's best path, start to goal (empty if none).
    """

    __slots__ = ('best_path', '_pheromone', '_make', '_lock')

    def __init__(self, pheromone: Optional[np.ndarray], best_path: np.ndarray, *,
                 make: Optional[Callable[[], np.ndarray]] = None):
        if (pheromone is None) == (make is None):
            raise ValueError('give the pheromone or a function that makes it, not both')
        self.best_path = best_path
        self._pheromone = pheromone
        self._make = make
        # Two replans may read it at once (two planner threads): it is built once.
        self._lock = threading.Lock()

    @property
    def pheromone(self) -> np.ndarray:
        """Return τ at every padded flat index [-], built on first read if it was deferred."""
        if self._pheromone is None:
            with self._lock:
                if self._pheromone is None:
                    self._pheromone, self._make = self._make(), None
        return self._pheromone

    def with_path(self, best_path: np.ndarray) -> 'WarmStart':
        """Return this warm start with another best path; a deferred pheromone stays so."""
        if self._pheromone is not None:
            return WarmStart(self._pheromone, best_path)
        return WarmStart(None, best_path, make=lambda: self.pheromone)

    @property
    def built(self) -> bool:
        """Return whether the pheromone array exists yet (False: deferred, never read)."""
        return self._pheromone is not None


class Scratch:
    """The per-cell work array of the ants (tabu stamps and path positions), reusable.

    One colony at a time may use a scratch; the stamp keeps increasing across
    runs, so the array never needs clearing (see :class:`_kernels.Work`).
    """

    def __init__(self, size: int):
        self.visited = np.zeros(size, dtype=np.int32)
        self.stamp = 0
        self.lock = threading.Lock()

    def fresh(self, ants: int = 0) -> None:
        """Clear the stamps if ``ants`` more walks could overflow int32."""
        if self.stamp + ants + 1 >= 2 ** 31 - 1:
            self.visited[:] = 0
            self.stamp = 0


def kernel_arrays(graph: GridGraph) -> kn.GraphArrays:
    """Return the move graph as the compiled kernels read it."""
    return kn.GraphArrays(mask=graph.mask, deltas=graph.deltas, costs=graph.costs,
                          unit=graph.unit, vecs=graph.move_vecs, strides=graph.strides,
                          res=float(graph.world.resolution))


def no_repulsion(ndim: int) -> kn.Repulsion:
    """Return a field without any repulsive force (ACO, or no cell within ρ0)."""
    return kn.Repulsion(np.zeros(1, dtype=np.int32), np.zeros((1, ndim), dtype=np.float32))


def padded_repulsion(graph: GridGraph, *, eta_rep: float, repulsion_range: float,
                     world=None, free_only: bool = False) -> kn.Repulsion:
    """F_rep of eq. (6) at the padded flat indices where it is not zero, for the kernels.

    ``world`` (default the graph's) gives the obstacles; it must have the graph's shape.
    The values are :func:`potential.repulsion_vectors`' (float32), kept only within
    ρ0 of an obstacle (:func:`potential.sparse_repulsion`), and with ``free_only``
    only at the graph's free cells (the only cells an ant reads its force at; a
    corridor's are a tenth of its crop, whose field then costs a fraction).
    """
    flat, force = sparse_repulsion(world if world is not None else graph.world,
                                   eta_rep=eta_rep, repulsion_range=repulsion_range, pad=1,
                                   keep=~graph.world.occupied if free_only else None)
    if flat.size == 0:
        return no_repulsion(graph.ndim)
    if flat.size + 1 >= 2 ** 31:
        raise ValueError('too many cells within the repulsion range for an int32 index')
    index = np.zeros(graph.mask.size, dtype=np.int32)
    index[flat] = np.arange(1, flat.size + 1, dtype=np.int32)
    rows = np.zeros((flat.size + 1, graph.ndim), dtype=np.float32)
    rows[1:] = force
    return kn.Repulsion(index, rows)


class Colony:
    """An ACO or PFACO run between two cells of a graph.

    Parameters
    ----------
    graph : GridGraph
        The world's move graph.
    start, goal : int
        Padded flat indices of free, connected cells.
    settings : Settings
        Algorithm and parameters.
    seed : int or numpy.random.Generator, optional
        Source of all randomness.
    repulsion : _kernels.Repulsion, optional
        :func:`padded_repulsion` of this graph and settings (computed if absent).
    scratch : Scratch, optional
        Reusable work arrays (allocated if absent).
    warm : WarmStart, optional
        Start from a previous run on the same grid (see :meth:`warm_start`); ignored
        unless ``settings.warm_start``.
    """

    def __init__(self, graph: GridGraph, start: int, goal: int, settings: Settings, *,
                 seed=None, repulsion: Optional[np.ndarray] = None,
                 scratch: Optional['Scratch'] = None, warm: Optional[WarmStart] = None):
        self.graph = graph
        self.start = int(start)
        self.goal = int(goal)
        self.settings = settings
        self.rng = as_rng(seed)
        s = settings
        n = graph.mask.size
        self.pfaco = s.algorithm == 'pfaco'
        if self.pfaco:
            self.mode = MODE_PFACO
            self.repulsion = repulsion if repulsion is not None else padded_repulsion(
                graph, eta_rep=s.eta_rep, repulsion_range=s.repulsion_range)
        else:
            self.mode = MODE_ACO_GOAL if s.aco_heuristic == 'goal' else MODE_ACO_STEP
            self.repulsion = no_repulsion(graph.ndim)
        self.scratch = scratch if scratch is not None else Scratch(n)
        self.arrays = kernel_arrays(graph)
        # A warm start replaces eq. (8)'s pheromone (_start_warm): not built for nothing
        # (its jitter over the corridor slab is a few ms of a replan's ~10 on depot).
        warm_on = (warm is not None and s.warm_start
                   and warm.pheromone.shape == (graph.mask.size,))
        self.tau = np.empty(0) if warm_on else self._initial_pheromone()
        self.scale = 1.0
        self.rng_state = np.array([self.rng.integers(0, 2 ** 63)], dtype=np.uint64)
        self.rho = s.rho
        self.limit_boost = 1.0
        # Q of eq. (4); 0 = auto: proportional to the start-goal distance, so that the
        # deposit ρ·Q/L depends on how much longer than the straight line a path is,
        # not on the world's scale.
        ends = graph.points(np.array([self.start, self.goal]))
        straight = max(float(np.linalg.norm(ends[1] - ends[0])), graph.world.resolution)
        self.Q = s.Q if s.Q > 0 else s.Q_auto_factor * straight
        self.best_path = np.empty(0, dtype=np.int64)
        self.best_length = np.inf
        self.history = []
        self.ant_steps = 0
        self.first_path_time = float('nan')
        #: Why the last run stopped early: 'cancel', 'timeout' or None (completed).
        self.stopped_by: Optional[str] = None
        #: Step limit [steps] before any path is known (None: a complete search);
        #: doubled like the other limit after an iteration in which no ant arrived.
        self.initial_limit: Optional[int] = None
        #: Keep each iteration's best (length, path) in ``routes`` (coarse to fine).
        self.keep_routes = False
        self.routes = []
        #: The warm start of a next run on the world's grid, when it differs from
        #: :meth:`warm_start`'s (set by the coarse-to-fine refinement on its corridor).
        self.full_warm: Optional[WarmStart] = None
        #: Whether the run started from a previous run's pheromone (:meth:`_start_warm`).
        self.warm_started = False
        if warm_on:
            self._start_warm(warm)

    # ------------------------------------------------------------- pheromone
    def _initial_pheromone(self) -> np.ndarray:
        """Eq. (8) (section V-B): C on the nodes A between start and goal, 1 elsewhere.

        The paper numbers nodes linearly and takes A as the index range from start
        to goal. Numbering along the axis where start and goal differ most, A is the
        slab of cells whose coordinate on that axis lies between theirs (grown by
        ``corridor_margin``). Step 2's "randomly": a uniform jitter on A.
        """
        g = self.graph
        tau = np.ones(g.mask.size, dtype=np.float64)
        if not self.pfaco:
            return tau
        s = self.settings
        cells = g.cells(np.array([self.start, self.goal]))
        axis = int(np.argmax(np.abs(cells[1] - cells[0])))
        margin = int(np.ceil(s.corridor_margin / g.world.resolution - 1e-9))
        lo = max(int(cells[:, axis].min()) - margin, 0) + 1
        hi = min(int(cells[:, axis].max()) + margin, g.world.shape[axis] - 1) + 1
        box = [slice(1, n + 1) for n in g.world.shape]
        box[axis] = slice(lo, hi + 1)
        box = tuple(box)
        view = tau.reshape(g.shape)[box]
        # Slab by slab along the first axis: the same draws in the same (C) order as
        # one array of the slab's shape, without a float64 temporary of its size.
        rows = max(1, _JITTER_CELLS // max(view[0].size, 1))
        for r in range(0, view.shape[0], rows):
            part = view[r:r + rows]
            part[...] = s.corridor_pheromone * self.rng.uniform(
                1.0 - s.initial_jitter, 1.0 + s.initial_jitter, size=part.shape)
        return tau

    def _start_warm(self, warm: WarmStart) -> None:
        """Warm start (not in the paper; docs/algorithm.md): begin where a run ended.

        τ is the previous run's, multiplied by ``1 - warm_evaporation`` and bounded to
        [τ_min, τ_max]; cells without any allowed move now (newly occupied) get τ_min.
        The previous best path, from the new start on, is the first best path if the
        new start lies on it, it ends at this goal and every move is still allowed.
        ``warm`` is on this grid (``__init__`` starts cold from one on another grid).
        """
        s = self.settings
        tau = np.clip(warm.pheromone * (1.0 - s.warm_evaporation), s.tau_min, s.tau_max)
        tau[self.graph.mask == 0] = s.tau_min
        self.tau, self.scale = tau, 1.0
        self.warm_started = True
        path = np.asarray(warm.best_path, dtype=np.int64)
        on = np.flatnonzero(path == self.start)
        if on.size and path[-1] == self.goal and self.graph.is_valid_path(path[on[0]:]):
            self.best_path = path[on[0]:].copy()
            self.best_length = self.graph.path_length(self.best_path)

    def warm_start(self) -> WarmStart:
        """Return this run's pheromone and best path, to warm-start the next run.

        The pheromone is this colony's τ with its lazy evaporation applied, built when
        first read (:class:`WarmStart`): it changes if this colony runs again before.
        """
        tau, scale = self.tau, float(self.scale)
        return WarmStart(None, self.best_path.copy(),
                         make=lambda: tau if scale == 1.0 else tau * scale)

    def pheromone(self) -> np.ndarray:
        """Return the pheromone of every cell, shape world.shape [-]."""
        g = self.graph
        full = (self.tau * self.scale).reshape(g.shape)
        return full[tuple(slice(1, -1) for _ in range(g.ndim))].copy()

    def _pheromone(self) -> kn.Pheromone:
        return kn.Pheromone(tau=self.tau, scale=float(self.scale))

    def _evaporate(self, rho: float) -> None:
        self.scale *= 1.0 - rho
        if self.scale < 1e-200:
            self.tau *= self.scale
            self.scale = 1.0

    # -------------------------------------------------------------- running
    def iterate(self, stop: np.ndarray,
                first: Optional[Callable[[np.ndarray, float], None]] = None
                ) -> Optional[IterationStats]:
        """Run one iteration; return its statistics, or None if stopped mid-way.

        ``first``, while the colony has no path yet, is called with the first arriving
        ant's loop-free cell path and its length [m] as soon as that ant arrives, before
        the iteration's other ants walk (see :meth:`_walk`).
        """
        s = self.settings
        g = self.graph
        it = len(self.history) + 1
        if np.isfinite(self.best_length) and s.step_limit_factor > 0:
            best_moves = max(self.best_path.size - 1, 1)
            limit = int(np.ceil(s.step_limit_factor * self.limit_boost * best_moves)) + 1
        elif self.initial_limit is not None:
            limit = int(np.ceil(self.initial_limit * self.limit_boost))
        else:
            limit = 2 * g.world.free_count + 2
        if s.iterations > 1:
            contrast = s.decay ** (-(it - 1) / (s.iterations - 1))
        else:
            contrast = 1.0
        reset_value = s.tau_reset_factor * (s.tau_min + s.tau_max)
        sc = self.scratch
        sc.fresh(s.ants)
        params = kn.AntParams(
            mode=self.mode, alpha=s.alpha, beta=s.beta, q0=s.q0, K=s.K, xi_att=s.xi_att,
            contrast=contrast, local_rate=s.local_rate, tau0=s.tau0, tau_min=s.tau_min,
            tau_max=s.tau_max, reset_value=reset_value, shrink=s.tau_shrink, n_ants=s.ants,
            step_limit=limit)
        work = kn.Work(visited=sc.visited, rng=self.rng_state, stop=stop)
        lengths, steps, flat, offsets, sc.stamp, ran = self._walk(
            params, work, first if not np.isfinite(self.best_length) else None)
        self.ant_steps += int(steps.sum())
        paths = [flat[offsets[a]:offsets[a + 1]] for a in range(s.ants)]
        if s.local_search and not stop[0]:
            order = np.argsort(lengths)
            for a in order[:s.local_search_ants]:
                if np.isfinite(lengths[a]):
                    paths[a], lengths[a] = kn.straighten(self.arrays, paths[a], LS_WINDOW,
                                                         stop)
        self._take_best(lengths, paths)
        if self.keep_routes and np.isfinite(lengths).any():
            a = int(np.argmin(lengths))
            self.routes.append((float(lengths[a]), paths[a]))
        if ran < s.ants:
            # Stopped mid-iteration: keep what arrived, but record no iteration.
            return None
        arrived = np.isfinite(lengths)
        # No ant made it within the step limit: let the next iteration's ants walk
        # twice as far (the pheromone cannot learn from ants that never arrive).
        self.limit_boost = 1.0 if arrived.any() else min(self.limit_boost * 2.0, 1e6)
        rho = self.rho
        if arrived.any():
            self.global_update(lengths, paths, arrived, rho)
        if self.pfaco:
            self._adapt_rho(it)
        lens = lengths[arrived]
        return IterationStats(
            iteration=it, best_length=float(self.best_length),
            iteration_best=float(lens.min()) if lens.size else np.inf,
            mean_length=float(lens.mean()) if lens.size else np.inf,
            worst_length=float(lens.max()) if lens.size else np.inf,
            arrived=int(arrived.sum()), rho=float(rho), elapsed=0.0)

    def _walk(self, params: kn.AntParams, work: kn.Work,
              first: Optional[Callable[[np.ndarray, float], None]]) -> tuple:
        """Walk the iteration's ants: :func:`_kernels.walk_ants`, its return values.

        With ``first``, the ants walk in chunks of 1, 1, 2, 4, ... until one arrives, and
        ``first`` gets that ant's path at once (an anytime plan's first path need not wait
        for the rest of a first iteration, whose ants search the whole map); then the
        others walk in one call. The chunks share the random stream, the stamps and the
        local updates in the same order, so the iteration is the same as in one call.
        """
        pher, scratch = self._pheromone(), self.scratch
        if first is None:
            return kn.walk_ants(self.arrays, self.repulsion, params, pher, work, self.start,
                                self.goal, scratch.stamp)
        n, done, size, stamp, parts = params.n_ants, 0, 1, scratch.stamp, []
        while done < n:
            k = n - done if first is None else min(size, n - done)
            part = kn.walk_ants(self.arrays, self.repulsion, params._replace(n_ants=k), pher,
                                work, self.start, self.goal, stamp)
            parts.append(part)
            lengths, _, flat, offsets, stamp, ran = part
            done += ran
            if ran < k:
                break                                  # stopped mid-way
            if first is not None and np.isfinite(lengths).any():
                a = int(np.argmax(np.isfinite(lengths)))
                first(flat[offsets[a]:offsets[a + 1]].copy(), float(lengths[a]))
                first = None
            size *= 2
        lengths = np.full(n, np.inf)
        steps = np.zeros(n, dtype=np.int64)
        offsets = np.zeros(n + 1, dtype=np.int64)
        at, base = 0, 0
        for part_lengths, part_steps, part_flat, part_offsets, _, ran in parts:
            lengths[at:at + ran] = part_lengths[:ran]
            steps[at:at + ran] = part_steps[:ran]
            offsets[at + 1:at + ran + 1] = part_offsets[1:ran + 1] + base
            at, base = at + ran, base + part_flat.size
        offsets[at + 1:] = base
        flat = np.concatenate([part[2] for part in parts])
        return lengths, steps, flat, offsets, stamp, done

    def _take_best(self, lengths, paths) -> None:
        if not np.isfinite(lengths).any():
            return
        a = int(np.argmin(lengths))
        if lengths[a] < self.best_length - 1e-12:
            self.best_length = float(lengths[a])
            self.best_path = np.array(paths[a], dtype=np.int64)

    def global_update(self, lengths: np.ndarray, paths, arrived: np.ndarray,
                      rho: float) -> None:
        """Apply the end-of-iteration pheromone update of one iteration's ants.

        Evaporation ``(1 - rho)`` everywhere; ACO: every arrived ant deposits
        ``rho * Q / L_k`` (eqs. 3-4); PFACO: the best path is reinforced with
        ``rho * Q / L_best`` and the iteration's worst path weakened by
        ``worst_penalty * L_worst / L_best`` (eq. 11), both bounded to [τ_min, τ_max].
        :meth:`iterate` calls it; it is public so that the update can be checked by hand.

        Parameters
        ----------
        lengths : ndarray, shape (ants,)
            Length of each ant's path [m] (inf where it did not arrive).
        paths : list of ndarray
            Each ant's path, flat cell indices of the graph.
        arrived : ndarray of bool, shape (ants,)
            Which ants reached the goal.
        rho : float
            Evaporation rate of this iteration [-].
        """
        s = self.settings
        self._evaporate(rho)                                   # (1 − ρ)τ, eqs. (3)/(11)
        if not self.pfaco:
            # eqs. (3)-(4): every arrived ant deposits ρ·Q/L_k on its path.
            for a in np.nonzero(arrived)[0]:
                kn.deposit(self._pheromone(), paths[a], rho * self.Q / lengths[a], s.tau_min,
                           np.inf, 1.0)
                kn.clamp(self._pheromone(), paths[a], s.tau_min, s.tau_max)
            return
        # MMAS-style update: reinforce the best path (eqs. 3-4 with L_best) ...
        if s.elitist:
            best_nodes, l_best = self.best_path, self.best_length
        else:
            a = int(np.argmin(np.where(arrived, lengths, np.inf)))
            best_nodes, l_best = paths[a], lengths[a]
        kn.deposit(self._pheromone(), best_nodes, rho * self.Q / l_best, s.tau_min, s.tau_max,
                   s.tau_shrink)
        # ... and weaken the iteration's worst path, eq. (11): −ε·L_worst/L_best.
        w = int(np.argmax(np.where(arrived, lengths, -np.inf)))
        if lengths[w] > l_best + 1e-12:
            kn.deposit_except(self._pheromone(), paths[w], best_nodes,
                              -s.worst_penalty * lengths[w] / l_best, s.tau_min, s.tau_max,
                              s.tau_shrink)

    def _adapt_rho(self, it: int) -> None:
        """Eq. (11b): ρ ← max(γρ, ρ_min), and back to the initial ρ at iteration R."""
        s = self.settings
        if it == s.rho_reset_iteration:
            self.rho = s.rho
        else:
            self.rho = max(s.rho_decay * self.rho, s.rho_min)

    def run(self, *, cancel: Optional[Callable[[], bool]] = None,
            callback: Optional[Callable[[IterationStats], None]] = None,
            first: Optional[Callable[[np.ndarray, float], None]] = None,
            stop: Optional[StopFlag] = None):
        """Run up to ``settings.iterations`` iterations.

        ``cancel`` is polled every iteration (and, while an iteration runs, every
        few milliseconds by a watchdog thread); ``settings.time_budget`` stops the
        run the same way. ``first`` is handed the first path as soon as an ant finds
        it (see :meth:`iterate`). ``stop``, an open :class:`StopFlag` shared by runs
        one after the other (a coarse-to-fine plan's colonies: one watchdog thread,
        whose start can wait for a CPU on a busy machine, instead of one per run),
        replaces ``cancel`` and the budget. A warm-started run (:meth:`_start_warm`)
        also ends, completed, after ``settings.warm_patience`` iterations in a row
        without a shorter best path, a cold one after ``settings.patience`` (counted from
        its first path). Returns 'cancel', 'timeout' or None (completed),
        also kept as ``stopped_by``.
        """
        s = self.settings
        t0 = time.perf_counter()
        # A warm-started run begins near the best of its route (the repaired previous
        # path): once its pheromone stops finding shorter paths the rest of its
        # iterations are the replan's wait, not its quality (settings.warm_patience).
        # A cold run gets the same stop with a longer patience (settings.patience): its
        # best path stops improving at iteration 2-10 on most maps, and the final tube
        # refinement (refine_tube) takes the slack the later iterations would have.
        # Idle iterations count only once there is a path: a run whose ants have not
        # arrived yet is still searching, however long that takes.
        patience = s.warm_patience if self.warm_started else s.patience
        idle = 0
        own = StopFlag(cancel, s.time_budget) if stop is None else nullcontext(stop)
        with own as stop:
            for _ in range(s.iterations):
                if stop.check() or 0 < patience <= idle:
                    break
                before = self.best_length
                stats = self.iterate(stop.flag, first)
                idle = (idle + 1 if np.isfinite(self.best_length)
                        and self.best_length >= before - 1e-9 else 0)
                if np.isfinite(self.best_length) and np.isnan(self.first_path_time):
                    self.first_path_time = time.perf_counter() - t0
                if stats is None:
                    break
                stats = IterationStats(**{**stats.__dict__,
                                          'elapsed': time.perf_counter() - t0})
                self.history.append(stats)
                if callback is not None:
                    callback(stats)
        self.stopped_by = stop.reason
        return stop.reason
