"""Optimal reference planner: A* on the same move graph as the colony.

Same moves, costs and corner rule as :mod:`pfaco_ros.core.graph`, with the
octile distance (:func:`_kernels.octile`) as an admissible, consistent heuristic. It is the
baseline of every benchmark and the oracle of the tests.
"""

from __future__ import annotations

from contextlib import nullcontext
from typing import Callable, Optional

import numba
import numpy as np

from ._kernels import octile, unravel
from .errors import NoPathError, PlanningCancelledError, PlanningTimeoutError
from .graph import GridGraph
from .stopping import StopFlag

#: ``inside`` of the whole grid.
_NO_CELLS = np.empty(0, dtype=np.int64)
#: Tube cells are marked in the box around the path when the box holds at most this many
#: times the cells the tube can hold (K nodes x (2w + 1)^ndim) [-]: beyond, sorting them is
#: cheaper than the box (tube_cells).
_BOX_FACTOR = 4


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
def _slot(node, inside):
    """Return the work-array slot of padded flat ``node`` (-1: not a cell of ``inside``).

    On the whole grid (``inside`` empty) the node itself, else its place in the sorted
    ``inside``.
    """
    if inside.size == 0:
        return node
    i = np.searchsorted(inside, node)
    if i < inside.size and inside[i] == node:
        return i
    return -1


@numba.njit(cache=True, nogil=True)
def _astar(mask, deltas, costs, strides, start, goal, res, stop, inside):
    # ``inside`` (sorted padded flat indices) confines the search to those cells, with
    # work arrays of their number, not the grid's; empty: the whole grid.
    n = mask.size if inside.size == 0 else inside.size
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
    s_slot, g_slot = _slot(start, inside), _slot(goal, inside)
    if s_slot < 0 or g_slot < 0:
        return np.empty(0, dtype=np.int64), np.inf, 0
    g[s_slot] = 0.0
    unravel(start, strides, cc)
    hf, hn, size = _heap_push(hf, hn, 0, octile(cc, gc) * res, start)
    expanded = 0
    nm = deltas.size
    if stop[0]:
        size = 0
    while size > 0:
        f, cur, size = _heap_pop(hf, hn, size)
        c_slot = _slot(cur, inside)
        if closed[c_slot]:
            continue
        closed[c_slot] = 1
        expanded += 1
        if cur == goal:
            break
        if (expanded & 4095) == 0 and stop[0]:
            break
        m_bits = mask[cur]
        gcur = g[c_slot]
        for m in range(nm):
            if not (m_bits >> m) & 1:
                continue
            nb = cur + deltas[m]
            k = _slot(nb, inside)
            if k < 0 or closed[k]:
                continue
            ng = gcur + costs[m]
            if ng < g[k] - 1e-12:
                g[k] = ng
                parent[k] = m
                unravel(nb, strides, cc)
                hf, hn, size = _heap_push(hf, hn, size, ng + octile(cc, gc) * res, nb)
    if not closed[g_slot]:
        return np.empty(0, dtype=np.int64), np.inf, expanded
    count = 1
    node = goal
    while node != start:
        node -= deltas[parent[_slot(node, inside)]]
        count += 1
    path = np.empty(count, dtype=np.int64)
    node = goal
    for i in range(count - 1, -1, -1):
        path[i] = node
        if i > 0:
            node -= deltas[parent[_slot(node, inside)]]
    return path, g[g_slot], expanded


def astar(graph: GridGraph, start: int, goal: int, *,
          cancel: Optional[Callable[[], bool]] = None, time_budget: float = 0.0,
          inside: Optional[np.ndarray] = None, stop: Optional[StopFlag] = None):
    """Shortest path between two free padded flat indices.

    ``cancel`` (polled every few milliseconds) and ``time_budget`` [s] stop the
    search early with :class:`PlanningCancelledError` / :class:`PlanningTimeoutError`.
    ``inside`` (sorted unique padded flat indices, e.g. :func:`tube_cells`) confines
    the path to those cells; its work arrays are then of their number, not the grid's.
    ``stop``, an open :class:`StopFlag` (a plan's, shared by its runs), replaces
    ``cancel`` and ``time_budget``.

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
    own = StopFlag(cancel, time_budget) if stop is None else nullcontext(stop)
    with own as stop:
        stop.check()
        path, length, expanded = _astar(graph.mask, graph.deltas, graph.costs, graph.strides,
                                        np.int64(start), np.int64(goal),
                                        float(graph.world.resolution), stop.flag,
                                        _NO_CELLS if inside is None else
                                        np.asarray(inside, dtype=np.int64))
    if stop.reason == 'cancel' and path.size == 0:
        raise PlanningCancelledError(f'A* cancelled after {expanded} cells')
    if stop.reason == 'timeout' and path.size == 0:
        raise PlanningTimeoutError(f'A* ran out of its {time_budget} s budget after '
                                   f'{expanded} cells')
    if path.size == 0:
        raise NoPathError('no collision-free path connects start and goal '
                          f'({expanded} cells searched)')
    return path, float(length), int(expanded)


def tube_cells(graph: GridGraph, path: np.ndarray, width: int) -> np.ndarray:
    """Return the cells within ``width`` cells (per axis) of a node of ``path``.

    Parameters
    ----------
    path : ndarray of int64, shape (K,)
        Padded flat indices.
    width : int
        Half-width of the tube [cells], >= 0.

    Returns
    -------
    ndarray of int64
        Sorted unique padded flat indices, inside the grid (``astar``'s ``inside``).
        The box around each node is grown one axis at a time over the distinct cells
        so far, so the work follows the tube's size, not the path's bounding box.
    """
    flat = np.unique(np.asarray(path, dtype=np.int64))
    top = np.asarray(graph.world.shape) - 1
    if flat.size == 0:
        return flat
    cells = graph.cells(flat)
    lo = np.maximum(cells.min(axis=0) - width, 0)
    hi = np.minimum(cells.max(axis=0) + width, top) + 1
    # Where the path's box grown by the width is not much larger than the tube can be
    # (a 2D map, a short path), marking cells in that box and growing the marks one
    # axis at a time (a running window sum) costs the box's size once; np.unique over
    # the repeated cells sorts (2w + 1) copies of the tube per axis. A long diagonal
    # path in 3D keeps the sort: its box would be millions of cells.
    if int(np.prod(hi - lo)) <= _BOX_FACTOR * flat.size * (2 * width + 1) ** graph.ndim:
        marks = np.zeros(tuple(hi - lo), dtype=bool)
        marks[tuple((cells - lo).T)] = True
        for axis in range(graph.ndim):
            marks = _grown(marks, axis, width)
        return graph.flat_indices(np.argwhere(marks) + lo)
    offsets = np.arange(-width, width + 1)
    for axis in range(graph.ndim):
        cells = np.repeat(graph.cells(flat), offsets.size, axis=0)
        cells[:, axis] = np.clip(cells[:, axis] + np.tile(offsets, flat.size), 0, top[axis])
        flat = np.unique(graph.flat_indices(cells))
    return flat


def _grown(marks: np.ndarray, axis: int, width: int) -> np.ndarray:
    """Return ``marks`` with every cell within ``width`` cells along ``axis`` of a mark set."""
    counts = np.cumsum(marks, axis=axis, dtype=np.int32)
    n = marks.shape[axis]
    pad = [(0, 0)] * marks.ndim
    pad[axis] = (1, 0)
    counts = np.pad(counts, pad)                     # counts[i] = marks before i
    idx = np.arange(n)
    upper = np.take(counts, np.minimum(idx + width + 1, n), axis=axis)
    lower = np.take(counts, np.maximum(idx - width, 0), axis=axis)
    return upper > lower


def tube_shortest(graph: GridGraph, path: np.ndarray, *, width: int,
                  cancel: Optional[Callable[[], bool]] = None,
                  time_budget: float = 0.0, stop: Optional[StopFlag] = None) -> np.ndarray:
    """Return the shortest path between the ends of ``path`` within ``width`` cells of it.

    ``path`` (padded flat indices, allowed moves) lies in its own tube
    (:func:`tube_cells`), so there is always one: at worst as long as ``path``.
    Raises ``PlanningCancelledError`` on cancel, ``PlanningTimeoutError`` after
    ``time_budget`` [s] (0: no limit), or when ``stop`` (as in :func:`astar`) is raised.
    """
    path = np.asarray(path, dtype=np.int64)
    if path.size < 3:
        return path.copy()
    try:
        nodes, _, _ = astar(graph, int(path[0]), int(path[-1]), cancel=cancel,
                            time_budget=time_budget, inside=tube_cells(graph, path, width),
                            stop=stop)
    except NoPathError:                   # not a path of allowed moves: keep it
        return path.copy()
    return nodes
