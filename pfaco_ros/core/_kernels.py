"""Compiled kernels of the colony: ant walks, loop removal, updates, local search.

The Python side (:mod:`pfaco_ros.core.colony`) holds the state and the
algorithm's control flow; this module holds only the numba loops, as
scikit-image keeps its ``_mcp`` kernels apart from ``spath``. The kernels take
a few named bundles instead of long positional lists, so two swapped floats
cannot pass silently:

* :class:`GraphArrays`: the move graph (masks, offsets, costs, directions);
* :class:`AntParams`: one iteration's walk parameters (mode, α, β, q0, ...);
* :class:`Pheromone`: the stored pheromone and its lazy evaporation factor;
* :class:`Work`: per-cell scratch arrays, the random state and the stop flag;
* :class:`SegmentArrays`: the smoother's segment test (obstacle voxels or boxes).

Every kernel is compiled with ``cache=True``: ``make build`` fills the cache
of the installed package (see ``pfaco_ros.core.warmup``).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

#: Heuristic modes of :class:`AntParams`: ACO with η = 1/d to the goal, ACO with
#: η = 1/d_ij (step length), PFACO (eq. 9).
MODE_ACO_GOAL = 0
MODE_ACO_STEP = 1
MODE_PFACO = 2

_U1 = np.uint64(0x9E3779B97F4A7C15)
_U2 = np.uint64(0xBF58476D1CE4E5B9)
_U3 = np.uint64(0x94D049BB133111EB)
_SQRT2 = np.sqrt(2.0)
_SQRT3 = np.sqrt(3.0)
_FAST = {'nsz', 'arcp', 'contract', 'afn', 'reassoc'}   # no 'nnan'/'ninf': inf is used


class GraphArrays(NamedTuple):
    """The move graph as the kernels read it (see :class:`graph.GridGraph`)."""

    mask: np.ndarray
    """Allowed-move bits per padded flat cell, uint32."""
    deltas: np.ndarray
    """Flat index offset of each move, int64 (M,)."""
    costs: np.ndarray
    """Length of each move [m], float64 (M,)."""
    unit: np.ndarray
    """Unit direction of each move, float64 (M, ndim)."""
    vecs: np.ndarray
    """Moves in cells, int64 (M, ndim)."""
    strides: np.ndarray
    """Flat index step per axis, int64 (ndim,)."""
    res: float
    """Cell size [m]."""


class AntParams(NamedTuple):
    """Parameters of one iteration's walks (the field's contrast changes per iteration)."""

    mode: int
    """MODE_ACO_GOAL, MODE_ACO_STEP or MODE_PFACO."""
    alpha: float
    """Pheromone exponent α, eqs. (1)-(2) [-]."""
    beta: float
    """Heuristic exponent β, eqs. (1)-(2) [-]."""
    q0: float
    """Probability of the greedy choice, eq. (1) [-]."""
    K: float
    """Weight of the field term, eq. (8) [-]."""
    xi_att: float
    """Attraction gain ξ, eq. (5) [1/m]."""
    contrast: float
    """Field contrast of this iteration (the heuristic decay) [-]."""
    local_rate: float
    """λ of eq. (10) [-]."""
    tau0: float
    """τ0 of eq. (10) [-]."""
    tau_min: float
    """Lower pheromone bound, section V-C [-]."""
    tau_max: float
    """Upper pheromone bound, section V-C [-]."""
    reset_value: float
    """τ below τmin is reset to this, section V-C [-]."""
    shrink: float
    """τ above τmax is multiplied by this, section V-C [-]."""
    n_ants: int
    """Ants to walk [-]."""
    step_limit: int
    """An ant is abandoned after this many steps [-]."""


class Pheromone(NamedTuple):
    """Pheromone per padded flat cell: the true value is ``tau[j] * scale``."""

    tau: np.ndarray
    scale: float


class Repulsion(NamedTuple):
    """F_rep of eq. (6) where it is not zero (:func:`potential.sparse_repulsion`).

    A per-cell row index and the rows: 4 bytes per cell and 12 per cell within ρ0
    of an obstacle, instead of 12 per cell (3D) for a dense field that is zero
    beyond ρ0.
    """

    index: np.ndarray
    """Row of ``force`` per padded flat cell, int32 (0: no force); size 1 if no cell has one."""
    force: np.ndarray
    """F_rep per row, float32 (K + 1, ndim); row 0 is zero."""


class Work(NamedTuple):
    """Scratch of the walks: tabu stamps per cell, rng, stop flag.

    ``visited`` holds the stamp of the ant that last visited a cell (tabu for it)
    and, once an ant has arrived, minus one minus each of its path cells' position
    on its stack (:func:`remove_loops`): no stamp is negative, so that never reads
    as tabu, and one int32 per cell serves both.
    """

    visited: np.ndarray
    rng: np.ndarray
    stop: np.ndarray


#: Kinds of :class:`SegmentArrays`: the obstacle voxels (:func:`clear_segment`), or boxes
#: (:func:`boxes_verdict`).
TEST_VOXELS = 0
TEST_BOXES = 1
#: Verdicts of :func:`segment_verdict`: the segment touches an obstacle (or leaves the
#: grid), it is free, or it is too close to call (the caller asks fcl).
SEGMENT_HITS = 0
SEGMENT_FREE = 1
SEGMENT_UNSURE = 2


class SegmentArrays(NamedTuple):
    """The smoother's compiled segment test (``smoothing.SegmentTest`` builds it).

    One bundle for both kinds of world, so that one shortcut kernel serves both: the
    arrays of the other kind are empty.
    """

    kind: int
    """TEST_VOXELS or TEST_BOXES."""
    radius: float
    """Clearance a segment must keep [m]: the robot's radius plus the smoother's margin."""
    tol: float
    """Voxels: refuse below ``radius`` + this; boxes: unsure within this of ``radius`` [m]."""
    raw: np.ndarray
    """Voxels: the obstacle voxels, C-ordered flat, bool."""
    rows: np.ndarray
    """Voxels: obstacle voxels counted along the last axis (prefix sums), int32."""
    near: np.ndarray
    """Voxels: lower bound of each cell centre's clearance [m], float64 flat."""
    shape: np.ndarray
    """Voxels: cells per axis, int64 (ndim,)."""
    origin: np.ndarray
    """Voxels: the grid's lower corner [m], float64 (ndim,)."""
    res: float
    """Voxels: cell size [m]."""
    lower: np.ndarray
    """Boxes: lowest allowed coordinate of an endpoint [m], float64 (ndim,)."""
    upper: np.ndarray
    """Boxes: highest allowed coordinate of an endpoint [m], float64 (ndim,)."""
    box_lo: np.ndarray
    """Boxes: lower corners of the obstacle boxes before inflation [m], float64 (B, ndim)."""
    box_hi: np.ndarray
    """Boxes: upper corners [m], float64 (B, ndim)."""


@numba.njit(cache=True, nogil=True)
def rand(state):
    """Splitmix64: a uniform float in [0, 1) from a private uint64 state."""
    state[0] += _U1
    z = state[0]
    z = (z ^ (z >> np.uint64(30))) * _U2
    z = (z ^ (z >> np.uint64(27))) * _U3
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@numba.njit(cache=True, nogil=True)
def bound(t, tau_min, tau_max, reset_value, shrink):
    """Section V-C bound rules: τ < τmin → (τmin + τmax)·0.4; τ > τmax → τ·0.6."""
    if t < tau_min * (1.0 - 1e-9):
        t = reset_value
    while t > tau_max:
        t *= shrink
    return t


@numba.njit(cache=True, nogil=True)
def grow(arr, size):
    """Return ``arr`` copied into an array of at least ``size + 1`` (and double) entries."""
    new = np.empty(max(2 * arr.size, size + 1), dtype=arr.dtype)
    new[:arr.size] = arr
    return new


@numba.njit(cache=True, nogil=True)
def unravel(flat, strides, out):
    """Write the padded coordinates of flat index ``flat`` into ``out``."""
    rem = flat
    for k in range(strides.size):
        out[k] = rem // strides[k]
        rem = rem % strides[k]


# ------------------------------------------------------------------ the graph
@numba.njit(cache=True, nogil=True)
def move_masks(free, flat, blocks, lo, hi, mask):
    """Set ``mask[i]`` (lo <= i < hi) to the moves m whose block ``blocks[m]`` is free.

    ``flat[b]`` is the flat offset of neighbourhood bit ``b``; the last third of the
    bits is the plane one step along the last axis, so cell ``i + 1``'s neighbourhood
    is cell ``i``'s shifted down by a third plus that plane (see
    :func:`graph._move_masks`).
    """
    nb = flat.size
    plane = nb // 3
    full = (np.int64(1) << nb) - 1
    nm = blocks.size
    every = np.uint32((np.int64(1) << nm) - 1)
    hood = np.int64(0)
    for b in range(nb):
        if free[lo + flat[b]]:
            hood |= np.int64(1) << b
    for i in range(lo, hi):
        if i > lo:
            hood >>= plane
            for b in range(2 * plane, nb):
                if free[i + flat[b]]:
                    hood |= np.int64(1) << b
        if hood == full:
            mask[i] = every
            continue
        bits = np.uint32(0)
        for m in range(nm):
            if (hood & blocks[m]) == blocks[m]:
                bits |= np.uint32(1) << np.uint32(m)
        mask[i] = bits


@numba.njit(cache=True, nogil=True)
def octile(a, b):
    """Octile distance between integer cells ``a`` and ``b`` [cells], ndim <= 3.

    The length of the shortest move path without obstacles: a lower bound on any
    move path or grid line between them, A*'s heuristic (admissible, consistent).
    With the axis spans ascending d0 <= d1 <= d2, d0 moves go along all three axes
    (√3 each), d1 - d0 along two (√2) and d2 - d1 along one. Worlds have at most 3
    axes (the move masks hold 26 bits); no array is allocated, as the local search
    calls this for every pair of path nodes it considers.
    """
    n = a.size
    x = float(abs(a[0] - b[0]))
    if n == 1:
        return x
    y = float(abs(a[1] - b[1]))
    if x > y:
        x, y = y, x
    if n == 2:
        return x * _SQRT2 + (y - x)
    z = float(abs(a[2] - b[2]))
    if y > z:
        y, z = z, y
        if x > y:
            x, y = y, x
    return x * _SQRT3 + (y - x) * _SQRT2 + (z - y)


# ---------------------------------------------------------------- the walks
@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def walk(g, field, p, pher, work, start, goal, stamp, stack, mv, gcoords, buf):
    """One ant: a randomised depth-first search from ``start`` until ``goal`` or the limit.

    The move choice is eq. (1)-(2) with η of eq. (9) (PFACO, the field ``field`` =
    F_rep per cell as a :class:`Repulsion`, eqs. 5-8) or 1/d (ACO); ``buf`` is
    (w, dl, qv, fdir, cand, coords) scratch, allocated once per iteration.
    It stays inside this loop: as a separate function it cost 30 % of the walk.
    Cells the ant visited carry ``stamp`` in ``work.visited`` (tabu); a stuck ant
    steps back. Returns (stack, mv, depth, steps, arrived): the walk's cells are
    ``stack[:depth]`` (``mv[k]`` the move into ``stack[k]``); the arrays may be
    re-allocated when the walk outgrows them.
    """
    # Locals, not attribute reads in the loop: each read of a bundle's array
    # costs a reference count update.
    mask, deltas, vecs, unit, costs, res = g.mask, g.deltas, g.vecs, g.unit, g.costs, g.res
    tau, scale = pher
    stop, rng = work.stop, work.rng
    step_limit = p.step_limit
    w, dl, qv, fdir, cand, coords = buf
    pfaco = p.mode == MODE_PFACO
    findex, fforce = field
    sparse = findex.size == mask.size          # else no cell has a repulsive force
    halves = p.alpha == 0.5 and p.beta == 0.5
    half_contrast = 0.5 * p.contrast
    if p.beta != 0.5:
        half_contrast = p.contrast
    nm = deltas.size
    ndim = g.strides.size
    visited = work.visited
    unravel(start, g.strides, coords)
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
                        chosen = m               # the goal is taken when in reach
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
                if pfaco:
                    # eq. (7): the resultant force at the ant's cell,
                    # F = F_att + F_rep = ξ (q_g − q) + F_rep(q), as a unit vector.
                    fn = 0.0
                    row = findex[cur] if sparse else 0
                    for k in range(ndim):
                        fdir[k] = p.xi_att * (gcoords[k] - coords[k]) * res \
                            + fforce[row, k]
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
                    dg = np.sqrt(dg) * res             # distance candidate -> goal [m]
                    if pfaco:
                        # eqs. (7)-(8): θ between the move and the resultant force.
                        cos_t = 0.0
                        for k in range(ndim):
                            cos_t += unit[m, k] * fdir[k]
                        # sqrt(q) = sqrt(K)·exp(cos θ·contrast / 2), see β below.
                        qv[c] = np.exp(cos_t * half_contrast)
                        dl[c] = costs[m] + dg          # d_ij + L_jg
                        dsum += dl[c]
                    elif p.mode == MODE_ACO_GOAL:
                        qv[c] = 1.0 / dg               # η = 1/d (candidate to goal)
                    else:
                        qv[c] = 1.0 / costs[m]         # η = 1/d_ij (step length)
                best_w = -1.0
                ties = 0
                total = 0.0
                chosen = -1
                greedy = rand(rng) <= p.q0             # eq. (1): q ≤ q0
                for c in range(nc):
                    j = cur + deltas[cand[c]]
                    # Unvisited cells may have evaporated below τmin: read them at
                    # the floor τmin (MMAS), as the bound rules apply on update.
                    t = max(tau[j] * scale, p.tau_min)
                    if greedy and halves:
                        # eq. (1) only needs the argmax, and for α = β = 1/2 the
                        # argmax of [τ]^α[η]^β is that of τ·η: no square roots.
                        if pfaco:
                            wc = t * (1.0 - dl[c] / dsum) * qv[c] * qv[c]
                        else:
                            wc = t * qv[c]
                    else:
                        # [τ]^α [η]^β; eq. (9) for PFACO: η = [1 − (d+L)/Σ(d+L)]·q
                        if p.alpha == 0.5:
                            wc = np.sqrt(t)
                        else:
                            wc = t ** p.alpha
                        if pfaco:
                            if p.beta == 0.5:
                                wc *= np.sqrt(p.K * (1.0 - dl[c] / dsum)) * qv[c]
                            else:
                                wc *= ((1.0 - dl[c] / dsum) * p.K) ** p.beta \
                                    * qv[c] ** p.beta
                        elif p.beta == 0.5:
                            wc *= np.sqrt(qv[c])
                        else:
                            wc *= qv[c] ** p.beta
                        w[c] = wc
                        total += wc
                    if wc > best_w:
                        best_w = wc
                        chosen = cand[c]
                        ties = 1
                    elif wc == best_w:
                        ties += 1
                        if rand(rng) * ties < 1.0:
                            chosen = cand[c]
                if not greedy and total > 0.0:
                    # eq. (2): roulette-wheel selection.
                    r = rand(rng) * total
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
            stack = grow(stack, depth)
            mv = grow(mv, depth)
        stack[depth] = j
        mv[depth] = chosen
        depth += 1
        for k in range(ndim):
            coords[k] += vecs[chosen, k]
    return stack, mv, depth, nsteps, arrived


@numba.njit(cache=True, nogil=True)
def remove_loops(g, stack, depth, where, out, n_out):
    """Append the loop-free path of ``stack[:depth]`` to ``out[n_out:]``.

    From each node jump to the farthest later node that is an allowed neighbour
    (``where`` gets ``-1 - k`` at the k-th node of the stack: the walks' ``visited``,
    whose stamps are positive). Returns (out, n_out, length [m]).
    """
    mask, deltas, costs = g.mask, g.deltas, g.costs
    nm = deltas.size
    for k in range(depth):
        where[stack[k]] = -1 - k
    i = 0
    length = 0.0
    if n_out + depth > out.size:
        out = grow(out, max(n_out + depth, 2 * out.size))
    out[n_out] = stack[0]
    n_out += 1
    while i < depth - 1:
        cur = stack[i]
        bits = mask[cur]
        nxt = i
        step_cost = 0.0
        for m in range(nm):
            if (bits >> m) & 1:
                j = cur + deltas[m]
                q = -1 - where[j]
                # q >= i + 1 takes the walk's own next cell too (an allowed move, as
                # the ant made it), so the jump's move and its cost come with it.
                if q > nxt and q < depth and stack[q] == j:
                    nxt = q
                    step_cost = costs[m]
        if nxt == i:
            # No move to a later cell: the walk's own steps are allowed moves, so this
            # never happens; if it ever did, step on rather than loop forever without
            # the GIL (the step's cost is unknown: not counted).
            nxt = i + 1
        length += step_cost
        i = nxt
        out[n_out] = stack[i]
        n_out += 1
    return out, n_out, length


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def local_update(p, pher, nodes):
    """Eq. (10): τ = (1 − λ)τ + λτ0 on ``nodes``, then the bound rules of section V-C.

    As the paper writes it: a cell below τmin after this update (one the ants wore
    down, or that evaporated before an ant came back to it) is reset to
    (τmin + τmax)·0.4 by the bound rule.
    """
    tau = pher.tau
    for k in range(nodes.size):
        j = nodes[k]
        t = (1.0 - p.local_rate) * tau[j] * pher.scale + p.local_rate * p.tau0
        tau[j] = bound(t, p.tau_min, p.tau_max, p.reset_value, p.shrink) / pher.scale


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def walk_ants(g, field, p, pher, work, start, goal, stamp):
    """Walk ``p.n_ants`` ants; return their loop-free paths and statistics.

    Returns (lengths, steps, flat_paths, offsets, stamp, ran): ``lengths[a]`` is
    inf for an ant that did not arrive; ant a's path is
    ``flat_paths[offsets[a]:offsets[a + 1]]`` (empty if it did not arrive).
    """
    nm = g.deltas.size
    ndim = g.strides.size
    n_ants = p.n_ants
    lengths = np.full(n_ants, np.inf)
    steps = np.zeros(n_ants, dtype=np.int64)
    offsets = np.zeros(n_ants + 1, dtype=np.int64)
    out = np.empty(1024, dtype=np.int64)
    n_out = 0
    stack = np.empty(1024, dtype=np.int64)
    # The move into each stack cell: int8 (26 moves at most), as an ant's complete
    # search of a large map can stack tens of millions of cells.
    mv = np.empty(1024, dtype=np.int8)
    buf = (np.empty(nm, dtype=np.float64), np.empty(nm, dtype=np.float64),
           np.empty(nm, dtype=np.float64), np.zeros(ndim, dtype=np.float64),
           np.empty(nm, dtype=np.int64), np.empty(ndim, dtype=np.int64))
    gcoords = np.empty(ndim, dtype=np.int64)
    unravel(goal, g.strides, gcoords)
    ran = 0
    for a in range(n_ants):
        if work.stop[0]:
            break
        ran += 1
        stamp += 1
        stack, mv, depth, nsteps, arrived = walk(g, field, p, pher, work, start, goal, stamp,
                                                 stack, mv, gcoords, buf)
        steps[a] = nsteps
        offsets[a + 1] = n_out
        if not arrived:
            continue
        first = n_out
        out, n_out, length = remove_loops(g, stack, depth, work.visited, out, n_out)
        lengths[a] = length
        offsets[a + 1] = n_out
        if p.mode == MODE_PFACO:
            local_update(p, pher, out[first:n_out])
    return lengths, steps, out[:n_out], offsets, stamp, ran


# ---------------------------------------------------------- pheromone updates
@numba.njit(cache=True, nogil=True)
def deposit(pher, nodes, amount, floor, tau_max, shrink):
    """Add ``amount`` to τ on ``nodes``, floored at ``floor``, shrunk above τmax.

    The shrink is section V-C's rule.
    """
    tau, scale = pher
    for k in range(nodes.size):
        j = nodes[k]
        t = max(tau[j] * scale, floor) + amount
        if t < floor:
            t = floor
        while t > tau_max:
            t *= shrink
        tau[j] = t / scale


@numba.njit(cache=True, nogil=True)
def deposit_except(pher, nodes, skip, amount, floor, tau_max, shrink):
    """:func:`deposit` on the distinct ``nodes`` that are not in ``skip``, in ascending order.

    The cells of ``numpy.setdiff1d(nodes, skip)`` (eq. 11's worst path without the
    best path's cells), by a merge of the two sorted arrays.
    """
    a = np.sort(nodes)
    b = np.sort(skip)
    keep = np.empty(a.size, dtype=np.int64)
    n = 0
    j = 0
    for i in range(a.size):
        x = a[i]
        if i > 0 and x == a[i - 1]:
            continue
        while j < b.size and b[j] < x:
            j += 1
        if j < b.size and b[j] == x:
            continue
        keep[n] = x
        n += 1
    deposit(pher, keep[:n], amount, floor, tau_max, shrink)


@numba.njit(cache=True, nogil=True)
def clamp(pher, nodes, lo, hi):
    """Clip τ on ``nodes`` to [lo, hi]."""
    tau, scale = pher
    for k in range(nodes.size):
        j = nodes[k]
        t = min(max(tau[j] * scale, lo), hi)
        tau[j] = t / scale


# ------------------------------------------------------------- local search
@numba.njit(cache=True, nogil=True)
def _move_index(v, ndim):
    """Index in :func:`graph.moves` of the unit move ``v`` (entries in -1, 0, 1)."""
    code = 0
    for k in range(ndim):
        code = code * 3 + (v[k] + 1)
    centre = (3 ** ndim - 1) // 2
    return code if code < centre else code - 1


@numba.njit(cache=True, nogil=True)
def _line_cell(ca, cb, n, t, out):
    """Write cell ``t`` of the ``n``-step grid line from ``ca`` to ``cb`` into ``out``."""
    for k in range(ca.size):
        out[k] = ca[k] + int(np.floor((cb[k] - ca[k]) * t / n + 0.5))


@numba.njit(cache=True, nogil=True)
def line_moves(g, a, ca, cb, out, step):
    """Grid line from flat index ``a`` at cell ``ca`` to cell ``cb``: store its moves in ``out``.

    The line takes ``n = max_k |cb_k - ca_k|`` steps; cell t is ``ca`` plus the
    rounded straight-line increment t/n of the way (:func:`_line_cell`). Each
    move is checked against the allowed-move masks: first the first move and
    every (n // 8)-th after it (a blocked line mostly leaves its cell into an
    obstacle or crosses one many moves thick, and the local search tries thousands
    of lines per path), then all of them in order, summing the cost. ``step`` is
    (2, ndim) int64 scratch. Returns (number of moves, cost [m]), or (-1, inf) if
    a move is not allowed.
    """
    mask, costs, strides = g.mask, g.costs, g.strides
    ndim = strides.size
    prev, cur = step[0], step[1]
    n = 0
    for k in range(ndim):
        n = max(n, abs(cb[k] - ca[k]))
    stride = n // 8
    for t in range(1, n + 1, stride if stride > 1 else n + 1):
        _line_cell(ca, cb, n, t - 1, prev)
        _line_cell(ca, cb, n, t, cur)
        flat = a
        for k in range(ndim):
            flat += (prev[k] - ca[k]) * strides[k]
            cur[k] -= prev[k]
        if not (mask[flat] >> _move_index(cur, ndim)) & 1:
            return -1, np.inf
    for k in range(ndim):
        prev[k] = ca[k]
    flat = a
    cost = 0.0
    for t in range(1, n + 1):
        _line_cell(ca, cb, n, t, cur)
        for k in range(ndim):
            cur[k], prev[k] = cur[k] - prev[k], cur[k]     # the move, the new cell
        m = _move_index(cur, ndim)
        if not (mask[flat] >> m) & 1:
            return -1, np.inf
        out[t - 1] = m
        cost += costs[m]
        for k in range(ndim):
            flat += cur[k] * strides[k]
    return n, cost


@numba.njit(cache=True, nogil=True)
def straighten(g, path, window, stop):
    """Local search: replace sub-paths by shorter free grid lines (farthest first).

    From each node, the nodes up to ``window`` ahead are tried, farthest first;
    the search polls ``stop`` and returns what it has when the flag is raised.
    Returns (path, length [m]).
    """
    deltas, costs = g.deltas, g.costs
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
    ndim = g.strides.size
    coords = np.empty((n, ndim), dtype=np.int64)
    step = np.empty((2, ndim), dtype=np.int64)
    for i in range(n):
        unravel(path[i], g.strides, coords[i])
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
            # No line is shorter than the octile distance: skip those that cannot win,
            # among them every stretch of the path that is already octile-short (in 2D
            # a line costs exactly the octile distance). A line's cost is a sum of at
            # most `window` float costs, exact to (window + 3) ulp of it: 1e-12 of the
            # length is far above that, so no line that would win is skipped.
            if g.res * octile(coords[i], coords[k]) > old - 1e-9 + 1e-12 * old:
                continue
            cnt, c = line_moves(g, path[i], coords[i], coords[k], buf, step)
            if cnt > 0 and c < old - 1e-9:
                jump = k
                jump_cost = c
                n_best = cnt
                best_moves[:cnt] = buf[:cnt]
                break
        if n_best > 0:
            if n_out + n_best > out.size:
                out = grow(out, n_out + n_best)
            cur = path[i]
            for q in range(n_best):
                cur += deltas[best_moves[q]]
                out[n_out] = cur
                n_out += 1
        else:
            if n_out + 1 > out.size:
                out = grow(out, n_out + 1)
            out[n_out] = path[jump]
            n_out += 1
        total += jump_cost
        i = jump
    return out[:n_out].copy(), total


# ------------------------------------------------------------ smoothing's grid test
@numba.njit(cache=True, nogil=True)
def _clearance(raw, rows, shape, origin, res, reach, p, u, radius, cell, cap):
    """Clearance of point ``p`` [m] among the voxels near it, and how far ahead is free.

    Returns (D, s): D the distance [m] from ``p`` to the nearest obstacle voxel (a
    box of side res), exact up to ``cap``; s [m] the distance along the unit
    direction ``u`` at which ``p`` enters the first voxel box grown by ``radius``
    on every side (0 if it is in one, inf if none): before it the robot's ball
    touches no voxel. Only the voxels within ``reach`` cells (L∞) of ``cell``
    (``p``'s cell) are scanned; a voxel farther out is at least reach·res away.
    ``rows`` counts the voxels along the last axis (prefix sums, one more entry
    per row than ``raw``), so rows of the window without any are skipped.
    """
    ndim = p.size
    last = ndim - 1
    n_last = shape[last]
    lo = np.empty(ndim, dtype=np.int64)
    hi = np.empty(ndim, dtype=np.int64)
    for k in range(ndim):
        lo[k] = max(cell[k] - reach, 0)
        hi[k] = min(cell[k] + reach, shape[k] - 1)
    best = cap * cap
    entry = np.inf
    idx = lo.copy()
    while True:
        row = 0
        for k in range(last):
            row = row * shape[k] + idx[k]
        if rows[row * (n_last + 1) + hi[last] + 1] > rows[row * (n_last + 1) + lo[last]]:
            for j in range(lo[last], hi[last] + 1):
                if not raw[row * n_last + j]:
                    continue
                idx[last] = j
                d2 = 0.0
                t_in, t_out = 0.0, np.inf
                for k in range(ndim):
                    low = origin[k] + idx[k] * res
                    gap = max(low - p[k], p[k] - low - res, 0.0)
                    d2 += gap * gap
                    # Slab of the grown box along axis k, met by the ray p + s u.
                    a_k, b_k = low - radius - p[k], low + res + radius - p[k]
                    if abs(u[k]) < 1e-12:
                        if a_k > 0.0 or b_k < 0.0:
                            t_in = np.inf
                    else:
                        t1, t2 = a_k / u[k], b_k / u[k]
                        t_in = max(t_in, min(t1, t2))
                        t_out = min(t_out, max(t1, t2))
                if d2 < best:
                    best = d2
                if t_in <= t_out and t_in < entry:
                    entry = t_in
        k = last - 1                          # odometer over the window's rows
        while k >= 0:
            idx[k] += 1
            if idx[k] <= hi[k]:
                break
            idx[k] = lo[k]
            k -= 1
        if k < 0:
            break
    return np.sqrt(best), entry


@numba.njit(cache=True, nogil=True)
def clear_segment(raw, rows, near, shape, origin, res, radius, tol, a, b):
    """Return True if every point of segment ``a``-``b`` [m] is > ``radius`` from all voxels.

    Traced from point to point. At a point of clearance D > radius the ball of
    radius D - radius is free; and the segment is free up to where it enters the
    first voxel box grown by ``radius`` (:func:`_clearance`); the next point is
    the farther of the two. D is ``near`` (a lower bound per cell [m]) where that
    is large, else exact. A point with D <= radius + ``tol`` [m] where the grown
    boxes give no step ends the trace with False: it collides, or it grazes a
    corner so closely that the segment is not worth settling (conservative); so
    does an endpoint outside the grid (as for fcl). ``raw`` and ``near`` are
    C-ordered flat arrays of a grid of ``shape`` at ``origin``, ``rows`` as in
    :func:`_clearance`.
    """
    ndim = a.size
    length = 0.0
    for k in range(ndim):
        top = origin[k] + shape[k] * res + 1e-9
        if min(a[k], b[k]) < origin[k] - 1e-9 or max(a[k], b[k]) > top:
            return False
        length += (b[k] - a[k]) ** 2
    length = np.sqrt(length)
    reach = int(np.ceil(radius / res)) + 2
    cap = reach * res                         # exact clearances reach this far
    p = np.empty(ndim)
    u = np.zeros(ndim)
    if length > 0.0:
        for k in range(ndim):
            u[k] = (b[k] - a[k]) / length
    cell = np.empty(ndim, dtype=np.int64)
    t = 0.0
    while True:
        flat = 0
        off2 = 0.0
        for k in range(ndim):
            p[k] = a[k] + t * u[k]
            i = int(np.floor((p[k] - origin[k]) / res))
            i = min(max(i, 0), shape[k] - 1)
            cell[k] = i
            flat = flat * shape[k] + i
            c = origin[k] + (i + 0.5) * res - p[k]
            off2 += c * c
        # near bounds the clearance of the cell's centre; p is off2 ** 0.5 from it.
        step = near[flat] - np.sqrt(off2) - radius
        if step < cap - radius:
            clear, entry = _clearance(raw, rows, shape, origin, res, reach, p, u, radius, cell,
                                      cap)
            if clear <= radius:
                return False
            # Voxels outside the window are >= cap away: a step below cap - radius
            # cannot reach them.
            step = max(clear - radius, min(entry, cap - radius) * (1.0 - 1e-9))
            if step <= tol:
                return False
        if t >= length:
            return True
        t = min(t + step, length)


#: :func:`random_shortcuts` stopped because its draws ran out (or ``stop`` was reached).
SHORTCUTS_DONE = 0
#: :func:`random_shortcuts` stopped because the path has fewer than 3 points.
SHORTCUTS_FEW = 1
#: :func:`random_shortcuts` stopped at a try whose length test is within rounding of its
#: limit, or whose segment test is unsure: the caller decides that try (with
#: ``math.dist`` and fcl), as the Python pass does.
SHORTCUTS_ASK = 2
#: Relative margin of a length test left to the caller (naive sqrt vs ``math.dist``) [-].
ASK_MARGIN = 1e-12


@numba.njit(cache=True, nogil=True)
def random_shortcuts(pts, draws, start, stop, test):
    """Run the smoother's random shortcut tries ``draws[start:stop]`` on ``pts`` [m].

    The same steps as ``smoothing._try_shortcut`` (two segments and a point on each
    from a row ``(u, v, ti, tj)`` of ``draws``; the joining segment replaces what lies
    between when it is shorter and :func:`segment_verdict` on ``test`` (a
    :class:`SegmentArrays`) finds it free), compiled. Returns ``(pts, k, why)``: the path
    after the tries before ``k`` and why it stopped (:data:`SHORTCUTS_DONE`,
    :data:`SHORTCUTS_FEW`, or :data:`SHORTCUTS_ASK`: try ``k``'s length test is too close
    to call here, within :data:`ASK_MARGIN`, or its segment test is unsure: the caller
    decides that try).
    """
    ndim = pts.shape[1]
    n = pts.shape[0]
    seg = np.empty(max(n - 1, 1))
    cum = np.empty(n)
    _arc(pts, seg, cum)
    a = np.empty(ndim)
    b = np.empty(ndim)
    for k in range(start, stop):
        n = pts.shape[0]
        if n < 3:
            return pts, k, SHORTCUTS_FEW
        u, v, ti, tj = draws[k, 0], draws[k, 1], draws[k, 2], draws[k, 3]
        i, j = int(u * (n - 1)), int(v * (n - 2))
        if j >= i:
            j += 1
        if i > j:
            i, j, ti, tj = j, i, tj, ti
        old = cum[j] - cum[i] - ti * seg[i] + tj * seg[j]
        d2 = 0.0
        for m in range(ndim):
            a[m] = pts[i, m] + ti * (pts[i + 1, m] - pts[i, m])
            b[m] = pts[j, m] + tj * (pts[j + 1, m] - pts[j, m])
            d2 += (b[m] - a[m]) ** 2
        limit = old - 1e-9
        d = np.sqrt(d2)
        if abs(d - limit) <= ASK_MARGIN * max(1.0, abs(limit)):
            return pts, k, SHORTCUTS_ASK
        if d >= limit:
            continue
        verdict = segment_verdict(test, a, b)
        if verdict == SEGMENT_UNSURE:
            return pts, k, SHORTCUTS_ASK
        if verdict == SEGMENT_FREE:
            out = np.empty((i + 3 + n - j - 1, ndim))
            out[:i + 1] = pts[:i + 1]
            out[i + 1] = a
            out[i + 2] = b
            out[i + 3:] = pts[j + 1:]
            pts = out
            seg = np.empty(pts.shape[0] - 1)
            cum = np.empty(pts.shape[0])
            _arc(pts, seg, cum)
    return pts, stop, SHORTCUTS_DONE


@numba.njit(cache=True, nogil=True)
def _arc(pts, seg, cum):
    """Fill the segment lengths ``seg`` [m] and arc lengths ``cum`` [m] of ``pts``."""
    cum[0] = 0.0
    for i in range(pts.shape[0] - 1):
        s = 0.0
        for m in range(pts.shape[1]):
            s += (pts[i + 1, m] - pts[i, m]) ** 2
        seg[i] = np.sqrt(s)
        cum[i + 1] = cum[i] + seg[i]


# ------------------------------------------------------------ smoothing's box test
@numba.njit(cache=True, nogil=True)
def _box_gap2(a, d, t, lo, hi):
    """Squared distance [m²] from the point ``a + t d`` to the box ``lo``-``hi``."""
    s = 0.0
    for k in range(a.size):
        x = a[k] + t * d[k]
        g = max(lo[k] - x, x - hi[k], 0.0)
        s += g * g
    return s


@numba.njit(cache=True, nogil=True)
def segment_box_distance2(a, b, lo, hi, ts):
    """Squared distance [m²] from segment ``a``-``b`` to the axis-aligned box ``lo``-``hi``.

    Exact: with p(t) = a + t (b - a), f(t)² = Σ_k gap_k(p_k(t))² is convex and
    quadratic between the breakpoints where p(t) crosses a face plane; each piece's
    minimiser is found in closed form (clamped to the piece) and f² evaluated there.
    ``ts`` is float64 scratch of at least 2·ndim + 2 entries.
    """
    ndim = a.size
    n = 1
    ts[0] = 0.0
    for k in range(ndim):
        d = b[k] - a[k]
        if d != 0.0:
            for face in (lo[k], hi[k]):
                t = (face - a[k]) / d
                if 0.0 < t < 1.0:
                    ts[n] = t
                    n += 1
    ts[n] = 1.0
    n += 1
    for i in range(1, n):                       # insertion sort: a handful of values
        x = ts[i]
        j = i - 1
        while j >= 0 and ts[j] > x:
            ts[j + 1] = ts[j]
            j -= 1
        ts[j + 1] = x
    dv = np.empty(ndim)
    for k in range(ndim):
        dv[k] = b[k] - a[k]
    best = np.inf
    for i in range(n - 1):
        t0, t1 = ts[i], ts[i + 1]
        tm = 0.5 * (t0 + t1)
        num = 0.0
        den = 0.0
        for k in range(ndim):
            # The axes on which the piece lies outside the slab, and which face is nearer.
            x = a[k] + tm * dv[k]
            if x < lo[k]:
                c = a[k] - lo[k]
            elif x > hi[k]:
                c = a[k] - hi[k]
            else:
                continue
            num += c * dv[k]
            den += dv[k] * dv[k]
        t = t0
        if den > 0.0:
            t = min(max(-num / den, t0), t1)
        best = min(best, _box_gap2(a, dv, t, lo, hi))
    return best


@numba.njit(cache=True, nogil=True)
def boxes_verdict(test, a, b):
    """Segment ``a``-``b`` [m] against the boxes of ``test`` (:class:`SegmentArrays`).

    :data:`SEGMENT_HITS` if an endpoint is outside ``lower``-``upper`` (as fcl's
    checker's bounds) or the segment comes closer than ``radius - tol`` to a box;
    :data:`SEGMENT_UNSURE` if its distance to a box is within ``tol`` of ``radius``
    (fcl decides); else :data:`SEGMENT_FREE`.
    """
    ndim = a.size
    for k in range(ndim):
        lo, hi = test.lower[k], test.upper[k]
        if not (lo <= a[k] <= hi and lo <= b[k] <= hi):   # NaN is outside too
            return SEGMENT_HITS
    reach = test.radius + test.tol
    far2 = reach * reach
    near = max(test.radius - test.tol, 0.0)
    near2 = near * near
    ts = np.empty(2 * ndim + 2)
    unsure = False
    box_lo, box_hi = test.box_lo, test.box_hi
    for j in range(box_lo.shape[0]):
        apart = False
        for k in range(ndim):
            # A gap wider than the reach on one axis: farther than the reach.
            if (min(a[k], b[k]) > box_hi[j, k] + reach
                    or max(a[k], b[k]) < box_lo[j, k] - reach):
                apart = True
                break
        if apart:
            continue
        d2 = segment_box_distance2(a, b, box_lo[j], box_hi[j], ts)
        if d2 < near2:
            return SEGMENT_HITS
        if d2 <= far2:
            unsure = True
    return SEGMENT_UNSURE if unsure else SEGMENT_FREE


@numba.njit(cache=True, nogil=True)
def segment_verdict(test, a, b):
    """Segment ``a``-``b`` [m] under ``test`` (:class:`SegmentArrays`): a SEGMENT_* verdict.

    Voxel tests decide every segment (:func:`clear_segment`, conservative); box tests
    leave the segments within ``tol`` of touching to fcl (:func:`boxes_verdict`).
    """
    if test.kind == TEST_BOXES:
        return boxes_verdict(test, a, b)
    if clear_segment(test.raw, test.rows, test.near, test.shape, test.origin, test.res,
                     test.radius, test.tol, a, b):
        return SEGMENT_FREE
    return SEGMENT_HITS
