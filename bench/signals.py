#!/usr/bin/env python3
"""One signal always stops the node: start / plan / signal cycles of the installed node.

Each cycle starts the installed ``planner_node`` (``lib/pfaco_ros/planner_node`` of the
colcon install space) on loopback DDS with a colony that plans for ``max_planning_time``
(0.5 s), brings it to a phase and sends one signal:

* ``start-up``: at a random delay of 0 to ``--startup-max`` seconds after the process
  runs Python (``env`` has blocked the signals and exec'd it; before that is the exec
  window, below), usually before ``plan_path`` is served (imports, world, warm-up);
* ``idle``: 0-1 s after ``plan_path`` answered a first short call;
* ``mid-plan``: 0-0.4 s after the first convergence sample of a running plan;
* ``after reply``: 0-0.2 s after a plan's answer arrived.

Signal kinds (a cycle's kind and phase are drawn at random, seeded):

* ``SIGINT python`` / ``SIGTERM python``: the node is this script's child;
* ``SIGINT bash &`` / ``SIGTERM bash &``: the node is a bash script's ``cmd &`` (so it
  inherits SIGINT *ignored*, as any background job of a non-interactive shell), and its
  exit code is the one bash's ``wait`` reports.

A cycle *hangs* when the node has not exited ``--hang`` seconds after the signal; py-spy
(bench/requirements.txt) then dumps its threads into the report before it is killed. The
table per kind gives cycles, hangs, the exit codes seen, the stop time (signal to exit:
median, p99, max), how many stops took over 2 s or printed a traceback, and where the
time went: the node runs with ``PFACO_STOP_TRACE=1`` and prints the monotonic times of
its stop's steps (signal handled, planner thread stopped, node destroyed), which are set
against the time the signal was sent. The bench's ``plan_path`` client re-sends a call
the fresh node has not answered within 2 s (4 s more, ...; a fresh server's first response
can be lost in DDS discovery, docs/robustness.md, "A call that gets no answer"); the
report counts the copies.

``--window`` measures instead how soon after the start a signal is taken at all: the
kernel delivers it from the exec on, and until the first instructions of ``env`` block
it (the installed ``planner_node`` starts as ``env --block-signal=INT,TERM python``),
SIGTERM kills the process and SIGINT inherited as ignored is discarded.

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/signals.py                  # 500 cycles (about 30 min on 2 cores)
    python3 bench/signals.py --cycles 40      # a quick look
    python3 bench/signals.py --window         # the exec window (about a minute)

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
from typing import Dict, List, NamedTuple, Optional

from _machine import command_line, loopback_dds
from _tables import bench_parser, fmt_time, progress, Table
import numpy as np
from pfaco_ros.service_client import RESEND_AFTER
from pfaco_ros.spinner import Spinner
from soak import node_executable, SEND_TIMEOUT

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))
from test_node_process import wait_for_python  # noqa: E402  (test/, one rule for both)

KINDS = ('SIGINT python', 'SIGTERM python', 'SIGINT bash &', 'SIGTERM bash &')
PHASES = ('start-up', 'idle', 'mid-plan', 'after reply')
NODE_ARGS = ['--ros-args', '-p', 'colony.ants:=10', '-p', 'colony.iterations:=1000000',
             '-p', 'colony.patience:=0', '-p', 'max_planning_time:=0.5', '-p', 'smooth:=false']
#: bash starts the node as a background job and reports its pid and exit code.
BASH = '"$@" >"$PFACO_LOG" 2>&1 & echo "pid $!"; wait "$!"; echo "rc $?"'
#: How node_process prints the steps of a stop (PFACO_STOP_TRACE=1).
TRACE = 'planner_node: stop-trace '
#: The steps, in the order of the stop, as the tables show them.
STEPS = ('signal handled', 'planner stopped', 'stopped')


class Cycle(NamedTuple):
    """What one cycle saw."""

    took: Optional[float]       # signal sent to exit [s]; None: hung
    code: Optional[int]         # exit code (-N: killed by signal N)
    traceback: bool
    steps: Dict[str, float]     # signal sent to each stop-trace step [s]


class Node:
    """One planner_node, started directly or as a bash script's background job."""

    def __init__(self, exe: str, via_bash: bool) -> None:
        self.log = tempfile.NamedTemporaryFile('w+', suffix='.log', delete=False)
        self.via_bash = via_bash
        self.code: Optional[int] = None
        self._exited = threading.Event()
        env = dict(os.environ, PFACO_LOG=self.log.name, PFACO_STOP_TRACE='1')
        if via_bash:
            self.proc = subprocess.Popen(['bash', '-c', BASH, 'bash', exe] + NODE_ARGS,
                                         env=env, stdout=subprocess.PIPE, text=True)
            self.pid = int(self.proc.stdout.readline().split()[1])
            threading.Thread(target=self._read_rc, daemon=True).start()
        else:
            self.proc = subprocess.Popen([exe] + NODE_ARGS, stdout=self.log,
                                         stderr=subprocess.STDOUT, env=env)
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
        self.sent = time.monotonic()
        try:
            os.kill(self.pid, sig)
        except ProcessLookupError:
            pass
        if self._exited.wait(hang):
            return time.monotonic() - self.sent
        self.dump = py_spy_dump(self.pid)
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

    def steps(self, text: str) -> Dict[str, float]:
        """Seconds from the signal to each step of the node's stop-trace lines."""
        out = {}
        for line in text.splitlines():
            if line.startswith(TRACE):
                what, t = line[len(TRACE):].rsplit(' ', 1)
                out.setdefault(what, float(t) - self.sent)
        return out

    def output(self) -> str:
        self.log.seek(0)
        text = self.log.read()
        self.log.close()
        os.unlink(self.log.name)
        return text


def py_spy_dump(pid: int) -> str:
    """Return ``py-spy dump`` of a hanging node (its threads' stacks), or why there is none."""
    try:
        return subprocess.run(['py-spy', 'dump', '--pid', str(pid)], capture_output=True,
                              text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        return f'(no py-spy dump: {exc})'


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
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray
        from nav_msgs.srv import GetPlan
        from pfaco_ros.service_client import ResendingClient

        self.context = Context()
        # No rclpy signal handler: Ctrl-C raises KeyboardInterrupt here, and the bench ends.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('signals_bench', context=self.context)
        # Re-sends until the node's first answer arrives (a fresh server's first response
        # can be lost in DDS discovery, pfaco_ros.service_client); ``resends`` counts it.
        self.client = ResendingClient(self.node, GetPlan, '/plan_path')
        self.samples = threading.Event()
        self.node.create_subscription(Float64MultiArray, '/planner_node/convergence',
                                      lambda _: self.samples.set(), 100)
        self._spinner = Spinner(self.context, [self.node], threads=1)

    def call(self, start, goal):
        """Send a plan_path call; return an Event set when it is answered."""
        from pfaco_ros import conversions as conv
        future = self.client.call_async(conv.plan_request(
            start, goal, frame_id='map', stamp=self.node.get_clock().now().to_msg()))
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        return done

    def close(self) -> None:
        import rclpy
        self._spinner.close(2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def bring_to(phase: str, pid: int, peer: Peer, rng: random.Random, start, goal,
             startup_max: float):
    """Bring the node just started to ``phase``; return what was reached ('' if all)."""
    if phase == 'start-up':
        wait_for_python(pid)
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


def exec_window(exe: str, trials: int = 10) -> int:
    """Print how often a signal at a delay after the start is not taken by the node."""
    table = Table(['delay after Popen [ms]', 'SIGTERM: killed', 'SIGINT ignored: lost'],
                  title=f'exec window of {exe}')
    for delay in (0.0, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.02):
        bad = []
        for sig, ignored in ((signal.SIGTERM, False), (signal.SIGINT, True)):
            n = 0
            for _ in range(trials):
                proc = subprocess.Popen(
                    [exe] + NODE_ARGS, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                    preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
                    if ignored else None)
                time.sleep(delay)
                os.kill(proc.pid, sig)
                try:
                    n += proc.wait(3.0) != 0
                except subprocess.TimeoutExpired:   # the signal is lost: the node runs on
                    n += 1
                    proc.kill()
                    proc.wait()
            bad.append(f'{n} of {trials}')
        table.add(f'{delay * 1e3:.1f}', *bad)
    print(table.text())
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    print(f'load average at the end {load}; command: {command_line()}')
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__, argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument('--cycles', type=int, default=500)
    p.add_argument('--kinds', default=','.join(KINDS), help='comma-separated subset')
    p.add_argument('--hang', type=float, default=10.0, help='a stop longer than this hangs [s]')
    p.add_argument('--startup-max', type=float, default=1.5,
                   help='latest start-up signal after the start [s]')
    p.add_argument('--window', action='store_true',
                   help='measure the exec window instead (signals 0.5-20 ms after the start)')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default 233)')
    p.add_argument('--executable', default=None, help='planner_node (default: installed)')
    args = p.parse_args(argv)
    loopback_dds(args.domain if args.domain is not None else 233)
    kinds = [k.strip() for k in args.kinds.split(',')]
    exe = node_executable(args.executable)
    if args.window:
        return exec_window(exe)
    from pfaco_ros.core.world import load_world_file
    from pfaco_ros.resources import default_world_path
    world = load_world_file(default_world_path())

    rng = random.Random(args.seed)
    peer = Peer()
    rows: Dict[str, Dict[str, list]] = defaultdict(lambda: defaultdict(list))
    problems: List[str] = []
    refused = 0     # responses rmw_fastrtps refused to send (the node logs each one)
    bar = progress(total=args.cycles, desc='cycles')
    try:
        for n in range(args.cycles):
            kind, phase = rng.choice(kinds), rng.choice(PHASES)
            node = Node(exe, via_bash=kind.endswith('&'))
            peer.client.expect_new_server()
            missed = bring_to(phase, node.pid, peer, rng, world.start, world.goal,
                              args.startup_max)
            sig = signal.SIGINT if kind.startswith('SIGINT') else signal.SIGTERM
            took = node.stop(sig, args.hang)
            out = node.output()
            refused += out.count(SEND_TIMEOUT)
            if node.reap():     # a stray node would answer the next cycle's calls
                missed += ', still running after its exit code (killed)'
            rows[kind][phase].append(Cycle(took, node.code, 'Traceback' in out,
                                           node.steps(out)))
            if took is None or node.code != 0 or took > 2.0 or 'Traceback' in out or missed:
                steps = ', '.join(f'{k} +{v:.3f} s' for k, v in node.steps(out).items())
                problems.append(f'cycle {n} {kind} {phase}: stop {took} s, exit {node.code}'
                                f'{", " + missed if missed else ""}; steps: {steps}; log tail: '
                                + ' | '.join(out.strip().splitlines()[-4:])
                                + (f'\n{node.dump}' if took is None else ''))
            bar.update()
    finally:
        bar.close()
        peer.close()

    ok = True
    for kind in kinds:
        table = Table(['phase', 'cycles', 'hangs', 'exit codes', 'stop median', 'p99', 'max',
                       '> 2 s', 'tracebacks'] + [f'{s} (max)' for s in STEPS], title=kind)
        everything: List[Cycle] = []
        for phase in PHASES + ('all',):
            got = everything if phase == 'all' else rows[kind][phase]
            if phase != 'all':
                everything.extend(got)
            if not got:
                continue
            stops = np.array([c.took for c in got if c.took is not None])
            codes = sorted({c.code for c in got}, key=lambda c: (c is None, c))
            hangs = sum(c.took is None for c in got)
            slow = int(np.sum(stops > 2.0))
            tracebacks = sum(c.traceback for c in got)
            ok &= hangs == 0 and codes == [0] and slow == 0 and tracebacks == 0
            q = [fmt_time(float(x)) for x in (np.median(stops), np.quantile(stops, 0.99),
                                              stops.max())] if stops.size else ['—'] * 3
            steps = [fmt_time(max((c.steps[s] for c in got if s in c.steps), default=None))
                     for s in STEPS]
            table.add(phase, len(got), hangs, ' '.join(map(str, codes)), *q, slow, tracebacks,
                      *steps)
        if kind.endswith('&'):
            table.note('bash starts a background job with SIGINT ignored: '
                       f'{bash_background_ignores_sigint()} (SigIgn of /proc/PID/status)')
        table.note('steps: seconds from the signal sent to the step in the node '
                   '(PFACO_STOP_TRACE); stop: to the exit the parent saw')
        print()
        print(table.text())
    for text in problems[:20]:
        print('PROBLEM', text)
    print(f'\nplan_path requests sent again (no answer within {RESEND_AFTER:g} s, then twice '
          f'as long, ...; a lost first response or a slow first plan): {peer.client.resends}; '
          f'responses the node\'s rmw refused to send ("{SEND_TIMEOUT}"): {refused}')
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    print(f'\nresult: {"PASS" if ok else "FAIL"}; load average at the end {load}')
    print(f'command: {command_line()}')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
