"""OctoMap files (binary ``.bt``, full ``.ot``) as 3D worlds, read with pyoctomap.

The tree's leaves are of three kinds, kept apart: occupied (``isNodeOccupied``), free
(known but not occupied) and unknown (no leaf: never observed). The world is a voxel grid:

* the voxel edge is the tree's resolution times a power of two (the size of the tree's
  nodes at some depth), the largest not above the requested ``resolution`` (default: the
  tree's resolution), so every leaf either lies inside one voxel or covers whole voxels;
* the grid spans the tree's known leaves (every occupied and free leaf), snapped out to
  whole voxels; leaves coarser than a voxel fill every voxel they cover;
* a voxel is an obstacle if any occupied leaf lies in it; it is free if free leaves fill
  it entirely; otherwise it is unknown, an obstacle unless ``allow_unknown`` (default
  False: a path never leaves the scanned space);
* obstacles (unknown ones included when they are obstacles) are inflated by
  ``robot_radius`` with the voxel rule of :meth:`World.from_voxels`.
"""

from __future__ import annotations

from array import array
import math
import os
from typing import Optional, Tuple

import numpy as np

from .errors import WorldError
from .files import MAX_OCTOMAP_BYTES, open_regular
from .world import DEFAULT_MAX_CELLS, too_large, World

#: First line of a binary (``.bt``) and of a full (``.ot``) OctoMap file.
_MAGIC = {'.bt': b'# Octomap OcTree binary file', '.ot': b'# Octomap OcTree file'}
#: Bytes of header read before the tree (comments, ``id``, ``size``, ``res``, ``data``).
_HEADER_BYTES = 4096


def load_octomap(path: str, *, resolution: Optional[float] = None,
                 allow_unknown: bool = False, robot_radius: float = 0.0,
                 frame_id: str = 'map', max_cells: int = DEFAULT_MAX_CELLS) -> World:
    """Return the 3D world of the OctoMap file ``path``.

    Parameters
    ----------
    path : str
        A ``.bt`` or ``.ot`` file holding an ``OcTree``.
    resolution : float, optional
        Largest voxel edge wanted [m]; rounded down to the tree's resolution times a power
        of two (never below the tree's resolution). Default: the tree's resolution.
    allow_unknown : bool
        Plan through unknown voxels (True) or treat them as obstacles (False).
    robot_radius : float
        Clearance kept from obstacles [m].
    frame_id : str
        The world's frame (an OctoMap file names none).
    max_cells : int
        Refuse (before allocating the grid) a world with more voxels than this.

    Raises
    ------
    WorldError
        An unreadable, truncated or corrupt file, a tree type other than ``OcTree``, a
        tree with no known leaf; the message names the file.
    WorldTooLargeError
        More than ``max_cells`` voxels.
    """
    tree = read_tree(path)
    tree_res = float(tree.getResolution())
    factor = voxel_factor(tree_res, resolution)
    what = f'{path}: the OctoMap at {tree_res * factor:g} m voxels'
    if tree.getNumLeafNodes() == 0:
        raise WorldError(f'{path}: the OctoMap has no known voxel (an empty tree)')
    # The tree's bounding box first: a grid too large is refused before the leaf walk.
    box = [np.rint(np.asarray(v, dtype=float) / tree_res).astype(np.int64)
           for v in (tree.getMetricMin(), tree.getMetricMax())]
    _grid(box[0], box[1], factor, what=what, max_cells=max_cells)
    corner, size, occupied = _leaves(tree, tree_res)
    occ, known, lo_index = _voxels(corner, size, occupied, factor, max_cells=max_cells,
                                   what=what)
    raw = occ if allow_unknown else occ | ~known
    voxel = tree_res * factor
    return World.from_voxels(raw, origin=lo_index * voxel, resolution=voxel,
                             robot_radius=robot_radius, frame_id=frame_id,
                             name=os.path.basename(path), max_cells=max_cells)


def read_tree(path: str):
    """Return the ``pyoctomap.OcTree`` of ``path`` after checking the file's header.

    The header is checked here first (the first line, ``id OcTree`` for ``.ot``) so a
    file of another kind gets a clear message instead of one of OctoMap's own.
    """
    suffix = os.path.splitext(str(path))[1].lower()
    if suffix not in _MAGIC:
        raise WorldError(f'{path}: an OctoMap file must end in .bt or .ot')
    fd = open_regular(path, limit=MAX_OCTOMAP_BYTES, what='OctoMap file')
    with os.fdopen(fd, 'rb') as stream:
        head = stream.read(_HEADER_BYTES)
    if not head.startswith(_MAGIC[suffix]):
        raise WorldError(f'{path}: not an OctoMap {suffix} file (the first line must be '
                         f'"{_MAGIC[suffix].decode()}")')
    tree_id = _header_value(head, b'id')
    if tree_id is not None and tree_id != b'OcTree':
        raise WorldError(f'{path}: the OctoMap holds a {tree_id.decode("latin-1")!r}; only '
                         'OcTree files are supported')
    try:
        import pyoctomap
    except ImportError as exc:
        raise WorldError(f'{path}: reading OctoMap files needs pyoctomap (pip install '
                         f'pyoctomap, see requirements.txt): {exc}') from None

    if suffix == '.bt':
        tree = pyoctomap.OcTree(0.1)
        ok = tree.readBinary(str(path))
    else:
        tree = pyoctomap.OcTree(0.1).read(str(path))
        ok = tree is not None
    if not ok:
        raise WorldError(f'{path}: corrupt or truncated OctoMap file (OctoMap could not read '
                         'the whole tree)')
    return tree


def voxel_factor(tree_res: float, resolution: Optional[float]) -> int:
    """Return the voxel edge in tree cells: the largest power of two not above the request."""
    if not math.isfinite(tree_res) or tree_res <= 0:
        raise WorldError(f'the OctoMap resolution must be positive, got {tree_res}')
    if resolution is None:
        return 1
    if not math.isfinite(resolution) or resolution <= 0:
        raise WorldError(f'resolution must be positive, got {resolution}')
    ratio = resolution / tree_res
    if ratio < 2.0 - 1e-9:
        return 1
    # Octree nodes at depth 16 - j are 2^j cells: j <= 16 in a standard tree.
    return 2 ** min(16, int(math.floor(math.log2(ratio) + 1e-9)))


def _header_value(head: bytes, key: bytes) -> Optional[bytes]:
    for line in head.split(b'\n')[1:]:
        if line.strip() == b'data':
            break
        parts = line.split()
        if len(parts) == 2 and parts[0] == key:
            return parts[1]
    return None


def _leaves(tree, tree_res: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return every leaf's lower corner in tree cells (N, 3), its edge in cells (N,) and kind."""
    # Typed arrays, not lists of lists: 8 bytes per number for trees of millions of leaves.
    centres, sizes, kinds = array('d'), array('d'), array('b')
    for leaf in tree.begin_leafs():
        centres.extend(leaf.getCoordinate())
        sizes.append(leaf.getSize())
        kinds.append(bool(tree.isNodeOccupied(leaf)))
    size = np.rint(np.frombuffer(sizes, dtype=float) / tree_res).astype(np.int64)
    # Leaf corners are whole tree cells: rounding removes the float32 noise of the centres.
    corner = np.rint(np.frombuffer(centres, dtype=float).reshape(-1, 3) / tree_res
                     - size[:, np.newaxis] / 2.0).astype(np.int64)
    return corner, size, np.frombuffer(kinds, dtype=np.int8).astype(bool)


def _grid(lo_cell: np.ndarray, hi_cell: np.ndarray, factor: int, *, what: str,
          max_cells: int) -> Tuple[np.ndarray, tuple]:
    """Return the voxel grid's lower corner [voxels] and shape for tree cells lo..hi."""
    lo = np.floor_divide(lo_cell, factor)
    hi = -np.floor_divide(-hi_cell, factor)
    shape = tuple(int(n) for n in np.maximum(hi - lo, 1))
    cells = math.prod(shape)
    if cells > max_cells:
        raise too_large(f'{what} has {cells} voxels {shape} (a coarser resolution needs '
                        'fewer)', max_cells)
    return lo, shape


def _voxels(corner: np.ndarray, size: np.ndarray, occupied: np.ndarray, factor: int, *,
            what: str, max_cells: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (occupied, fully known) voxel grids and the grid's lower corner in voxels."""
    lo, shape = _grid(corner.min(axis=0), (corner + size[:, np.newaxis]).max(axis=0), factor,
                      what=what, max_cells=max_cells)
    cells = math.prod(shape)
    occ = np.zeros(shape, dtype=bool)
    volume = np.zeros(cells, dtype=np.int64)  # tree cells of known leaves per voxel
    small = size <= factor
    # A leaf no larger than a voxel lies inside one (both are aligned powers of two).
    idx = np.floor_divide(corner[small], factor) - lo
    flat = np.ravel_multi_index(idx.T, shape)
    volume += np.bincount(flat, weights=size[small] ** 3, minlength=cells).astype(np.int64)
    occ.reshape(-1)[flat[occupied[small]]] = True
    volume = volume.reshape(shape)
    # A larger leaf covers whole voxels: fill its block (few such leaves, each a slice).
    for c, n, is_occ in zip(corner[~small], size[~small], occupied[~small]):
        block = tuple(slice(int(a), int(a + n // factor)) for a in c // factor - lo)
        if is_occ:
            occ[block] = True
        volume[block] = factor ** 3
    return occ, volume >= factor ** 3, lo
