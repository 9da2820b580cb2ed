"""Plan repair: the previous best path re-routed around what now blocks it (an extension).

When the world changes under a flown plan, the previous best path is usually still close
to a good one. A warm replan (:func:`repaired_warm`) starts from it in two steps:

1. :func:`repair_path`: only the stretch that a new obstacle cuts, and the way from the
   vehicle back onto the path, get a new route, by one A* confined to a window around
   them (widened until it succeeds, the whole grid last); the rest of the path is kept.
   This is fast (a few milliseconds), valid at once, and the node publishes it before
   the colony has run an iteration;
2. :func:`tube_shortest_within`: the shortest path within a tube of cells around that repaired
   path (an A* on the tube): near the best of its route, the colony's first best path.

docs/algorithm.md ("Warm start") describes both; neither is in the paper.
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from .astar import astar, tube_shortest as astar_tube
from .colony import WarmStart
from .errors import NoPathError, PlanningError
from .graph import GridGraph
from .settings import Settings

#: How many windows (each twice as wide as the last) a repair tries before A* runs on
#: the whole grid [-].
WINDOW_TRIES = 3


def repair_path(graph: GridGraph, path: np.ndarray, start: int, goal: int, *,
                margin: float, cancel: Optional[Callable[[], bool]] = None
                ) -> Optional[np.ndarray]:
    """Return ``path`` re-routed from ``start`` and around its blocked moves, or None.

    Parameters
    ----------
    graph : GridGraph
        The move graph of the new world.
    path : ndarray of int64, shape (K,)
        The previous best path, padded flat indices of the same grid, ending at ``goal``.
    start, goal : int
        Padded flat indices of the new start and the goal (free, connected).
    margin : float
        The A*'s window holds the cells within this distance [m] (per axis) of the
        start and of the path's nodes from the one nearest the start to the last
        blocked move; it doubles (and grows by a cell) when it holds no route.
    cancel : callable, optional
        Polled by the A*.

    Returns
    -------
    ndarray of int64, shape (L,) or None
        Padded flat indices from ``start`` to ``goal``, every step an allowed move,
        no node twice: the A* path from ``start`` to the first node after the last
        blocked move (to the node nearest the start if none is blocked), then the
        rest of ``path``. None if ``path`` does not end at ``goal`` or no route is found.

    Raises
    ------
    PlanningCancelledError
        ``cancel`` returned True during an A*.
    """
    path = np.asarray(path, dtype=np.int64)
    if path.size == 0 or path[-1] != goal:
        return None
    cells = graph.cells(path)
    s_cell = graph.cells(np.array([start]))[0]
    # Join the path where it passes nearest the vehicle (the last such node on ties).
    dist = np.abs(cells - s_cell).max(axis=1)
    j = int(path.size - 1 - np.argmin(dist[::-1]))
    bad = np.flatnonzero(~graph.allowed_moves(path[j:])) + j
    r = int(bad[-1]) + 1 if bad.size else j
    if path[r] == start:
        return _without_loops(path[r:])
    width = int(np.ceil(margin / graph.world.resolution))
    around = np.vstack([s_cell[None], cells[j:r + 1]])
    for _ in range(WINDOW_TRIES):
        head = _astar_within(graph, start, int(path[r]), around, width, cancel)
        if head is not None:
            return _without_loops(np.concatenate([head, path[r + 1:]]))
        width = 2 * width + 1
    try:
        head = astar(graph, start, int(path[r]), cancel=cancel)[0]
    except NoPathError:
        return None
    return _without_loops(np.concatenate([head, path[r + 1:]]))


def tube_shortest_within(graph: GridGraph, path: np.ndarray, *, margin: float,
                         cancel: Optional[Callable[[], bool]] = None) -> np.ndarray:
    """Return the shortest path between the ends of ``path`` within ``margin`` [m] of it.

    :func:`astar.tube_shortest` with the margin in cells (at least one). Raises
    ``PlanningCancelledError`` on cancel.
    """
    width = max(int(np.ceil(margin / graph.world.resolution)), 1)
    return astar_tube(graph, path, width=width, cancel=cancel)


def repaired_warm(graph: GridGraph, warm: WarmStart, start: int, goal: int,
                  settings: Settings, *, cancel: Optional[Callable[[], bool]] = None,
                  first: Optional[Callable[[np.ndarray], None]] = None) -> WarmStart:
    """Return ``warm`` with its best path repaired for this start and world.

    ``first`` is called with the repaired path (:func:`repair_path`) before the tube
    search (:func:`tube_shortest_within`) that gives the returned best path. Returns ``warm``
    itself when ``settings.warm_repair`` is off or it is of another grid, and ``warm``
    without a best path when no repair is found or the run is cancelled (the colony
    then starts from the pheromone only, or stops at once).
    """
    if not settings.warm_repair or warm.pheromone.shape != graph.mask.shape:
        return warm
    margin = settings.warm_repair_margin
    try:
        path = repair_path(graph, warm.best_path, start, goal, margin=margin, cancel=cancel)
        if path is not None:
            if first is not None:
                first(path)
            path = tube_shortest_within(graph, path, margin=margin, cancel=cancel)
    except PlanningError:                     # cancelled: the colony stops at once too
        path = None
    return warm.with_path(np.empty(0, dtype=np.int64) if path is None else path)


def _astar_within(graph: GridGraph, start: int, target: int, cells: np.ndarray, width: int,
                  cancel) -> Optional[np.ndarray]:
    """Run A* from ``start`` to ``target`` near ``cells`` (N, ndim); None if it finds none.

    Near: in the box around ``cells`` grown by ``width`` cells. The search runs on a
    crop of the grid (that box). A path of the crop is a path of the whole grid: every
    cell a move spans lies between its two ends, so inside the crop too, and free.
    """
    world = graph.world
    lo = np.maximum(cells.min(axis=0) - width, 0)
    hi = np.minimum(cells.max(axis=0) + width + 1, world.shape)
    box = tuple(slice(a, b) for a, b in zip(lo, hi))
    sub = GridGraph(world.sub_grid(world.occupied[box], lo=lo))
    ends = graph.cells(np.array([start, target])) - lo
    try:
        nodes, _, _ = astar(sub, sub.flat(ends[0]), sub.flat(ends[1]), cancel=cancel)
    except NoPathError:
        return None
    return graph.flat_indices(sub.cells(nodes) + lo)


def _without_loops(path: np.ndarray) -> np.ndarray:
    """Return ``path`` with every cycle cut out (a node met again resumes from its first visit).

    Each step kept is a step of ``path``, so a path of allowed moves stays one.
    """
    out: list = []
    seen: dict = {}
    for node in path.tolist():
        k = seen.get(node)
        if k is not None:
            for dropped in out[k + 1:]:
                del seen[dropped]
            del out[k + 1:]
        else:
            seen[node] = len(out)
            out.append(node)
    return np.asarray(out, dtype=np.int64)
