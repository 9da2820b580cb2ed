"""Moving AI benchmark maps and scenarios (``docs/world_format.md``, ``test/data/movingai``).

Positions are cell indices and the resolution is 1: the worlds built here put
cell ``i``'s centre at coordinate ``i``, so a path's points are cell indices and
its length is in cells. Blocked voxels are obstacles of edge 1; the robot is a
point (``robot_radius = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from typing import List, Optional
import warnings

import numpy as np

from .errors import WorldError
from .files import read_bytes
from .world import DEFAULT_MAX_CELLS, too_large, World

#: Largest Moving AI file read [bytes] (the 512 x 512 maps are 0.26 MB).
MAX_MOVINGAI_BYTES = 2 ** 30

_PASSABLE = set('.GS')
_BLOCKED = set('@OTW')


@dataclass(frozen=True)
class Scenario:
    """One benchmark problem.

    Attributes
    ----------
    bucket : int
        Difficulty bucket (2D files; 3D files get ``int(optimal) // 10``).
    start, goal : tuple of int
        Cell indices ``(x, y)`` or ``(x, y, z)``.
    optimal : float
        Published optimal length [cells].
    """

    bucket: int
    start: tuple
    goal: tuple
    optimal: float


def load_map(path: str, *, max_cells: int = DEFAULT_MAX_CELLS) -> World:
    """Load a 2D ``.map`` file (octile) as a world; x is the column, y the row."""
    lines = _read_lines(path)
    header = {}
    row = 0
    for row, line in enumerate(lines):
        if line.strip() == 'map':
            break
        parts = line.split()
        if len(parts) != 2:
            raise WorldError(f'{path}:{row + 1}: expected a header line "key value", '
                             f'got {line!r}')
        header[parts[0]] = parts[1]
    else:
        raise WorldError(f"{path}: no 'map' line ends the header")
    try:
        height, width = int(header['height']), int(header['width'])
    except (KeyError, ValueError) as exc:
        raise WorldError(f'{path}: header needs integer "height" and "width"') from exc
    if height <= 0 or width <= 0:
        raise WorldError(f'{path}: height and width must be positive')
    if width * height > max_cells:
        raise too_large(f'{path}: the map has {width} x {height} = {width * height} cells',
                        max_cells)
    grid_lines = lines[row + 1:]
    if len(grid_lines) < height:
        raise WorldError(f'{path}: header says {height} rows, file has {len(grid_lines)}')
    raw = np.zeros((width, height), dtype=bool)
    for y in range(height):
        text = grid_lines[y]
        if len(text) != width:
            raise WorldError(f'{path}:{row + 2 + y}: row has {len(text)} characters, '
                             f'expected {width}')
        chars = np.frombuffer(text.encode('latin-1'), dtype=np.uint8)
        blocked = np.isin(chars, np.frombuffer(''.join(sorted(_BLOCKED)).encode(), np.uint8))
        passable = np.isin(chars, np.frombuffer(''.join(sorted(_PASSABLE)).encode(), np.uint8))
        bad = ~(blocked | passable)
        if bad.any():
            x = int(np.argmax(bad))
            raise WorldError(f'{path}:{row + 2 + y}: unknown map character {text[x]!r} at '
                             f'column {x}')
        raw[:, y] = blocked
    return World.from_voxels(raw, origin=(-0.5, -0.5), resolution=1.0,
                             name=os.path.basename(path), max_cells=max_cells)


def load_3dmap(path: str, *, max_cells: int = DEFAULT_MAX_CELLS) -> World:
    """Load a ``.3dmap`` voxel file as a world; everything outside the box is blocked.

    A well-formed file is read by :func:`_voxels_fast` in slices of lines, with no
    Python object per line (a map of 10^7 blocked voxels is 10^7 lines); any other
    file is read line by line, so the error names the line.
    """
    data = read_bytes(path, limit=MAX_MOVINGAI_BYTES, what='Moving AI file')
    end = data.find(b'\n')
    head = (data if end < 0 else data[:end]).decode('latin-1').split()
    if len(head) == 4 and head[0] == 'voxel' and all(v.isdigit() for v in head[1:]):
        size = tuple(int(v) for v in head[1:])
        if min(size) > 0 and np.prod(size, dtype=float) > max_cells:
            # Refused from its header: the line-by-line reader below took 19 s to come
            # to the same refusal on a 6e7-voxel map (bench/large3d.py --cli).
            raise too_large(f'{path}: the map has {" x ".join(map(str, size))} voxels',
                            max_cells)
        if min(size) > 0 and end >= 0:
            raw = _voxels_fast(data, end + 1, size)
            if raw is not None:
                return World.from_voxels(raw, origin=(-0.5, -0.5, -0.5), resolution=1.0,
                                         name=os.path.basename(path), max_cells=max_cells)
    del data
    lines = _read_lines(path)
    if not lines:
        raise WorldError(f'{path}: empty file')
    head = lines[0].split()
    if len(head) != 4 or head[0] != 'voxel':
        raise WorldError(f'{path}:1: expected "voxel X Y Z", got {lines[0]!r}')
    try:
        size = tuple(int(v) for v in head[1:])
    except ValueError as exc:
        raise WorldError(f'{path}:1: voxel dimensions must be integers') from exc
    if min(size) <= 0:
        raise WorldError(f'{path}:1: voxel dimensions must be positive')
    if np.prod(size, dtype=float) > max_cells:
        raise too_large(f'{path}: the map has {" x ".join(map(str, size))} voxels', max_cells)
    body = [ln for ln in lines[1:] if ln.strip()]
    try:
        idx = np.array([[int(v) for v in ln.split()] for ln in body], dtype=np.int64)
    except ValueError as exc:
        raise WorldError(f'{path}: every voxel line must hold three integers') from exc
    raw = np.zeros(size, dtype=bool)
    if idx.size:
        if idx.ndim != 2 or idx.shape[1] != 3:
            raise WorldError(f'{path}: every voxel line must hold three integers')
        bad = np.any((idx < 0) | (idx >= np.asarray(size)), axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise WorldError(f'{path}:{k + 2}: voxel {idx[k].tolist()} is outside {size}')
        raw[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return World.from_voxels(raw, origin=(-0.5, -0.5, -0.5), resolution=1.0,
                             name=os.path.basename(path), max_cells=max_cells)


#: Bytes of voxel lines parsed at a time by :func:`_voxels_fast` [bytes].
_SLICE_BYTES = 1 << 22
_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[[9, 10, 11, 12, 13, 32]] = True


def _voxels_fast(data: bytes, first: int, size: tuple) -> Optional[np.ndarray]:
    """Return the voxels of a well-formed .3dmap body ``data[first:]``, or None.

    Well-formed: every line blank or three in-range integers, plain ASCII. Slices of
    about :data:`_SLICE_BYTES` end at a line break; in each, numpy parses the numbers
    and counts the tokens of every line.
    """
    raw = np.zeros(size, dtype=bool)
    top = np.asarray(size)
    pos = first
    while pos < len(data):
        stop = data.find(b'\n', min(pos + _SLICE_BYTES, len(data) - 1))
        stop = len(data) if stop < 0 else stop + 1
        chunk = np.frombuffer(data, dtype=np.uint8, count=stop - pos, offset=pos)
        pos = stop
        if np.any(chunk >= 128) or np.any((chunk < 32) & ~_WHITESPACE[chunk]):
            return None
        blank = _WHITESPACE[chunk]
        starts = ~blank
        starts[1:] &= blank[:-1]                   # the first byte of each token
        line = np.cumsum(chunk == 10)              # line of each byte in the slice
        tokens = np.bincount(line[starts], minlength=int(line[-1]) + 1)
        if np.any((tokens != 0) & (tokens != 3)):
            return None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter('error')
                vals = np.fromstring(chunk.tobytes().decode('ascii'), dtype=np.int64,
                                     sep=' ')
        except (ValueError, DeprecationWarning):
            return None
        if vals.size != 3 * np.count_nonzero(tokens):
            return None
        idx = vals.reshape(-1, 3)
        if np.any((idx < 0) | (idx >= top)):
            return None
        raw[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return raw


def load_scenarios(path: str) -> List[Scenario]:
    """Load a ``.map.scen`` (2D) or ``.3dmap.3dscen`` (3D) scenario file."""
    lines = _read_lines(path)
    if not lines or not lines[0].startswith('version'):
        raise WorldError(f'{path}:1: expected a "version" line')
    three_d = path.endswith('.3dscen')
    out = []
    start_line = 2 if three_d else 1
    for n, line in enumerate(lines[start_line:], start=start_line + 1):
        if not line.strip():
            continue
        try:
            if three_d:
                f = line.split()
                if len(f) != 8:
                    raise ValueError('expected 8 fields')
                s = tuple(int(v) for v in f[0:3])
                g = tuple(int(v) for v in f[3:6])
                opt = float(f[6])
                out.append(Scenario(int(opt) // 10, s, g, opt))
            else:
                f = line.split('\t')
                if len(f) != 9:
                    raise ValueError('expected 9 tab-separated fields')
                out.append(Scenario(int(f[0]), (int(f[4]), int(f[5])),
                                    (int(f[6]), int(f[7])), float(f[8])))
        except ValueError as exc:
            raise WorldError(f'{path}:{n}: cannot parse scenario line {line!r}: {exc}') from exc
    return out


def load_any(path: str, *, max_cells: int = DEFAULT_MAX_CELLS) -> World:
    """Load a ``.map`` or ``.3dmap`` file by its extension."""
    if path.endswith('.3dmap'):
        return load_3dmap(path, max_cells=max_cells)
    if path.endswith('.map'):
        return load_map(path, max_cells=max_cells)
    raise WorldError(f'{path}: expected a .map or .3dmap file')


def _read_lines(path: str) -> List[str]:
    # Latin-1 decodes any byte, so a binary file fails on its contents, with the line.
    data = read_bytes(path, limit=MAX_MOVINGAI_BYTES, what='Moving AI file')
    return data.decode('latin-1').splitlines()
