"""Optimal reference planner: A* on the same move graph as the colony.

Same moves, costs and corner rule as :mod:`pfaco_ros.core.graph`, with the
octile distance (:func:`_kernels.octile`) as an admissible, consistent heuristic. It is the
baseline of every benchmark and the oracle of the tests.
"""

from __future__ import annotations

from typing import Callable, Optional

import numba
import numpy as np

from ._kernels import octile, unravel
from .errors import NoPathError, PlanningCancelledError, PlanningTimeoutError
from .graph import GridGraph
from .stopping import StopFlag


@numba.njit(cache=True, nogil=True)
def _heap_push(hf, hn, size, f, node):
    if size == hf.size:
        nf = np.empty(hf.size * 2, dtype=hf.dtype)
        nn = np.empty(hn.size * 2, dtype=hn.dtype)
        nf[:size] = hf[:size]
        nn[:size] = hn[:size]
        hf, hn = nf, nn
    i = size
    hf[i] = f
    hn[i] = node
    while i > 0:
        p = (i - 1) >> 1
        if hf[p] <= hf[i]:
            break
        hf[p], hf[i] = hf[i], hf[p]
        hn[p], hn[i] = hn[i], hn[p]
        i = p
    return hf, hn, size + 1


@numba.njit(cache=True, nogil=True)
def _heap_pop(hf, hn, size):
    f = hf[0]
    node = hn[0]
    size -= 1
    hf[0] = hf[size]
    hn[0] = hn[size]
    i = 0
    while True:
        lft = 2 * i + 1
        if lft >= size:
            break
        c = lft
        if lft + 1 < size and hf[lft + 1] < hf[lft]:
            c = lft + 1
        if hf[i] <= hf[c]:
            break
        hf[c], hf[i] = hf[i], hf[c]
        hn[c], hn[i] = hn[i], hn[c]
        i = c
    return f, node, size


@numba.njit(cache=True, nogil=True)
def _astar(mask, deltas, costs, strides, start, goal, res, stop):
    n = mask.size
    g = np.full(n, np.inf)
    # The move into each cell (int8: 26 moves at most), not its parent's index:
    # 1 byte a cell instead of 8.
    parent = np.full(n, -1, dtype=np.int8)
    closed = np.zeros(n, dtype=np.uint8)
    hf = np.empty(1024, dtype=np.float64)
    hn = np.empty(1024, dtype=np.int64)
    ndim = strides.size
    gc = np.empty(ndim, dtype=np.int64)
    cc = np.empty(ndim, dtype=np.int64)
    unravel(goal, strides, gc)
    g[start] = 0.0
    unravel(start, strides, cc)
    hf, hn, size = _heap_push(hf, hn, 0, octile(cc, gc) * res, start)
    expanded = 0
    nm = deltas.size
    if stop[0]:
        size = 0
    while size > 0:
        f, cur, size = _heap_pop(hf, hn, size)
        if closed[cur]:
            continue
        closed[cur] = 1
        expanded += 1
        if cur == goal:
            break
        if (expanded & 4095) == 0 and stop[0]:
            break
        m_bits = mask[cur]
        gcur = g[cur]
        for m in range(nm):
            if not (m_bits >> m) & 1:
                continue
            nb = cur + deltas[m]
            if closed[nb]:
                continue
            ng = gcur + costs[m]
            if ng < g[nb] - 1e-12:
                g[nb] = ng
                parent[nb] = m
                unravel(nb, strides, cc)
                hf, hn, size = _heap_push(hf, hn, size, ng + octile(cc, gc) * res, nb)
    if not closed[goal]:
        return np.empty(0, dtype=np.int64), np.inf, expanded
    count = 1
    node = goal
    while node != start:
        node -= deltas[parent[node]]
        count += 1
    path = np.empty(count, dtype=np.int64)
    node = goal
    for i in range(count - 1, -1, -1):
        path[i] = node
        if i > 0:
            node -= deltas[parent[node]]
    return path, g[goal], expanded


def astar(graph: GridGraph, start: int, goal: int, *,
          cancel: Optional[Callable[[], bool]] = None, time_budget: float = 0.0):
    """Shortest path between two free padded flat indices.

    ``cancel`` (polled every few milliseconds) and ``time_budget`` [s] stop the
    search early with :class:`PlanningCancelledError` / :class:`PlanningTimeoutError`.

    Returns
    -------
    path : ndarray of int64, shape (N,)
        Padded flat indices from ``start`` to ``goal``.
    length : float
        Path length [m].
    expanded : int
        Nodes expanded.

    Raises
    ------
    NoPathError
        If the goal cannot be reached.
    """
    with StopFlag(cancel, time_budget) as stop:
        path, length, expanded = _astar(graph.mask, graph.deltas, graph.costs, graph.strides,
                                        np.int64(start), np.int64(goal),
                                        float(graph.world.resolution), stop.flag)
    if stop.reason == 'cancel' and path.size == 0:
        raise PlanningCancelledError(f'A* cancelled after {expanded} cells')
    if stop.reason == 'timeout' and path.size == 0:
        raise PlanningTimeoutError(f'A* ran out of its {time_budget} s budget after '
                                   f'{expanded} cells')
    if path.size == 0:
        raise NoPathError('no collision-free path connects start and goal '
                          f'({expanded} cells searched)')
    return path, float(length), int(expanded)
