"""The ant colony: classic ACO (section III) and PFACO (sections V-VI).

One iteration walks all ants in one compiled kernel (:func:`_walk_ants`); the
pheromone updates between iterations are small kernels too. Pheromone lives on
nodes (cells), as in eq. (8). Evaporation is lazy: the stored values are scaled
by one factor, so an iteration costs the same whatever the size of the world.

Every ant is a randomised depth-first search: a cell it has visited is tabu for
it, and an ant with no allowed neighbour steps back (backtracks) instead of
dying. An ant therefore reaches the goal whenever the goal is reachable and its
step limit allows; see docs/algorithm.md.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, NamedTuple, Optional

import numba
import numpy as np

from .graph import GridGraph
from .potential import repulsion_vectors
from .result import IterationStats
from .settings import Settings
from .stopping import StopFlag

MODE_ACO_GOAL = 0
MODE_ACO_STEP = 1
MODE_PFACO = 2

_U1 = np.uint64(0x9E3779B97F4A7C15)
_U2 = np.uint64(0xBF58476D1CE4E5B9)
_U3 = np.uint64(0x94D049BB133111EB)


@numba.njit(cache=True, nogil=True)
def _rand(state):
    """Splitmix64: a uniform float in [0, 1) from a private uint64 state."""
    state[0] += _U1
    z = state[0]
    z = (z ^ (z >> np.uint64(30))) * _U2
    z = (z ^ (z >> np.uint64(27))) * _U3
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@numba.njit(cache=True, nogil=True)
def _bound(t, tau_min, tau_max, reset_value, shrink):
    """Section V-C bound rules: τ < τmin → (τmin + τmax)·0.4; τ > τmax → τ·0.6."""
    if t < tau_min * (1.0 - 1e-9):
        t = reset_value
    while t > tau_max:
        t *= shrink
    return t


_FAST = {'nsz', 'arcp', 'contract', 'afn', 'reassoc'}   # no 'nnan'/'ninf': inf is used
#: How far ahead along a path the local search tries a straight line [nodes].
_LS_WINDOW = 200


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _walk_ants(mask, deltas, costs, unit, vecs, strides, tau, scale, repulsion, xi_att,
               start, goal, mode, alpha, beta, q0, K, contrast, res,
               local_rate, tau0, tau_min, tau_max, reset_value, shrink,
               n_ants, step_limit, visited, where, stamp, rng, stop):
    """Walk ``n_ants`` ants; return their loop-free paths and statistics.

    Returns (lengths, steps, flat_paths, offsets, stamp, ran): ``lengths[a]`` is
    inf for an ant that did not arrive; ant a's path is
    ``flat_paths[offsets[a]:offsets[a + 1]]`` (empty if it did not arrive).
    """
    nm = deltas.size
    ndim = strides.size
    lengths = np.full(n_ants, np.inf)
    steps = np.zeros(n_ants, dtype=np.int64)
    offsets = np.zeros(n_ants + 1, dtype=np.int64)
    out = np.empty(1024, dtype=np.int64)
    n_out = 0
    stack = np.empty(1024, dtype=np.int64)
    mv = np.empty(1024, dtype=np.int64)
    cand = np.empty(nm, dtype=np.int64)
    w = np.empty(nm, dtype=np.float64)
    dl = np.empty(nm, dtype=np.float64)
    qv = np.empty(nm, dtype=np.float64)
    coords = np.empty(ndim, dtype=np.int64)
    fdir = np.zeros(ndim, dtype=np.float64)
    gcoords = np.empty(ndim, dtype=np.int64)
    rem = goal
    for k in range(ndim):
        gcoords[k] = rem // strides[k]
        rem = rem % strides[k]
    halves = alpha == 0.5 and beta == 0.5
    half_contrast = 0.5 * contrast
    if beta != 0.5:
        half_contrast = contrast
    ran = 0
    for a in range(n_ants):
        if stop[0]:
            break
        ran += 1
        stamp += 1
        rem = start
        for k in range(ndim):
            coords[k] = rem // strides[k]
            rem = rem % strides[k]
        stack[0] = start
        mv[0] = -1
        depth = 1
        visited[start] = stamp
        nsteps = 0
        arrived = False
        while True:
            cur = stack[depth - 1]
            if cur == goal:
                arrived = True
                break
            if nsteps >= step_limit:
                break
            nsteps += 1
            if (nsteps & 4095) == 0 and stop[0]:
                break
            bits = mask[cur]
            nc = 0
            chosen = -1
            for m in range(nm):
                if (bits >> m) & 1:
                    j = cur + deltas[m]
                    if visited[j] != stamp:
                        if j == goal:
                            chosen = m           # the goal is taken when in reach
                            break
                        cand[nc] = m
                        nc += 1
            if chosen < 0:
                if nc == 0:
                    # Stuck: no allowed, non-tabu neighbour. Step back; the dead end
                    # stays tabu for this ant.
                    depth -= 1
                    if depth == 0:
                        break
                    last = mv[depth]
                    for k in range(ndim):
                        coords[k] -= vecs[last, k]
                    continue
                if nc == 1:
                    chosen = cand[0]
                else:
                    dsum = 0.0
                    if mode == 2:
                        # eq. (7): the resultant force at the ant's cell,
                        # F = F_att + F_rep = ξ (q_g − q) + F_rep(q), as a unit vector.
                        fn = 0.0
                        for k in range(ndim):
                            fdir[k] = xi_att * (gcoords[k] - coords[k]) * res \
                                + repulsion[cur, k]
                            fn += fdir[k] * fdir[k]
                        fn = np.sqrt(fn)
                        if fn > 0.0:
                            for k in range(ndim):
                                fdir[k] /= fn
                    for c in range(nc):
                        m = cand[c]
                        dg = 0.0
                        for k in range(ndim):
                            e = coords[k] + vecs[m, k] - gcoords[k]
                            dg += e * e
                        dg = np.sqrt(dg) * res           # distance candidate -> goal [m]
                        if mode == 2:
                            # eqs. (7)-(8): θ between the move and the resultant force.
                            cos_t = 0.0
                            for k in range(ndim):
                                cos_t += unit[m, k] * fdir[k]
                            # sqrt(q) = sqrt(K)·exp(cos θ·contrast / 2), see β below.
                            qv[c] = np.exp(cos_t * half_contrast)
                            dl[c] = costs[m] + dg        # d_ij + L_jg
                            dsum += dl[c]
                        elif mode == 0:
                            qv[c] = 1.0 / dg             # η = 1/d (candidate to goal)
                        else:
                            qv[c] = 1.0 / costs[m]       # η = 1/d_ij (step length)
                    best_w = -1.0
                    ties = 0
                    total = 0.0
                    greedy = _rand(rng) <= q0                    # eq. (1): q ≤ q0
                    for c in range(nc):
                        j = cur + deltas[cand[c]]
                        # Unvisited cells may have evaporated below τmin: read them
                        # at the floor τmin (MMAS), as the bound rules apply on update.
                        t = max(tau[j] * scale, tau_min)
                        if greedy and halves:
                            # eq. (1) only needs the argmax, and for α = β = 1/2 the
                            # argmax of [τ]^α[η]^β is that of τ·η: no square roots.
                            if mode == 2:
                                wc = t * (1.0 - dl[c] / dsum) * qv[c] * qv[c]
                            else:
                                wc = t * qv[c]
                        else:
                            # [τ]^α [η]^β; eq. (9) for PFACO: η = [1 − (d+L)/Σ(d+L)]·q
                            if alpha == 0.5:
                                wc = np.sqrt(t)
                            else:
                                wc = t ** alpha
                            if mode == 2:
                                if beta == 0.5:
                                    wc *= np.sqrt(K * (1.0 - dl[c] / dsum)) * qv[c]
                                else:
                                    wc *= ((1.0 - dl[c] / dsum) * K) ** beta \
                                        * qv[c] ** beta
                            elif beta == 0.5:
                                wc *= np.sqrt(qv[c])
                            else:
                                wc *= qv[c] ** beta
                            w[c] = wc
                            total += wc
                        if wc > best_w:
                            best_w = wc
                            chosen = cand[c]
                            ties = 1
                        elif wc == best_w:
                            ties += 1
                            if _rand(rng) * ties < 1.0:
                                chosen = cand[c]
                    if not greedy and total > 0.0:
                        # eq. (2): roulette-wheel selection.
                        r = _rand(rng) * total
                        acc = 0.0
                        chosen = cand[nc - 1]
                        for c in range(nc):
                            acc += w[c]
                            if r < acc:
                                chosen = cand[c]
                                break
            j = cur + deltas[chosen]
            visited[j] = stamp
            if depth == stack.size:
                stack = _grow(stack, depth)
                mv = _grow(mv, depth)
            stack[depth] = j
            mv[depth] = chosen
            depth += 1
            for k in range(ndim):
                coords[k] += vecs[chosen, k]
        steps[a] = nsteps
        offsets[a + 1] = n_out
        if not arrived:
            continue
        # Loop removal: from each node jump to the farthest later node that is an
        # allowed neighbour (``where`` holds the node's index on the stack).
        for k in range(depth):
            where[stack[k]] = k
        i = 0
        length = 0.0
        if n_out + depth > out.size:
            out = _grow(out, max(n_out + depth, 2 * out.size))
        out[n_out] = stack[0]
        n_out += 1
        while i < depth - 1:
            cur = stack[i]
            bits = mask[cur]
            nxt = i + 1
            step_cost = 0.0
            for m in range(nm):
                if (bits >> m) & 1:
                    j = cur + deltas[m]
                    p = where[j]
                    if p > nxt and p < depth and stack[p] == j:
                        nxt = p
            for m in range(nm):
                if cur + deltas[m] == stack[nxt]:
                    step_cost = costs[m]
                    break
            length += step_cost
            i = nxt
            out[n_out] = stack[i]
            n_out += 1
        offsets[a + 1] = n_out
        lengths[a] = length
        if mode == 2:
            # eq. (10): local update on the ant's path, τ = (1 − λ)τ + λτ0.
            for k in range(offsets[a], n_out):
                j = out[k]
                # As the paper writes it: a cell below τmin after this update (one the
                # ants wore down, or that evaporated before an ant came back to it)
                # is reset to (τmin + τmax)·0.4 by the bound rule.
                t = (1.0 - local_rate) * tau[j] * scale + local_rate * tau0
                tau[j] = _bound(t, tau_min, tau_max, reset_value, shrink) / scale
    return lengths, steps, out[:n_out], offsets, stamp, ran


@numba.njit(cache=True, nogil=True)
def _grow(arr, size):
    new = np.empty(max(2 * arr.size, size + 1), dtype=arr.dtype)
    new[:arr.size] = arr
    return new


@numba.njit(cache=True, nogil=True)
def _move_index(v, ndim):
    """Index in :func:`graph.moves` of the unit move ``v`` (entries in -1, 0, 1)."""
    code = 0
    for k in range(ndim):
        code = code * 3 + (v[k] + 1)
    centre = (3 ** ndim - 1) // 2
    return code if code < centre else code - 1


@numba.njit(cache=True, nogil=True)
def _line_moves(mask, costs, strides, a, b, out):
    """Grid line from ``a`` to ``b`` (flat indices): store its moves in ``out``.

    The line takes ``max_k |b_k - a_k|`` steps, each the rounded straight-line
    increment, and is checked move by move against the allowed-move masks.
    Returns (number of moves, cost [m]), or (-1, inf) if a move is not allowed.
    """
    ndim = strides.size
    ca = np.empty(ndim, dtype=np.int64)
    cb = np.empty(ndim, dtype=np.int64)
    ra, rb = a, b
    for k in range(ndim):
        ca[k] = ra // strides[k]
        ra = ra % strides[k]
        cb[k] = rb // strides[k]
        rb = rb % strides[k]
    n = 0
    for k in range(ndim):
        n = max(n, abs(cb[k] - ca[k]))
    prev = ca.copy()
    cur_flat = a
    cost = 0.0
    v = np.empty(ndim, dtype=np.int64)
    for t in range(1, n + 1):
        for k in range(ndim):
            nxt = ca[k] + int(np.floor((cb[k] - ca[k]) * t / n + 0.5))
            v[k] = nxt - prev[k]
            prev[k] = nxt
        m = _move_index(v, ndim)
        if not (mask[cur_flat] >> m) & 1:
            return -1, np.inf
        out[t - 1] = m
        cost += costs[m]
        delta = 0
        for k in range(ndim):
            delta += v[k] * strides[k]
        cur_flat += delta
    return n, cost


@numba.njit(cache=True, nogil=True)
def _straighten(path, mask, deltas, costs, strides, window, stop):
    """Local search: replace sub-paths by shorter free grid lines (farthest first).

    From each node, the nodes up to ``window`` ahead are tried, farthest first;
    the search polls ``stop`` and returns what it has when the flag is raised.
    """
    n = path.size
    prefix = np.zeros(max(n, 1))
    for i in range(1, n):
        d = path[i] - path[i - 1]
        for m in range(deltas.size):
            if deltas[m] == d:
                prefix[i] = prefix[i - 1] + costs[m]
                break
    if n < 3:
        return path.copy(), prefix[n - 1]
    buf = np.empty(n + 8, dtype=np.int64)
    best_moves = np.empty(n + 8, dtype=np.int64)
    out = np.empty(n * 2 + 8, dtype=np.int64)
    n_out = 1
    out[0] = path[0]
    total = 0.0
    i = 0
    while i < n - 1:
        jump = i + 1
        jump_cost = prefix[i + 1] - prefix[i]
        n_best = -1
        if stop[0]:
            window = 0                       # stopped: copy the rest unchanged
        for k in range(min(n - 1, i + window), i + 1, -1):
            old = prefix[k] - prefix[i]
            cnt, c = _line_moves(mask, costs, strides, path[i], path[k], buf)
            if cnt > 0 and c < old - 1e-9:
                jump = k
                jump_cost = c
                n_best = cnt
                best_moves[:cnt] = buf[:cnt]
                break
        if n_best > 0:
            if n_out + n_best > out.size:
                out = _grow(out, n_out + n_best)
            cur = path[i]
            for q in range(n_best):
                cur += deltas[best_moves[q]]
                out[n_out] = cur
                n_out += 1
        else:
            if n_out + 1 > out.size:
                out = _grow(out, n_out + 1)
            out[n_out] = path[jump]
            n_out += 1
        total += jump_cost
        i = jump
    return out[:n_out].copy(), total


@numba.njit(cache=True, nogil=True)
def _add(tau, nodes, amount, scale, floor, tau_max, shrink):
    """Add ``amount`` to τ on ``nodes``, floored at ``floor``, shrunk above τmax.

    The stored values are scaled by ``scale``; the shrink is section V-C's rule.
    """
    for k in range(nodes.size):
        j = nodes[k]
        t = max(tau[j] * scale, floor) + amount
        if t < floor:
            t = floor
        while t > tau_max:
            t *= shrink
        tau[j] = t / scale


@numba.njit(cache=True, nogil=True)
def _clamp(tau, nodes, scale, lo, hi):
    for k in range(nodes.size):
        j = nodes[k]
        t = min(max(tau[j] * scale, lo), hi)
        tau[j] = t / scale


class WarmStart(NamedTuple):
    """What a run learned, to start the next run on the same grid from (an extension).

    Attributes
    ----------
    pheromone : ndarray, shape (graph.mask.size,)
        τ at every padded flat index at the end of the run [-].
    best_path : ndarray of int64, shape (K,)
        Padded flat indices of the run's best path, start to goal (empty if none).
    """

    pheromone: np.ndarray
    best_path: np.ndarray


class Scratch:
    """Per-cell work arrays of the ants (tabu stamps, path positions), reusable.

    One colony at a time may use a scratch; the stamp keeps increasing across
    runs, so the arrays never need clearing.
    """

    def __init__(self, size: int):
        self.visited = np.zeros(size, dtype=np.int32)
        self.where = np.zeros(size, dtype=np.int32)
        self.stamp = 0
        self.lock = threading.Lock()

    def fresh(self, ants: int = 0) -> None:
        """Clear the stamps if ``ants`` more walks could overflow int32."""
        if self.stamp + ants + 1 >= 2 ** 31 - 1:
            self.visited[:] = 0
            self.stamp = 0


def padded_repulsion(graph: GridGraph, *, eta_rep: float, repulsion_range: float
                     ) -> np.ndarray:
    """F_rep of eq. (6) at every padded flat index, shape (cells, ndim), float32."""
    _, force = repulsion_vectors(graph.world, eta_rep=eta_rep, repulsion_range=repulsion_range)
    out = np.zeros(graph.shape + (graph.ndim,), dtype=np.float32)
    out[tuple(slice(1, -1) for _ in range(graph.ndim))] = force
    return out.reshape(-1, graph.ndim)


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
    repulsion : ndarray, optional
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
        self.rng = seed if isinstance(seed, np.random.Generator) else \
            np.random.default_rng(seed)
        s = settings
        n = graph.mask.size
        self.pfaco = s.algorithm == 'pfaco'
        if self.pfaco:
            self.mode = MODE_PFACO
            self.repulsion = repulsion if repulsion is not None else padded_repulsion(
                graph, eta_rep=s.eta_rep, repulsion_range=s.repulsion_range)
        else:
            self.mode = MODE_ACO_GOAL if s.aco_heuristic == 'goal' else MODE_ACO_STEP
            self.repulsion = np.zeros((1, graph.ndim), dtype=np.float32)
        self.scratch = scratch if scratch is not None else Scratch(n)
        self.tau = self._initial_pheromone()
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
        if warm is not None and s.warm_start:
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
        view = tau.reshape(g.shape)
        jitter = self.rng.uniform(1.0 - s.initial_jitter, 1.0 + s.initial_jitter,
                                  size=view[box].shape)
        view[box] = s.corridor_pheromone * jitter
        return tau

    def _start_warm(self, warm: WarmStart) -> None:
        """Warm start (not in the paper; docs/algorithm.md): begin where a run ended.

        τ is the previous run's, multiplied by ``1 - warm_evaporation`` and bounded to
        [τ_min, τ_max]; cells without any allowed move now (newly occupied) get τ_min.
        The previous best path, from the new start on, is the first best path if the
        new start lies on it, it ends at this goal and every move is still allowed.
        """
        s = self.settings
        if warm.pheromone.shape != self.tau.shape:
            return                                  # another grid: start cold
        tau = np.clip(warm.pheromone * (1.0 - s.warm_evaporation), s.tau_min, s.tau_max)
        tau[self.graph.mask == 0] = s.tau_min
        self.tau, self.scale = tau, 1.0
        path = np.asarray(warm.best_path, dtype=np.int64)
        on = np.flatnonzero(path == self.start)
        if on.size and path[-1] == self.goal and self.graph.is_valid_path(path[on[0]:]):
            self.best_path = path[on[0]:].copy()
            self.best_length = self.graph.path_length(self.best_path)

    def warm_start(self) -> WarmStart:
        """Return this run's pheromone and best path, to warm-start the next run."""
        return WarmStart(self.tau * self.scale, self.best_path.copy())

    def pheromone(self) -> np.ndarray:
        """Return the pheromone of every cell, shape world.shape [-]."""
        g = self.graph
        full = (self.tau * self.scale).reshape(g.shape)
        return full[tuple(slice(1, -1) for _ in range(g.ndim))].copy()

    def _evaporate(self, rho: float) -> None:
        self.scale *= 1.0 - rho
        if self.scale < 1e-200:
            self.tau *= self.scale
            self.scale = 1.0

    # -------------------------------------------------------------- running
    def iterate(self, stop: np.ndarray) -> Optional[IterationStats]:
        """Run one iteration; return its statistics, or None if stopped mid-way."""
        s = self.settings
        g = self.graph
        it = len(self.history) + 1
        if np.isfinite(self.best_length) and s.step_limit_factor > 0:
            best_moves = max(self.best_path.size - 1, 1)
            limit = int(np.ceil(s.step_limit_factor * self.limit_boost * best_moves)) + 1
        else:
            limit = 2 * g.world.free_count + 2
        if s.iterations > 1:
            contrast = s.decay ** (-(it - 1) / (s.iterations - 1))
        else:
            contrast = 1.0
        reset_value = s.tau_reset_factor * (s.tau_min + s.tau_max)
        sc = self.scratch
        sc.fresh(s.ants)
        lengths, steps, flat, offsets, sc.stamp, ran = _walk_ants(
            g.mask, g.deltas, g.costs, g.unit, g.move_vecs, g.strides, self.tau, self.scale,
            self.repulsion, s.xi_att, self.start, self.goal, self.mode, s.alpha, s.beta,
            s.q0, s.K, contrast, g.world.resolution, s.local_rate, s.tau0, s.tau_min, s.tau_max,
            reset_value, s.tau_shrink, s.ants, limit, sc.visited, sc.where,
            sc.stamp, self.rng_state, stop)
        self.ant_steps += int(steps.sum())
        paths = [flat[offsets[a]:offsets[a + 1]] for a in range(s.ants)]
        if s.local_search and not stop[0]:
            order = np.argsort(lengths)
            for a in order[:s.local_search_ants]:
                if np.isfinite(lengths[a]):
                    paths[a], lengths[a] = _straighten(paths[a], g.mask, g.deltas, g.costs,
                                                       g.strides, _LS_WINDOW, stop)
        self._take_best(lengths, paths)
        if ran < s.ants:
            # Stopped mid-iteration: keep what arrived, but record no iteration.
            return None
        arrived = np.isfinite(lengths)
        # No ant made it within the step limit: let the next iteration's ants walk
        # twice as far (the pheromone cannot learn from ants that never arrive).
        self.limit_boost = 1.0 if arrived.any() else min(self.limit_boost * 2.0, 1e6)
        rho = self.rho
        if arrived.any():
            self._global_update(lengths, paths, arrived, rho)
        if self.pfaco:
            self._adapt_rho(it)
        lens = lengths[arrived]
        return IterationStats(
            iteration=it, best_length=float(self.best_length),
            iteration_best=float(lens.min()) if lens.size else np.inf,
            mean_length=float(lens.mean()) if lens.size else np.inf,
            worst_length=float(lens.max()) if lens.size else np.inf,
            arrived=int(arrived.sum()), rho=float(rho), elapsed=0.0)

    def _take_best(self, lengths, paths) -> None:
        if not np.isfinite(lengths).any():
            return
        a = int(np.argmin(lengths))
        if lengths[a] < self.best_length - 1e-12:
            self.best_length = float(lengths[a])
            self.best_path = np.array(paths[a], dtype=np.int64)

    def _global_update(self, lengths, paths, arrived, rho) -> None:
        s = self.settings
        self._evaporate(rho)                                   # (1 − ρ)τ, eqs. (3)/(11)
        if not self.pfaco:
            # eqs. (3)-(4): every arrived ant deposits ρ·Q/L_k on its path.
            for a in np.nonzero(arrived)[0]:
                _add(self.tau, paths[a], rho * self.Q / lengths[a], self.scale, s.tau_min,
                     np.inf, 1.0)
                _clamp(self.tau, paths[a], self.scale, s.tau_min, s.tau_max)
            return
        # MMAS-style update: reinforce the best path (eqs. 3-4 with L_best) ...
        if s.elitist:
            best_nodes, l_best = self.best_path, self.best_length
        else:
            a = int(np.argmin(np.where(arrived, lengths, np.inf)))
            best_nodes, l_best = paths[a], lengths[a]
        _add(self.tau, best_nodes, rho * self.Q / l_best, self.scale, s.tau_min, s.tau_max,
             s.tau_shrink)
        # ... and weaken the iteration's worst path, eq. (11): −ε·L_worst/L_best.
        w = int(np.argmax(np.where(arrived, lengths, -np.inf)))
        if lengths[w] > l_best + 1e-12:
            worst_nodes = np.setdiff1d(paths[w], best_nodes)
            _add(self.tau, worst_nodes, -s.worst_penalty * lengths[w] / l_best, self.scale,
                 s.tau_min, s.tau_max, s.tau_shrink)

    def _adapt_rho(self, it: int) -> None:
        """Eq. (11b): ρ ← max(γρ, ρ_min), and back to the initial ρ at iteration R."""
        s = self.settings
        if it == s.rho_reset_iteration:
            self.rho = s.rho
        else:
            self.rho = max(s.rho_decay * self.rho, s.rho_min)

    def run(self, *, cancel: Optional[Callable[[], bool]] = None,
            callback: Optional[Callable[[IterationStats], None]] = None):
        """Run up to ``settings.iterations`` iterations.

        ``cancel`` is polled every iteration (and, while an iteration runs, every
        few milliseconds by a watchdog thread); ``settings.time_budget`` stops the
        run the same way. Returns 'cancel', 'timeout' or None (completed).
        """
        s = self.settings
        t0 = time.perf_counter()
        with StopFlag(cancel, s.time_budget) as stop:
            for _ in range(s.iterations):
                if stop.check():
                    break
                stats = self.iterate(stop.flag)
                if np.isfinite(self.best_length) and np.isnan(self.first_path_time):
                    self.first_path_time = time.perf_counter() - t0
                if stats is None:
                    break
                stats = IterationStats(**{**stats.__dict__,
                                          'elapsed': time.perf_counter() - t0})
                self.history.append(stats)
                if callback is not None:
                    callback(stats)
        return stop.reason
