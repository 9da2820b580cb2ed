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
#: Pixels converted at a time (bounds the float arrays of a large image) [pixels].
_BAND_PIXELS = 2 ** 20


def load_map_server(path: str, doc: Mapping[str, Any], *,
                    occupied_threshold: int = DEFAULT_OCCUPIED_THRESHOLD,
                    allow_unknown: bool = True, robot_radius: float = 0.0,
                    frame_id: str = 'map', max_cells: int = DEFAULT_MAX_CELLS) -> World:
    """Return the world of a map_server map whose YAML file ``path`` parsed to ``doc``.

    Parameters
    ----------
    path : str
        The YAML file (its directory anchors a relative ``image``).
    doc : mapping
        Its parsed contents.
    occupied_threshold, allow_unknown, robot_radius, max_cells
        As for the ``map`` topic (:func:`occupancy_to_world`); ``robot_radius`` [m].
    frame_id : str
        The world's frame (a map_server map names none; map_server publishes it in its
        ``frame_id`` parameter's frame).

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
                                  frame_id=frame_id, name=os.path.basename(path),
                                  max_cells=max_cells)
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
    pixels, kind = _read_pixels(image, max_cells=max_cells)
    out = np.empty(pixels.shape[:2], dtype=np.int8)
    # A band of rows at a time: the float work stays small whatever the image's size.
    rows = max(1, _BAND_PIXELS // pixels.shape[1])
    for top in range(0, out.shape[0], rows):
        shade, opaque = _shade(pixels[top:top + rows], kind, mode)
        out[top:top + rows] = _cell_values(shade, opaque, mode=mode, negate=negate,
                                           occupied_thresh=occupied_thresh,
                                           free_thresh=free_thresh)
    return np.flipud(out)


def _cell_values(shade: np.ndarray, opaque: np.ndarray, *, mode: str, negate: bool,
                 occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """Return map_io's cell value of each pixel of brightness ``shade`` (0..1)."""
    occ = shade if negate else 1.0 - shade
    if mode == 'raw':
        level = np.round(shade * 255.0)
        return np.where((level >= 0) & (level <= 100), level, UNKNOWN).astype(np.int8)
    values = np.full(shade.shape, UNKNOWN, dtype=np.int8)
    if mode == 'scale':
        between = np.rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
        # Clipped before the cast: pixels outside the band are overwritten just below.
        values = np.where(opaque, np.clip(between, 0, 100), UNKNOWN).astype(np.int8)
    known = opaque if mode == 'scale' else True
    values[known & (occ > occupied_thresh)] = 100
    values[known & (occ < free_thresh)] = 0
    return values


def _read_pixels(image: str, *, max_cells: int):
    """Return the pixels of ``image``, shape (height, width[, channels]), and their mode.

    The size is checked against ``max_cells`` from the header, before decoding.
    """
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError as exc:
        raise WorldError(f'{image}: reading map images needs Pillow (python3-pil, or pip '
                         f'install Pillow): {exc}') from None

    fd = open_regular(image, limit=MAX_IMAGE_BYTES, what='map image')
    with os.fdopen(fd, 'rb') as stream:
        try:
            with Image.open(stream) as img:
                width, height = img.size
                if width * height > max_cells:
                    raise too_large(f'{image}: the map image has {width} x {height} = '
                                    f'{width * height} pixels', max_cells)
                if img.mode == 'I':
                    # Pillow opens 16-bit PGMs as 32-bit integers: read them as 16-bit grey.
                    pixels = np.asarray(img)
                    if pixels.size and (pixels.min() < 0 or pixels.max() > 65535):
                        raise WorldError(f'{image}: 32-bit pixel values outside 0..65535 '
                                         'are not supported')
                    return pixels.reshape(height, width, 1), 'I;16'
                if img.mode not in _DIRECT:
                    has_alpha = img.mode in ('PA', 'RGBa', 'La') or 'transparency' in img.info
                    img = img.convert('RGBA' if has_alpha else 'RGB')
                img.load()
                return np.asarray(img).reshape(height, width, -1), img.mode
        except WorldError:
            raise
        except Image.DecompressionBombError as exc:
            raise too_large(f'{image}: {exc}', max_cells) from None
        except UnidentifiedImageError:
            raise WorldError(f'{image}: not a map image Pillow can read (unknown image '
                             'format)') from None
        except (OSError, SyntaxError, ValueError) as exc:
            raise WorldError(f'{image}: not a map image Pillow can read: {exc}') from None


def _shade(pixels: np.ndarray, kind: str, mode: str):
    """Return per-pixel brightness on 0..1, shape (rows, width), and where it is opaque.

    The brightness is map_server's: the mean of R, G, B (plus alpha in trinary mode when
    the image has an alpha channel), on GraphicsMagick's 16-bit quantum scale.
    """
    alpha = None
    if kind.startswith('I;16'):
        quanta = pixels.astype(np.float64)
    else:
        # 8-bit channels on the 16-bit quantum scale map_server's GraphicsMagick uses.
        quanta = pixels.astype(np.float64) * 257.0
        if kind in ('LA', 'RGBA'):
            quanta, alpha = quanta[..., :-1], quanta[..., -1]
    # map_server sums the R, G, B quanta (a grey pixel has three equal ones), and the
    # alpha quantum too in trinary mode, then divides by their count: the same here.
    total = quanta.sum(axis=2) * (3.0 if quanta.shape[2] == 1 else 1.0)
    count = 3.0
    if alpha is not None and mode == 'trinary':
        total, count = total + alpha, 4.0
    shade = total / count / 65535.0
    opaque = alpha == 65535.0 if alpha is not None else np.ones(shade.shape, dtype=bool)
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
