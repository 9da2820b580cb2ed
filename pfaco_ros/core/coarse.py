"""Coarse to fine (not in the paper): a coarse colony picks the route, a fine one refines it.

On a fine grid (cells much smaller than the robot) an ant walk costs one step per
cell, and a depth-first ant that enters a side room must exhaust it before it
backs out, so the colony's work grows with the map, not with the route. With
``Settings.coarse_cell`` > 0 the planner therefore runs

1. the colony on a coarse grid of blocks of ``f`` x ``f`` (x ``f``) cells
   (:func:`coarse_world`: a block is free if any of its cells is, so no narrow
   passage closes), which chooses the route (which aisle, which door) at ``1/f``
   of the path length. ``f`` is at most the inflation reach + 1 cells: every
   obstacle, inflated by the robot's radius, is then at least ``2f - 1`` cells
   thick, so a row of its blocks stays blocked and no coarse route passes
   through it (:func:`block_factor`);
2. a colony at full resolution with ``Settings.refine_iterations`` iterations
   inside the corridor of blocks within ``Settings.corridor_cells`` blocks of that
   route (:func:`corridor_world`), so the fine ants' work is sized by the
   corridor, not the map.

Either step falls back to the full-resolution colony when it cannot apply (the
start or goal block is blocked with no free neighbour, or the corridor, widened by
:data:`WIDENING`, does not join start and goal). See docs/algorithm.md.
"""

from __future__ import annotations

import math
from typing import Optional, Tuple

import numpy as np
from scipy import ndimage

from .world import inflation_reach, World


#: The start-goal distance spans at least this many blocks [-]: a block route is
#: off by up to about a block per turn, which must stay small against the route.
MIN_ROUTE_BLOCKS = 32


def block_factor(world: World, coarse_cell: float, span: float = math.inf) -> int:
    """Cells per block edge for a coarse cell of about ``coarse_cell`` [m]; < 2 = off.

    Capped at the inflation reach + 1 (the reach as in ``World.from_voxels``: the
    robot's radius in cells, rounded), so inflated obstacles are >= 2f - 1 cells
    thick, and at ``span`` (the start-goal distance [cells]) / MIN_ROUTE_BLOCKS.
    """
    if coarse_cell <= 0.0:
        return 1
    reach = inflation_reach(world.robot_radius, world.resolution)
    f = min(int(math.floor(coarse_cell / world.resolution + 1e-9)), reach + 1)
    return min(f, int(span // MIN_ROUTE_BLOCKS)) if math.isfinite(span) else f


def coarse_world(world: World, f: int) -> World:
    """Return the world in blocks of ``f`` cells per axis; a block is free if any cell is.

    The grid is padded with blocked cells up to a multiple of ``f``; the coarse
    world shares the fine world's origin.
    """
    shape = tuple(-(-n // f) for n in world.shape)
    pad = [(0, c * f - n) for c, n in zip(shape, world.shape)]
    occ = np.pad(world.occupied, pad, constant_values=True)
    split = []
    for c in shape:
        split += [c, f]
    blocks = occ.reshape(split).all(axis=tuple(range(1, 2 * world.ndim, 2)))
    return world.sub_grid(blocks, scale=f, name=f'{world.name} in blocks of {f}')


def free_block(coarse: World, labels: np.ndarray, cell: tuple, f: int,
               label: Optional[int] = None) -> Optional[tuple]:
    """Return the block of fine ``cell``, or its nearest free neighbour (in ``label``)."""
    own = np.asarray(cell) // f
    best, best_d = None, np.inf
    centre = (np.asarray(cell) + 0.5) / f
    for off in np.ndindex(*(3,) * coarse.ndim):
        b = own + np.asarray(off) - 1
        if np.any(b < 0) or np.any(b >= coarse.shape):
            continue
        b = tuple(int(i) for i in b)
        if coarse.occupied[b] or (label is not None and labels[b] != label):
            continue
        d = float(np.linalg.norm(np.asarray(b) + 0.5 - centre))
        if d < best_d:
            best, best_d = b, d
    return best


#: Coarse routes (iteration bests) within this share of the best coarse length join the
#: corridor, so the fine colony still chooses between them: on blocks the lengths are
#: approximate (a block is free if any of its cells is) [-].
ROUTE_SLACK = 0.2
#: At most this many distinct coarse routes make the corridor [-].
MAX_ROUTES = 8
#: Extra corridor widths [blocks] tried in turn when the corridor does not join the ends.
WIDENING = (0, 1, 3)


def alternatives(best_length: float, best_path: np.ndarray, routes) -> np.ndarray:
    """Return the flat cells of the best coarse route and its close alternatives.

    ``routes`` holds (length, path) of every iteration's best ant; the distinct
    ones within :data:`ROUTE_SLACK` of ``best_length``, shortest first, up to
    :data:`MAX_ROUTES` in all, are joined to the best path.
    """
    keep = [best_path]
    seen = {best_path.tobytes()}
    for length, path in sorted(routes, key=lambda r: r[0]):
        if len(keep) >= MAX_ROUTES or length > (1.0 + ROUTE_SLACK) * best_length:
            break
        if path.tobytes() not in seen:
            seen.add(path.tobytes())
            keep.append(path)
    return np.unique(np.concatenate(keep))


def corridor_world(world: World, route: np.ndarray, f: int, width: int,
                   ends: np.ndarray) -> Tuple[World, World, np.ndarray]:
    """Crop the fine world to the blocks within ``width`` blocks of ``route``.

    ``route`` holds coarse cells (N, ndim); ``ends`` fine cells (start, goal) that
    must lie in the crop. Returns the corridor (cells outside it blocked), the
    same crop with only the real obstacles (for the potential field: the
    corridor's edges are no obstacles) and the crop's offset [cells].
    """
    shape = np.asarray(world.shape)
    lo = np.minimum((route.min(axis=0) - width) * f, ends.min(axis=0))
    hi = np.maximum((route.max(axis=0) + width + 1) * f, ends.max(axis=0) + 1)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, shape)
    inside = route_tube(route, f, lo, tuple(hi - lo), width)
    box = tuple(slice(i, j) for i, j in zip(lo, hi))
    name = f'{world.name} corridor'
    return (world.sub_grid(world.occupied[box] | ~inside, lo=lo, name=name),
            world.sub_grid(world.occupied[box], lo=lo, name=name), lo)


def route_tube(route: np.ndarray, f: int, lo: np.ndarray, shape: tuple,
               width: int = 0) -> np.ndarray:
    """Return the cells (bool, ``shape``) of a crop at ``lo`` within ``width`` blocks of a route.

    ``route`` holds coarse cells (N, ndim) of blocks of ``f`` cells; ``width`` 0 gives
    the route's own blocks. A cell is in the tube when its block is within ``width``
    blocks (L∞) of a route block: the route is marked on the blocks that meet the
    crop (and ``width`` more on every side), dilated, and read back per cell.
    """
    lo = np.asarray(lo, dtype=np.int64)
    first = lo // f - width                           # blocks that can reach the crop
    last = (lo + np.asarray(shape) - 1) // f + width
    nd = len(shape)
    route = np.asarray(route, dtype=np.int64).reshape(-1, nd)
    near = route[np.all((route >= first) & (route <= last), axis=1)]
    marks = np.zeros(tuple(last - first + 1), dtype=bool)
    marks[tuple((near - first).T)] = True
    if width > 0:
        marks = ndimage.binary_dilation(marks, np.ones((2 * width + 1,) * nd, bool))
    cells = np.broadcast_to(marks.reshape([k for n in marks.shape for k in (n, 1)]),
                            [k for n in marks.shape for k in (n, f)])
    cells = cells.reshape([n * f for n in marks.shape])      # each block as f^ndim cells
    return cells[tuple(slice(o - b * f, o - b * f + n)
                       for n, o, b in zip(shape, lo, first))].copy()


def joined(world: World, a: tuple, b: tuple) -> bool:
    """Return True if free cells ``a`` and ``b`` of ``world`` are face-connected."""
    labels, _ = ndimage.label(~world.occupied)
    return bool(labels[a] != 0 and labels[a] == labels[b])
