"""Unreadable world files: one line naming the file and the problem, never a hang or a traceback.

The matrix of docs/robustness.md ("Unreadable files"): every loader (YAML world,
map_server map and its image, OctoMap, Moving AI) against binaries, wrong encodings,
devices, FIFOs, directories, YAML bombs and huge files.
"""

import os
import threading

from pfaco_ros.core.errors import WorldError
from pfaco_ros.core.files import MAX_IMAGE_BYTES, MAX_OCTOMAP_BYTES, MAX_YAML_BYTES
from pfaco_ros.core.movingai import load_any
from pfaco_ros.core.world import load_world_file
import pytest

MAP_KEYS = 'resolution: 0.5\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n' \
           'free_thresh: 0.25\n'
ALIAS_BOMB = ''.join([f'l{k}: &l{k} [' + ', '.join([f'*l{k - 1}'] * 9) + ']\n'
                      for k in range(1, 10)])
ALIAS_BOMB = 'l0: &l0 [lol]\n' + ALIAS_BOMB + 'resolution: *l9\n'


def bytes_file(data):
    def make(path):
        path.write_bytes(data)
        return path
    return make


def text_file(text):
    return bytes_file(text.encode('utf-8'))


def link_to(target):
    def make(path):
        os.symlink(target, path)
        return path
    return make


def fifo(path):
    os.mkfifo(path)
    return path


def directory(path):
    path.mkdir()
    return path


def sparse(size):
    def make(path):
        with open(path, 'wb') as f:
            f.truncate(size)
        return path
    return make


def missing(path):
    return path


def with_image(make_image):
    """Return a maker of a map_server YAML whose image ``make_image`` makes."""
    def make(path):
        image = make_image(path.parent / 'image.pgm')
        path.write_text(f'image: {image}\n' + MAP_KEYS)
        return path
    return make


YAML_CASES = [
    ('binary', bytes_file(b'\xff\xfe\x00\x01' + bytes(range(256)) * 8), 'is not UTF-8 text'),
    ('latin-1', bytes_file('frame_id: caf\xe9\nresolution: 0.5\n'.encode('latin-1')),
     r'is not UTF-8 text \(byte 0xe9 at offset 13\)'),
    ('NUL byte', text_file('resolution: 0.5\x00\n'), 'not valid YAML'),
    ('/dev/urandom', lambda path: '/dev/urandom', 'it is a character device'),
    ('link to /dev/zero', link_to('/dev/zero'), 'it is a character device'),
    # libyaml itself stops flow collections at 1000 levels, and these loaders at 64.
    ('nested flow sequences', text_file('[' * 100000 + ']' * 100000), 'maximum nesting depth'),
    ('nested block sequences', text_file('- ' * 5000 + '1\n'), 'nests deeper than 64'),
    ('nested mappings', text_file('{a: ' * 5000 + '1' + '}' * 5000), 'nests deeper than 64'),
    ('alias bomb', text_file(ALIAS_BOMB), r'uses a YAML alias \(\*l0\)'),
    ('FIFO', fifo, r'it is a FIFO \(named pipe\), not a file'),
    ('directory', directory, 'it is a directory, not a file'),
    ('huge', sparse(MAX_YAML_BYTES + 1), f'more than the limit of {MAX_YAML_BYTES} bytes'),
    ('missing', missing, 'cannot read world file: No such file or directory'),
    ('image /dev/urandom', with_image(lambda p: '/dev/urandom'), 'map image: it is a character'),
    ('image FIFO', with_image(fifo), 'map image: it is a FIFO'),
    ('image directory', with_image(directory), 'map image: it is a directory'),
    ('image huge', with_image(sparse(MAX_IMAGE_BYTES + 1)),
     f'more than the limit of {MAX_IMAGE_BYTES}'),
    ('image binary junk', with_image(bytes_file(os.urandom(4096))),
     'not a map image Pillow can read'),
]
OCTOMAP_CASES = [
    ('FIFO', fifo, 'it is a FIFO'),
    ('link to /dev/urandom', link_to('/dev/urandom'), 'it is a character device'),
    ('directory', directory, 'it is a directory'),
    ('huge', sparse(MAX_OCTOMAP_BYTES + 1), f'more than the limit of {MAX_OCTOMAP_BYTES} bytes'),
    ('missing', missing, 'No such file or directory'),
]
MOVINGAI_CASES = [
    ('FIFO', fifo, 'it is a FIFO'),
    ('link to /dev/urandom', link_to('/dev/urandom'), 'it is a character device'),
    ('binary', bytes_file(os.urandom(4096)), 'x.map'),
]


def load_within(load, path, timeout=30.0):
    """Run ``load(path)`` in a thread; return what it raised, failing if it blocks."""
    out = {}

    def run():
        try:
            load(path)
        except BaseException as exc:  # noqa: B902 - the test inspects whatever it is
            out['exc'] = exc

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout)
    assert not thread.is_alive(), f'loading {path} blocked for {timeout} s'
    assert 'exc' in out, f'{path} was accepted'
    return out['exc']


def check(exc, path, message):
    assert isinstance(exc, WorldError), f'{type(exc).__name__}: {exc}'
    text = str(exc)
    assert str(path) in text and '\n' not in text, text
    import re
    assert re.search(message, text), text


@pytest.mark.parametrize('name, make, message', YAML_CASES, ids=[c[0] for c in YAML_CASES])
def test_unreadable_yaml_world_files(tmp_path, name, make, message):
    path = make(tmp_path / 'world.yaml')
    exc = load_within(load_world_file, str(path))
    check(exc, '/dev/urandom' if name.startswith('image /dev') else path.parent
          if name.startswith('image') else path, message)


@pytest.mark.parametrize('name, make, message', OCTOMAP_CASES,
                         ids=[c[0] for c in OCTOMAP_CASES])
def test_unreadable_octomap_files(tmp_path, name, make, message):
    path = make(tmp_path / 'world.bt')
    check(load_within(load_world_file, str(path)), path, message)


@pytest.mark.parametrize('name, make, message', MOVINGAI_CASES,
                         ids=[c[0] for c in MOVINGAI_CASES])
def test_unreadable_movingai_files(tmp_path, name, make, message):
    path = make(tmp_path / 'x.map')
    check(load_within(load_any, str(path)), path, message)
