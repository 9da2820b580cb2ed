"""Nav2 map_server maps (a YAML file and an image) as 2D worlds.

The YAML keys are map_server's (``nav2_map_server/src/map_io.cpp``, Jazzy): ``image``
(relative to the YAML file's directory unless absolute), ``resolution`` [m/pixel],
``origin`` [x, y, yaw] of the lower-left pixel's corner [m, m, rad], ``negate`` (0/1),
``occupied_thresh`` and ``free_thresh`` (0..1) and ``mode`` (``trinary``, the default,
``scale`` or ``raw``). The image becomes the cell values map_server would publish:

* per pixel, ``shade`` is the mean of its R, G, B channels (and of its alpha in trinary
  mode, if the image has one) on 0..1; ``occ = shade`` if ``negate`` else ``1 - shade``;
* trinary: ``occ > occupied_thresh`` -> 100, ``occ < free_thresh`` -> 0, else -1;
* scale: a pixel not fully opaque -> -1; else as trinary but values in between become
  ``rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100)``;
* raw: ``round(shade * 255)`` if it is 0..100, else -1 (``negate`` is not used);
* image row 0 (the top) is the map's last row (highest y).

Then the values follow the ``map`` topic's rule (:func:`occupancy_to_world`:
``occupied_threshold``, ``allow_unknown``, inflation by ``robot_radius``). A yaw other
than 0 is refused: the planner's grids are aligned with the map frame.
"""

from __future__ import annotations

import os
from typing import Any, Mapping

import numpy as np

from .errors import WorldError
from .files import MAX_IMAGE_BYTES, open_regular
from .occupancy import DEFAULT_OCCUPIED_THRESHOLD, occupancy_to_world, UNKNOWN
from .world import _number, DEFAULT_MAX_CELLS, too_large, World

#: Map modes of map_server.
MODES = ('trinary', 'scale', 'raw')
#: Image modes read as they are; any other is converted to RGB(A) first (palette, CMYK, ...).
_DIRECT = ('L', 'LA', 'RGB', 'RGBA', 'I;16', 'I;16B', 'I;16L')


def load_map_server(path: str, doc: Mapping[str, Any], *,
                    occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD,
                    allow_unknown: bool = True, robot_radius: float = 0.0,
                    max_cells: int = DEFAULT_MAX_CELLS) -> World:
    """Return the world of a map_server map whose YAML file ``path`` parsed to ``doc``.

    Parameters
    ----------
    path : str
        The YAML file (its directory anchors a relative ``image``).
    doc : mapping
        Its parsed contents.
    occupied_threshold, allow_unknown, robot_radius, max_cells
        As for the ``map`` topic (:func:`occupancy_to_world`); ``robot_radius`` [m].

    Raises
    ------
    WorldError
        A missing or malformed key, a yaw other than 0, thresholds outside 0..1 or not
        ``free_thresh < occupied_thresh``, an image that is missing or unreadable; the
        message names the file and the problem.
    WorldTooLargeError
        An image of more than ``max_cells`` pixels (refused before decoding it).
    """
    try:
        params = _parameters(doc)
    except WorldError as exc:
        raise WorldError(f'{path}: {exc}') from None
    image = params['image']
    if not os.path.isabs(image):
        image = os.path.join(os.path.dirname(os.path.abspath(path)), image)
    values = map_values(image, mode=params['mode'], negate=params['negate'],
                        occupied_thresh=params['occupied_thresh'],
                        free_thresh=params['free_thresh'], max_cells=max_cells)
    try:
        return occupancy_to_world(values, origin=params['origin'][:2],
                                  resolution=params['resolution'],
                                  occupied_threshold=occupied_threshold,
                                  allow_unknown=allow_unknown, robot_radius=robot_radius,
                                  name=os.path.basename(path), max_cells=max_cells)
    except WorldError as exc:
        raise type(exc)(f'{path}: {exc}') from None


def map_values(image: str, *, mode: str = 'trinary', negate: bool = False,
               occupied_thresh: float = 0.65, free_thresh: float = 0.25,
               max_cells: int = DEFAULT_MAX_CELLS) -> np.ndarray:
    """Return the cell values map_server publishes for ``image``.

    Returns
    -------
    ndarray of int8, shape (height, width)
        -1 (unknown) or 0..100; row 0 is the image's bottom row (the map's lowest y).
    """
    shade, opaque = _shade(image, mode=mode, max_cells=max_cells)
    occ = shade if negate else 1.0 - shade
    if mode == 'raw':
        level = np.round(shade * 255.0)
        values = np.where((level >= 0) & (level <= 100), level, UNKNOWN)
    else:
        values = np.full(shade.shape, UNKNOWN, dtype=np.float64)
        if mode == 'scale':
            between = np.rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
            values = np.where(opaque, between, UNKNOWN)
        known = opaque if mode == 'scale' else np.ones(shade.shape, dtype=bool)
        values[known & (occ > occupied_thresh)] = 100
        values[known & (occ < free_thresh)] = 0
    return np.flipud(values.astype(np.int8))


def _shade(image: str, *, mode: str, max_cells: int):
    """Return per-pixel brightness on 0..1, shape (height, width), and where it is opaque.

    The brightness is map_server's: the mean of R, G, B (plus alpha in trinary mode when
    the image has an alpha channel), on GraphicsMagick's 16-bit quantum scale.
    """
    from PIL import Image, UnidentifiedImageError

    fd = open_regular(image, limit=MAX_IMAGE_BYTES, what='map image')
    with os.fdopen(fd, 'rb') as stream:
        try:
            with Image.open(stream) as img:
                width, height = img.size
                if width * height > max_cells:
                    raise too_large(f'{image}: the map image has {width} x {height} = '
                                    f'{width * height} pixels', max_cells)
                if img.mode not in _DIRECT:
                    has_alpha = img.mode in ('PA', 'RGBa', 'La') or 'transparency' in img.info
                    img = img.convert('RGBA' if has_alpha else 'RGB')
                img.load()
                pixels = np.asarray(img)
                kind = img.mode
        except WorldError:
            raise
        except Image.DecompressionBombError as exc:
            raise too_large(f'{image}: {exc}', max_cells) from None
        except UnidentifiedImageError:
            raise WorldError(f'{image}: not a map image Pillow can read (unknown image '
                             'format)') from None
        except (OSError, SyntaxError, ValueError) as exc:
            raise WorldError(f'{image}: not a map image Pillow can read: {exc}') from None
    if kind.startswith('I;16'):
        quanta = pixels.astype(np.float64)[..., np.newaxis]
        alpha = None
    else:
        # 8-bit channels on the 16-bit quantum scale map_server's GraphicsMagick uses.
        quanta = pixels.astype(np.float64).reshape(height, width, -1) * 257.0
        alpha = quanta[..., -1] if kind in ('LA', 'RGBA') else None
        if alpha is not None:
            quanta = quanta[..., :-1]
    # map_server sums the R, G, B quanta (a grey pixel has three equal ones), and the
    # alpha quantum too in trinary mode, then divides by their count: the same here.
    total = quanta.sum(axis=2) * (3.0 if quanta.shape[2] == 1 else 1.0)
    count = 3.0
    if alpha is not None and mode == 'trinary':
        total, count = total + alpha, 4.0
    shade = total / count / 65535.0
    opaque = alpha == 65535.0 if alpha is not None else np.ones((height, width), dtype=bool)
    return shade, opaque


def _parameters(doc: Mapping[str, Any]) -> dict:
    """Validate the map_server keys of ``doc``; return them with ``mode`` defaulted."""
    out = {}
    for key in ('image', 'resolution', 'origin', 'negate', 'occupied_thresh', 'free_thresh'):
        if key not in doc:
            raise WorldError(f"missing key '{key}' (a map_server map needs image, resolution, "
                             'origin, negate, occupied_thresh and free_thresh)')
    image = doc['image']
    if not isinstance(image, str) or not image:
        raise WorldError(f"'image' must be a file name, got {image!r}")
    out['image'] = image
    out['resolution'] = _number(doc['resolution'], 'resolution')
    if out['resolution'] <= 0:
        raise WorldError(f"'resolution' must be positive, got {out['resolution']}")
    origin = doc['origin']
    if not isinstance(origin, (list, tuple)) or len(origin) != 3:
        raise WorldError(f"'origin' must be [x, y, yaw], got {origin!r}")
    out['origin'] = [_number(v, 'origin') for v in origin]
    if out['origin'][2] != 0.0:
        raise WorldError(f"'origin' has yaw {out['origin'][2]} rad; only maps aligned with "
                         'their frame (yaw 0) are supported: rotate the image instead')
    negate = doc['negate']
    if negate not in (0, 1) or isinstance(negate, float):
        raise WorldError(f"'negate' must be 0 or 1, got {negate!r}")
    out['negate'] = bool(negate)
    for key in ('occupied_thresh', 'free_thresh'):
        out[key] = _number(doc[key], key)
        if not 0.0 <= out[key] <= 1.0:
            raise WorldError(f"'{key}' must be in 0..1, got {out[key]}")
    if out['free_thresh'] >= out['occupied_thresh']:
        raise WorldError(f"'free_thresh' ({out['free_thresh']}) must be smaller than "
                         f"'occupied_thresh' ({out['occupied_thresh']})")
    mode = doc.get('mode', 'trinary')
    if mode not in MODES:
        raise WorldError(f"'mode' must be one of {', '.join(MODES)}, got {mode!r}")
    out['mode'] = mode
    return out
