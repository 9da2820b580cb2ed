"""Artificial potential field (section IV): attraction eq. (5), FIRAS repulsion eq. (6).

The field is computed once per world and goal, vectorised over all cells. The
distance ρ(q) from a cell centre to the nearest obstacle comes from a Euclidean
distance transform of the inflated occupancy grid, so the robot's clearance is
part of the threat, and its gradient gives the direction away from it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional, Tuple

import numpy as np
from scipy import ndimage

from .world import World


@dataclass(frozen=True, eq=False)
class PotentialField:
    """The field of one world and goal.

    Attributes
    ----------
    clearance : ndarray of float32, shape world.shape
        ρ(q): distance from each cell centre to the nearest occupied cell [m]
        (``inf`` in a world with no obstacle).
    direction : ndarray of float32, shape world.shape + (ndim,)
        Unit vector of the resultant force F_att + F_rep (zero where it vanishes).
    """

    clearance: np.ndarray
    direction: np.ndarray
    goal: np.ndarray
    xi_att: float
    eta_rep: float
    repulsion_range: float

    def repulsive_potential(self, rho: np.ndarray) -> np.ndarray:
        """Eq. (6): FIRAS potential U_rep for clearances ``rho`` [m]."""
        return repulsive_potential(rho, self.eta_rep, self.repulsion_range)


def attractive_potential(points: np.ndarray, goal: np.ndarray, xi: float) -> np.ndarray:
    """Eq. (5): U_att(q) = ½ ξ ρ_g(q)², ρ_g the distance to the goal [m]."""
    d = np.asarray(points, float) - np.asarray(goal, float)
    return 0.5 * xi * np.einsum('...i,...i->...', d, d)


def repulsive_potential(rho: np.ndarray, eta: float, rho0: float) -> np.ndarray:
    """Eq. (6): U_rep = ½ η (1/ρ − 1/ρ0)² within ρ0 of an obstacle, else 0."""
    rho = np.asarray(rho, dtype=float)
    with np.errstate(divide='ignore', invalid='ignore'):
        u = 0.5 * eta * (1.0 / rho - 1.0 / rho0) ** 2
    return np.where(rho <= rho0, u, 0.0)


def repulsive_force_magnitude(rho: np.ndarray, eta: float, rho0: float) -> np.ndarray:
    """|F_rep| = −dU_rep/dρ = η (1/ρ − 1/ρ0) / ρ² within ρ0, else 0."""
    rho = np.asarray(rho, dtype=float)
    with np.errstate(divide='ignore', invalid='ignore'):
        f = eta * (1.0 / rho - 1.0 / rho0) / rho ** 2
    return np.where(rho <= rho0, f, 0.0)


def repulsion_vectors(world: World, *, eta_rep: float, repulsion_range: float):
    """Goal-independent part of the field: ρ(q) and F_rep at every cell centre.

    Returns
    -------
    clearance : ndarray of float32, shape world.shape
        ρ(q) [m] (``inf`` in a world with no obstacle).
    force : ndarray of float32, shape world.shape + (ndim,)
        F_rep = −∇U_rep = |F_rep| ∇ρ, zero beyond ρ0 and inside obstacles.
    """
    res = world.resolution
    if world.occupied.any():
        rho = ndimage.distance_transform_edt(~world.occupied, sampling=res).astype(np.float32)
    else:
        rho = np.full(world.shape, np.inf, dtype=np.float32)
    mag = repulsive_force_magnitude(rho, eta_rep, repulsion_range).astype(np.float32)
    mag[world.occupied] = 0.0          # no force inside obstacles (ρ = 0 there)
    force = np.zeros(world.shape + (world.ndim,), dtype=np.float32)
    if not np.any(mag):
        return rho, force
    finite_rho = np.where(np.isfinite(rho), rho, 0.0)
    for axis in range(world.ndim):
        if world.shape[axis] > 1:
            force[..., axis] = mag * np.gradient(finite_rho, res, axis=axis)
    return rho, force


#: Cells per slab of :func:`sparse_repulsion` [cells]: the distance transform's work
#: arrays (about 20 bytes per cell) stay near 40 MB whatever the size of the world.
SLAB_CELLS = 2 ** 21


def sparse_repulsion(world: World, *, eta_rep: float, repulsion_range: float, pad: int = 0,
                     slab_cells: int = SLAB_CELLS, keep: Optional[np.ndarray] = None
                     ) -> Tuple[np.ndarray, np.ndarray]:
    """F_rep of :func:`repulsion_vectors` only where it is not zero (not in the paper).

    F_rep vanishes beyond ρ0 of the obstacles, so only the cells within ρ0 are
    computed and kept: the world is cut into slabs along axis 0, each with a halo
    of ``ceil(ρ0 / resolution) + 2`` cells, and each slab's distance transform and
    gradient give exactly the values of the whole grid's at its inner cells (the
    nearest obstacle of a cell within ρ0 + one cell lies in the halo; np.gradient's
    central differences read one cell either side). Slabs with no obstacle in their
    halo, and worlds where ρ0 is shorter than a cell (no free cell is that close to
    an obstacle: the Moving AI maps), cost nothing.

    Parameters
    ----------
    pad : int
        The flat indices are of the grid padded by this many cells on every side
        (the move graph's padding is 1).
    slab_cells : int
        About this many cells per slab (its inner part) [cells].
    keep : ndarray of bool, shape world.shape, optional
        Only these cells' forces are wanted (a corridor's free cells: its ants
        stand nowhere else). Slabs of at most 4 halos then hold no other cell,
        and each is cut along the other axes to its wanted cells' box grown by
        the halo: the same values at those cells, from a fraction of the grid.

    Returns
    -------
    flat : ndarray of int64, shape (K,)
        C-order flat indices (of the padded grid) of the cells where F_rep is not zero.
    force : ndarray of float32, shape (K, ndim)
        F_rep at those cells, equal to :func:`repulsion_vectors`' force there.
    """
    ndim, shape, res = world.ndim, world.shape, world.resolution
    empty = (np.zeros(0, dtype=np.int64), np.zeros((0, ndim), dtype=np.float32))
    if repulsion_range < res or eta_rep == 0.0:
        return empty                       # no free cell has ρ <= ρ0 < one cell
    halo = int(np.ceil(repulsion_range / res)) + 2
    per_slice = max(math.prod(shape[1:]), 1)
    thick = max(1, slab_cells // per_slice)
    if keep is not None:
        thick = min(thick, 4 * halo)
    padded = tuple(n + 2 * pad for n in shape)
    flats, forces = [], []
    for c0 in range(0, shape[0], thick):
        c1 = min(c0 + thick, shape[0])
        lo, hi = max(c0 - halo, 0), min(c1 + halo, shape[0])
        box = (slice(lo, hi),)
        if keep is not None:
            wanted = np.argwhere(keep[c0:c1])
            if wanted.size == 0:
                continue
            box += tuple(slice(max(int(a) - halo, 0), min(int(b) + 1 + halo, n))
                         for a, b, n in zip(wanted.min(axis=0)[1:], wanted.max(axis=0)[1:],
                                            shape[1:]))
        occ = world.occupied[box]
        if not occ.any():
            continue                       # no obstacle within the halo: no force
        rho = ndimage.distance_transform_edt(~occ, sampling=res).astype(np.float32)
        mag = repulsive_force_magnitude(rho, eta_rep, repulsion_range).astype(np.float32)
        mag[occ] = 0.0
        inner = slice(c0 - lo, c1 - lo)
        nz = mag[inner] != 0.0
        if keep is not None:
            nz &= keep[(slice(c0, c1),) + box[1:]]
        if not nz.any():
            continue
        force = np.zeros((int(np.count_nonzero(nz)), ndim), dtype=np.float32)
        m = mag[inner][nz]
        for axis in range(ndim):
            if shape[axis] > 1:
                force[:, axis] = m * np.gradient(rho, res, axis=axis)[inner][nz]
        idx = [i.astype(np.int64) + pad for i in np.nonzero(nz)]
        for axis, cut in enumerate(box):
            idx[axis] += c0 if axis == 0 else cut.start
        flats.append(np.ravel_multi_index(tuple(idx), padded))
        forces.append(force)
    if not flats:
        return empty
    return np.concatenate(flats), np.concatenate(forces)


def compute_field(world: World, goal: np.ndarray, *, xi_att: float, eta_rep: float,
                  repulsion_range: float) -> PotentialField:
    """Compute the resultant force direction at every cell centre.

    F_att = −∇U_att = ξ (q_g − q); F_rep = −∇U_rep = |F_rep| ∇ρ, with ∇ρ the
    unit direction away from the nearest obstacle. (The colony evaluates the same
    sum per visited cell, from :func:`repulsion_vectors`, instead of over the
    whole grid for every goal.)
    """
    goal = np.asarray(goal, dtype=float)
    rho, force = repulsion_vectors(world, eta_rep=eta_rep, repulsion_range=repulsion_range)
    force = force.astype(np.float64)
    for axis in range(world.ndim):
        idx_shape = [1] * world.ndim
        idx_shape[axis] = world.shape[axis]
        centre = world.origin[axis] + (np.arange(world.shape[axis]) + 0.5) * world.resolution
        force[..., axis] += xi_att * (goal[axis] - centre).reshape(idx_shape)
    norm = np.sqrt(np.einsum('...i,...i->...', force, force))
    with np.errstate(divide='ignore', invalid='ignore'):
        direction = np.where(norm[..., None] > 0, force / norm[..., None], 0.0)
    return PotentialField(clearance=rho, direction=direction.astype(np.float32), goal=goal,
                          xi_att=xi_att, eta_rep=eta_rep, repulsion_range=repulsion_range)
