#!/usr/bin/env python3
"""World files: load times of real maps, and how fast unreadable files are refused.

Three tables:

1. real maps (test/data): map_server depot and tb3_sandbox, OctoMap geb079 at several
   voxel sizes: cells and load time (median of ``--repeat`` loads);
2. the unreadable-file matrix of test/test_unreadable_files.py, each case loaded in a
   thread: the time until the one-line error (a case still loading after ``--timeout``
   seconds is reported as blocked);
3. the installed ``planner_node`` started as a process with an unreadable ``world_file``
   (FIFO, /dev/urandom, alias bomb): the time from spawn to its ``world_file refused``
   line and to its ``planning with`` line (the node is up, answering NO_MAP), and whether
   stderr holds a traceback. Needs ``source install/setup.bash``; skipped otherwise.

Usage (from the repository root)::

    PYTHONPATH=. python3 bench/world_files.py
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import _machine as mc
import _tables as tb

from pfaco_ros.core.movingai import load_any
from pfaco_ros.core.world import load_world_file

ROOT = Path(__file__).resolve().parent.parent


def _test_module(name: str):
    """Import ``test/<name>.py`` by its path, leaving ``sys.path`` alone."""
    spec = importlib.util.spec_from_file_location(name, ROOT / 'test' / f'{name}.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: The unreadable-file matrix, which lives with its tests.
cases = _test_module('test_unreadable_files')

REAL = [('nav2/depot.yaml', {'robot_radius': 0.3}),
        ('nav2/tb3_sandbox.yaml', {'robot_radius': 0.3}),
        ('octomap/geb079.bt', {}),
        ('octomap/geb079.bt', {'resolution': 0.16}),
        ('octomap/geb079.bt', {'resolution': 0.32, 'robot_radius': 0.3})]


def real_maps(repeat: int) -> tb.Table:
    """Time the loads of the real maps in test/data."""
    t = tb.Table(['file', 'options', 'cells', 'voxel [m]', 'load [s]'], 'Real maps')
    for name, kw in REAL:
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            world = load_world_file(str(ROOT / 'test' / 'data' / name), **kw)
            times.append(time.perf_counter() - t0)
        t.add(name, ', '.join(f'{k}={v}' for k, v in kw.items()) or '-',
              'x'.join(map(str, world.shape)), f'{world.resolution:g}',
              f'{statistics.median(times):.3f}')
    return t


def _timed(load, path, timeout):
    out = {}

    def run():
        t0 = time.perf_counter()
        try:
            load(path)
            out['result'] = 'accepted'
        except BaseException as exc:  # noqa: B902 - reported, whatever it is
            out['result'] = f'{type(exc).__name__}: {exc}'
        out['seconds'] = time.perf_counter() - t0

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        return None, f'blocked for more than {timeout} s'
    return out['seconds'], out['result']


def matrix(timeout: float) -> tb.Table:
    """Time every case of the unreadable-file matrix."""
    t = tb.Table(['loader', 'case', 'time [ms]', 'result'], 'Unreadable files')
    groups = [('world.yaml', load_world_file, cases.YAML_CASES),
              ('world.bt', load_world_file, cases.OCTOMAP_CASES),
              ('x.map', load_any, cases.MOVINGAI_CASES)]
    for name, load, rows in groups:
        for case, make, _ in rows:
            with tempfile.TemporaryDirectory() as tmp:
                path = make(Path(tmp) / name)
                seconds, result = _timed(load, str(path), timeout)
            result = result.replace(tmp, '<tmp>')
            t.add(name, case, '—' if seconds is None else f'{seconds * 1e3:.1f}',
                  result[:110] + ('...' if len(result) > 110 else ''))
    return t


def node_starts(timeout: float) -> tb.Table:
    """Start the installed planner_node on unreadable world files."""
    t = tb.Table(['world_file', 'refused line [s]', 'node up [s]', 'traceback', 'exit'],
                 'planner_node with an unreadable world_file')
    node = ROOT / 'install' / 'pfaco_ros' / 'lib' / 'pfaco_ros' / 'planner_node'
    if not node.exists():
        t.note('skipped: no install/ (run make build and source install/setup.bash)')
        return t
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=os.environ.get('ROS_DOMAIN_ID', '71'))
    for case, make in (('FIFO', cases.fifo), ('/dev/urandom', cases.link_to('/dev/urandom')),
                       ('alias bomb', cases.text_file(cases.ALIAS_BOMB))):
        with tempfile.TemporaryDirectory() as tmp:
            path = make(Path(tmp) / 'world.yaml')
            t0 = time.perf_counter()
            proc = subprocess.Popen([str(node), '--ros-args', '-p', f'world_file:={path}'],
                                    env=env, stderr=subprocess.PIPE, text=True)
            refused = up = None
            lines = []
            while time.perf_counter() - t0 < timeout:
                line = proc.stderr.readline()
                if not line:
                    break
                lines.append(line)
                if refused is None and 'world_file refused' in line:
                    refused = time.perf_counter() - t0
                if 'planning with' in line:
                    up = time.perf_counter() - t0
                    break
            proc.send_signal(2)
            try:
                rest = proc.communicate(timeout=10)[1]
            except subprocess.TimeoutExpired:
                proc.kill()
                rest = proc.communicate()[1]
            text = ''.join(lines) + (rest or '')
            t.add(case, '—' if refused is None else f'{refused:.2f}',
                  '—' if up is None else f'{up:.2f}', 'Traceback' in text, proc.returncode)
    return t


def main() -> int:
    """Print the three tables."""
    p = tb.bench_parser(__doc__)
    p.add_argument('--repeat', type=int, default=3, help='loads per real map (median)')
    p.add_argument('--timeout', type=float, default=10.0, help='blocked after [s]')
    args = p.parse_args()
    print(mc.machine_markdown())
    for table in (real_maps(args.repeat), matrix(args.timeout), node_starts(30.0)):
        print()
        print(table.text())
    return 0


if __name__ == '__main__':
    sys.exit(main())
