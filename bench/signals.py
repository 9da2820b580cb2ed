#!/usr/bin/env python3
"""One signal always stops the node: start / plan / signal cycles of the installed node.

Each cycle starts the installed ``planner_node`` (``lib/pfaco_ros/planner_node`` of the
colcon install space) on loopback DDS with a colony that plans for ``max_planning_time``
(0.5 s), brings it to a phase and sends one signal:

* ``start-up``: at a random delay of 0 to ``--startup-max`` seconds after the start,
  usually before ``plan_path`` is served (imports, world, warm-up);
* ``idle``: 0-1 s after ``plan_path`` answered a first short call;
* ``mid-plan``: 0-0.4 s after the first convergence sample of a running plan;
* ``after reply``: 0-0.2 s after a plan's answer arrived.

Signal kinds (a cycle's kind and phase are drawn at random, seeded):

* ``SIGINT python`` / ``SIGTERM python``: the node is this script's child;
* ``SIGINT bash &`` / ``SIGTERM bash &``: the node is a bash script's ``cmd &`` (so it
  inherits SIGINT *ignored*, as any background job of a non-interactive shell), and its
  exit code is the one bash's ``wait`` reports.

A cycle *hangs* when the node has not exited ``--hang`` seconds after the signal (it is
then killed). The table per kind gives cycles, hangs, the exit codes seen, the longest
stop (signal to exit) and how many stops took over 2 s or printed a traceback.

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/signals.py                  # 500 cycles (about 30 min on 2 cores)
    python3 bench/signals.py --cycles 40      # a quick look

Exit code 0 when no cycle hung, every exit code was 0, every stop took under 2 s and no
traceback was printed; 1 otherwise.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional

from _machine import command_line
from _tables import bench_parser, progress, Table
from pfaco_ros.spinner import Spinner
from soak import node_executable

KINDS = ('SIGINT python', 'SIGTERM python', 'SIGINT bash &', 'SIGTERM bash &')
PHASES = ('start-up', 'idle', 'mid-plan', 'after reply')
NODE_ARGS = ['--ros-args', '-p', 'colony.ants:=10', '-p', 'colony.iterations:=1000000',
             '-p', 'max_planning_time:=0.5', '-p', 'smooth:=false']
#: bash starts the node as a background job and reports its pid and exit code.
BASH = '"$@" >"$PFACO_LOG" 2>&1 & echo "pid $!"; wait "$!"; echo "rc $?"'


class Node:
    """One planner_node, started directly or as a bash script's background job."""

    def __init__(self, exe: str, via_bash: bool) -> None:
        self.log = tempfile.NamedTemporaryFile('w+', suffix='.log', delete=False)
        self.via_bash = via_bash
        self.code: Optional[int] = None
        self._exited = threading.Event()
        if via_bash:
            env = dict(os.environ, PFACO_LOG=self.log.name)
            self.proc = subprocess.Popen(['bash', '-c', BASH, 'bash', exe] + NODE_ARGS,
                                         env=env, stdout=subprocess.PIPE, text=True)
            self.pid = int(self.proc.stdout.readline().split()[1])
            threading.Thread(target=self._read_rc, daemon=True).start()
        else:
            self.proc = subprocess.Popen([exe] + NODE_ARGS, stdout=self.log,
                                         stderr=subprocess.STDOUT)
            self.pid = self.proc.pid
            threading.Thread(target=self._wait, daemon=True).start()

    def _read_rc(self) -> None:
        for line in self.proc.stdout:
            if line.startswith('rc '):
                code = int(line.split()[1])
                # bash reports death by signal N as 128 + N; show it as Popen does (-N).
                self.code = -(code - 128) if code > 128 else code
                self._exited.set()
        self.proc.wait()
        self._exited.set()

    def _wait(self) -> None:
        self.code = self.proc.wait()
        self._exited.set()

    def stop(self, sig: int, hang: float) -> Optional[float]:
        """Send ``sig``; return seconds until the node exited, None if it hung (killed)."""
        t0 = time.monotonic()
        try:
            os.kill(self.pid, sig)
        except ProcessLookupError:
            pass
        if self._exited.wait(hang):
            return time.monotonic() - t0
        try:
            os.kill(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self._exited.wait(10.0)
        return None

    def reap(self) -> bool:
        """Make sure the node is gone (SIGKILL); return True if it was still running."""
        try:
            os.kill(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            return False
        return True

    def output(self) -> str:
        self.log.seek(0)
        text = self.log.read()
        self.log.close()
        os.unlink(self.log.name)
        return text


def bash_background_ignores_sigint() -> bool:
    """Return True if a bash script's ``cmd &`` starts ``cmd`` with SIGINT ignored."""
    out = subprocess.run(['bash', '-c', 'grep SigIgn /proc/self/status & wait'],
                         capture_output=True, text=True, check=True).stdout
    return bool(int(out.split()[1], 16) & (1 << (signal.SIGINT - 1)))


class Peer:
    """The bench's side of DDS: a plan_path client and the convergence samples."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.context import Context
        from std_msgs.msg import Float64MultiArray
        from nav_msgs.srv import GetPlan

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('signals_bench', context=self.context)
        self.client = self.node.create_client(GetPlan, '/plan_path')
        self.samples = threading.Event()
        self.node.create_subscription(Float64MultiArray, '/planner_node/convergence',
                                      lambda _: self.samples.set(), 100)
        self._spinner = Spinner(self.context, [self.node], threads=1)

    def call(self, start, goal):
        """Send a plan_path call; return an Event set when it is answered."""
        from nav_msgs.srv import GetPlan
        from pfaco_ros import conversions as conv
        stamp = self.node.get_clock().now().to_msg()
        future = self.client.call_async(GetPlan.Request(
            start=conv.point_to_pose(start, 'map', stamp),
            goal=conv.point_to_pose(goal, 'map', stamp)))
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        return done

    def close(self) -> None:
        import rclpy
        self._spinner.close(2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def bring_to(phase: str, peer: Peer, rng: random.Random, start, goal, startup_max: float):
    """Bring the node just started to ``phase``; return what was reached ('' if all)."""
    if phase == 'start-up':
        time.sleep(rng.uniform(0.0, startup_max))
        return ''
    if not peer.client.wait_for_service(timeout_sec=60.0):
        return 'no service'
    peer.samples.clear()
    answered = peer.call(start, goal)
    if phase == 'mid-plan':
        if not peer.samples.wait(60.0):
            return 'no sample'
        time.sleep(rng.uniform(0.0, 0.4))
        return ''
    if not answered.wait(60.0):
        return 'no answer'
    time.sleep(rng.uniform(0.0, 1.0) if phase == 'idle' else rng.uniform(0.0, 0.2))
    return ''


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__, argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument('--cycles', type=int, default=500)
    p.add_argument('--kinds', default=','.join(KINDS), help='comma-separated subset')
    p.add_argument('--hang', type=float, default=10.0, help='a stop longer than this hangs [s]')
    p.add_argument('--startup-max', type=float, default=1.5,
                   help='latest start-up signal after the start [s]')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default 233)')
    p.add_argument('--executable', default=None, help='planner_node (default: installed)')
    args = p.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # loopback only
    os.environ['ROS_DOMAIN_ID'] = str(args.domain if args.domain is not None else 233)
    kinds = [k.strip() for k in args.kinds.split(',')]
    exe = node_executable(args.executable)
    from pfaco_ros.core.world import load_world_file
    from pfaco_ros.resources import default_world_path
    world = load_world_file(default_world_path())

    rng = random.Random(args.seed)
    peer = Peer()
    rows: Dict[str, Dict[str, list]] = defaultdict(lambda: defaultdict(list))
    problems: List[str] = []
    bar = progress(total=args.cycles, desc='cycles')
    try:
        for n in range(args.cycles):
            kind, phase = rng.choice(kinds), rng.choice(PHASES)
            node = Node(exe, via_bash=kind.endswith('&'))
            missed = bring_to(phase, peer, rng, world.start, world.goal, args.startup_max)
            sig = signal.SIGINT if kind.startswith('SIGINT') else signal.SIGTERM
            took = node.stop(sig, args.hang)
            out = node.output()
            if node.reap():     # a stray node would answer the next cycle's calls
                missed += ', still running after its exit code (killed)'
            row = rows[kind][phase]
            row.append((took, node.code, 'Traceback' in out))
            if took is None or node.code != 0 or took > 2.0 or 'Traceback' in out or missed:
                problems.append(f'cycle {n} {kind} {phase}: stop {took} s, exit {node.code}'
                                f'{", " + missed if missed else ""}; log tail: '
                                + ' | '.join(out.strip().splitlines()[-3:]))
            bar.update()
    finally:
        bar.close()
        peer.close()

    ok = True
    for kind in kinds:
        table = Table(['phase', 'cycles', 'hangs', 'exit codes', 'max stop [s]', '> 2 s',
                       'tracebacks'], title=f'{kind}')
        everything = []
        for phase in PHASES + ('all',):
            got = everything if phase == 'all' else rows[kind][phase]
            if phase != 'all':
                everything.extend(got)
            if not got:
                continue
            stops = [t for t, _, _ in got if t is not None]
            codes = sorted({c for _, c, _ in got}, key=lambda c: (c is None, c))
            hangs = sum(t is None for t, _, _ in got)
            slow = sum(t is not None and t > 2.0 for t, _, _ in got)
            tracebacks = sum(tb for _, _, tb in got)
            ok &= hangs == 0 and codes == [0] and slow == 0 and tracebacks == 0
            table.add(phase, len(got), hangs, ' '.join(map(str, codes)),
                      f'{max(stops):.2f}' if stops else '—', slow, tracebacks)
        if kind.endswith('&'):
            table.note('bash starts a background job with SIGINT ignored: '
                       f'{bash_background_ignores_sigint()} (SigIgn of /proc/PID/status)')
        print()
        print(table.text())
    for text in problems[:20]:
        print('PROBLEM', text)
    print(f'\nresult: {"PASS" if ok else "FAIL"}; measured while the machine was shared')
    print(f'command: {command_line()}')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
