"""Reading world files defensively: bounded time and memory whatever the file holds.

A world file is named by a user or a parameter, so it may be anything: a binary, a
Latin-1 text, ``/dev/urandom``, a FIFO nobody writes to, a directory, a YAML bomb. Every
loader opens its files through these helpers, which turn each of those into a one-line
:class:`WorldError` naming the file and the problem, before anything blocks or grows:

* the file is opened non-blocking and must be a regular file (a FIFO, a device, a
  socket or a directory is refused at once, so a FIFO cannot block the start);
* it is read up to a size cap and refused beyond it (the caps, below, are far above
  any real map of their kind);
* text must be UTF-8; YAML may nest at most :data:`MAX_YAML_DEPTH` levels, may not use
  aliases (``*name``: the "billion laughs" bomb is made of them and no world format
  needs them) and may hold at most :data:`MAX_YAML_EVENTS` nodes.
"""

from __future__ import annotations

import os
import stat
from typing import Any

from .errors import WorldError

#: Largest YAML file read [bytes] (a world of 100,000 boxes is about 10 MB).
MAX_YAML_BYTES = 64 * 2 ** 20
#: Deepest YAML nesting accepted [levels] (world files need 3).
MAX_YAML_DEPTH = 64
#: Most YAML nodes accepted (scalars and collections).
MAX_YAML_EVENTS = 10_000_000
#: Largest map image read [bytes] (a 50 Mpixel 8-bit PGM is 50 MB).
MAX_IMAGE_BYTES = 2 ** 30
#: Largest OctoMap file read [bytes] (the 0.08 m Freiburg corridor is 0.2 MB).
MAX_OCTOMAP_BYTES = 2 ** 30

_KINDS = ((stat.S_ISDIR, 'a directory'), (stat.S_ISFIFO, 'a FIFO (named pipe)'),
          (stat.S_ISCHR, 'a character device'), (stat.S_ISBLK, 'a block device'),
          (stat.S_ISSOCK, 'a socket'))


def open_regular(path: str, *, limit: int, what: str = 'world file') -> int:
    """Open ``path`` for reading and return its descriptor, refusing anything but a file.

    Parameters
    ----------
    path : str
        The file.
    limit : int
        Largest accepted size [bytes].
    what : str
        How the message names the file (``'world file'``, ``'map image'``, ...).

    Raises
    ------
    WorldError
        If the file cannot be opened, is not a regular file, or is larger than ``limit``.
    """
    try:
        # O_NONBLOCK: opening a FIFO with no writer returns at once instead of waiting.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, 'O_CLOEXEC', 0))
    except OSError as exc:
        raise WorldError(f'{path}: cannot read {what}: {exc.strerror}') from exc
    except (TypeError, ValueError) as exc:  # a NUL byte in the name, ...
        raise WorldError(f'{path!r}: cannot read {what}: {exc}') from exc
    try:
        st = os.fstat(fd)
        for test, kind in _KINDS:
            if test(st.st_mode):
                raise WorldError(f'{path}: cannot read {what}: it is {kind}, not a file')
        if not stat.S_ISREG(st.st_mode):
            raise WorldError(f'{path}: cannot read {what}: not a regular file')
        if st.st_size > limit:
            raise WorldError(f'{path}: {what} is {st.st_size} bytes, more than the limit of '
                             f'{limit} bytes')
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def read_bytes(path: str, *, limit: int, what: str = 'world file') -> bytes:
    """Return the contents of the regular file ``path``, at most ``limit`` bytes."""
    fd = open_regular(path, limit=limit, what=what)
    with os.fdopen(fd, 'rb') as stream:
        try:
            data = stream.read(limit + 1)
        except OSError as exc:
            raise WorldError(f'{path}: cannot read {what}: {exc.strerror}') from exc
    if len(data) > limit:  # it grew since fstat
        raise WorldError(f'{path}: {what} is more than the limit of {limit} bytes')
    return data


def read_text(path: str, *, limit: int, what: str = 'world file') -> str:
    """Return the contents of ``path`` decoded as UTF-8, or raise :class:`WorldError`."""
    data = read_bytes(path, limit=limit, what=what)
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise WorldError(f'{path}: {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} '
                         f'at offset {exc.start}); is it a binary file?') from None


def load_yaml(path: str, *, limit: int = MAX_YAML_BYTES, what: str = 'world file') -> Any:
    """Parse the YAML file ``path`` with the safe loader, within bounded time and memory.

    Raises
    ------
    WorldError
        If the file is unreadable (see :func:`read_text`), not valid YAML, nested deeper
        than :data:`MAX_YAML_DEPTH`, uses an alias, or holds more than
        :data:`MAX_YAML_EVENTS` nodes.
    """
    import yaml

    text = read_text(path, limit=limit, what=what)
    loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
    try:
        # First pass over the parser's events (libyaml keeps its own stack, so depth
        # costs nothing here): refuse what would make the constructor recurse without
        # bound or expand aliases, before any object is built.
        depth = events = 0
        for event in yaml.parse(text, Loader=loader):
            if isinstance(event, yaml.AliasEvent):
                raise WorldError(f'{path}: {what} uses a YAML alias (*{event.anchor}); '
                                 'aliases are not supported in world files')
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > MAX_YAML_DEPTH:
                    raise WorldError(f'{path}: {what} nests deeper than {MAX_YAML_DEPTH} '
                                     'levels')
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
            events += 1
            if events > MAX_YAML_EVENTS:
                raise WorldError(f'{path}: {what} has more than {MAX_YAML_EVENTS} YAML '
                                 'nodes')
        return yaml.load(text, Loader=loader)  # noqa: S506 - a safe loader
    except yaml.YAMLError as exc:
        detail = ' '.join(str(exc).split()).replace('in "<unicode string>", ', 'at ')
        raise WorldError(f'{path}: not valid YAML: {detail}') from None
    except RecursionError:  # defence in depth: the depth check above should prevent it
        raise WorldError(f'{path}: {what} nests too deeply') from None
