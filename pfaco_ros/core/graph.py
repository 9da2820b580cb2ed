"""The move graph shared by A*, ACO and PFACO.

Nodes are free cells; a node connects to each of its ``3^n - 1`` neighbours at
the Euclidean distance between centres, and a move is allowed only if every
cell of the block it spans is free (no corner cutting, the Moving AI rule).

For speed the grid is stored padded with one layer of blocked cells, flattened
in C order, and every free cell carries a bit mask of its allowed moves. The
kernels then follow a move by adding ``deltas[m]`` to a flat index, with no
bounds checks.
"""

from __future__ import annotations

import itertools
from typing import Sequence

import numpy as np

from . import _kernels as kn
from .polyline import path_length
from .world import World


def moves(ndim: int) -> np.ndarray:
    """Return the ``3^ndim - 1`` unit moves, shape (M, ndim), of int64."""
    out = [v for v in itertools.product((-1, 0, 1), repeat=ndim) if any(v)]
    return np.array(out, dtype=np.int64)


class GridGraph:
    """A world's free cells and allowed moves, ready for the kernels.

    Attributes
    ----------
    world : World
        The world this graph was built from.
    shape : tuple of int
        Padded grid shape (each axis + 2).
    strides : ndarray of int64, shape (ndim,)
        Flat index step per axis of the padded grid.
    move_vecs : ndarray of int64, shape (M, ndim)
        Moves in cells.
    deltas : ndarray of int64, shape (M,)
        Flat index offset of each move.
    costs : ndarray of float64, shape (M,)
        Length of each move [m].
    unit : ndarray of float64, shape (M, ndim)
        Unit direction of each move.
    mask : ndarray of uint32, shape (prod(shape),)
        Bit ``m`` set where move ``m`` is allowed from that cell.
    """

    def __init__(self, world: World):
        self.world = world
        ndim = world.ndim
        self.ndim = ndim
        free = np.zeros(tuple(n + 2 for n in world.shape), dtype=bool)
        free[tuple(slice(1, -1) for _ in range(ndim))] = ~world.occupied
        self.shape = free.shape
        strides = np.ones(ndim, dtype=np.int64)
        for axis in range(ndim - 2, -1, -1):
            strides[axis] = strides[axis + 1] * self.shape[axis + 1]
        self.strides = strides
        self.move_vecs = moves(ndim)
        self.deltas = self.move_vecs @ strides
        lengths = np.sqrt((self.move_vecs ** 2).sum(axis=1).astype(float))
        self.costs = lengths * world.resolution
        self.unit = self.move_vecs / lengths[:, None]
        self.mask = _move_masks(free.reshape(-1), self.move_vecs, strides)

    # ------------------------------------------------------------ conversion
    def flat(self, cell: Sequence[int]) -> int:
        """Return the padded flat index of an (unpadded) cell index."""
        return int(np.dot(np.asarray(cell, dtype=np.int64) + 1, self.strides))

    def flat_indices(self, cells: np.ndarray) -> np.ndarray:
        """Return the padded flat indices (N,) of unpadded cell indices (N, ndim)."""
        return (np.asarray(cells, dtype=np.int64) + 1) @ self.strides

    def cells(self, flat: np.ndarray) -> np.ndarray:
        """Return unpadded cell indices, shape (N, ndim), of padded flat indices."""
        idx = np.array(np.unravel_index(np.asarray(flat, dtype=np.int64), self.shape)).T
        return idx - 1

    def points(self, flat: np.ndarray) -> np.ndarray:
        """Return cell centres [m], shape (N, ndim), of padded flat indices."""
        return self.world.points_of(self.cells(flat))

    def path_length(self, flat: np.ndarray) -> float:
        """Return the length [m] of a path of padded flat indices."""
        return path_length(self.points(flat))

    def is_valid_path(self, flat: np.ndarray) -> bool:
        """Return True if consecutive nodes of ``flat`` are joined by allowed moves."""
        flat = np.asarray(flat, dtype=np.int64)
        if flat.size == 0:
            return False
        for a, b in zip(flat[:-1], flat[1:]):
            hit = np.nonzero(self.deltas == b - a)[0]
            if hit.size != 1 or not (int(self.mask[a]) >> int(hit[0])) & 1:
                return False
        return True


def _move_masks(free: np.ndarray, move_vecs: np.ndarray, strides: np.ndarray) -> np.ndarray:
    """Bit masks of allowed moves for every cell of a padded flat grid.

    A move ``v`` is allowed from ``c`` when every cell ``c + e`` of the block it
    spans (``e_k`` in ``{0, v_k}``) is free. Each cell's ``3^ndim`` neighbourhood is
    held as bits (bit ``sum_k (d_k + 1) 3^k`` for the offset ``d``, the last axis
    weighing most) and a move is allowed when its block's bits are all set; the
    neighbourhood of the next flat cell is this one's shifted by one plane plus the
    plane that enters (see :func:`_kernels.move_masks`), so no per-move array of the
    grid's size is made.
    """
    n = free.size
    ndim = strides.size
    mask = np.zeros(n, dtype=np.uint32)
    pad = int(np.abs(strides).sum())
    # Cells within ``pad`` of either end are in the blocked border: skip them.
    offsets = np.array(list(itertools.product((-1, 0, 1), repeat=ndim)), dtype=np.int64)
    bit_of = ((offsets + 1) * 3 ** np.arange(ndim)).sum(axis=1)
    flat = np.empty(3 ** ndim, dtype=np.int64)
    flat[bit_of] = offsets @ strides               # flat offset of each bit
    blocks = np.zeros(len(move_vecs), dtype=np.int64)
    for m, vec in enumerate(move_vecs):
        for sub in itertools.product((0, 1), repeat=ndim):
            e = np.asarray(sub) * vec
            blocks[m] |= 1 << int(((e + 1) * 3 ** np.arange(ndim)).sum())
    kn.move_masks(free, flat, blocks, pad, n - pad, mask)
    return mask
