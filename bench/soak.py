#!/usr/bin/env python3
"""Soak of the installed planner_node: many plans by service and goals by topic (issue 5).

Starts the installed ``planner_node`` (``lib/pfaco_ros/planner_node`` of the colcon
install space, as ``ros2 run`` would) as a child process on loopback DDS with a small
colony, then, after a warm-up, runs rounds of

* ``--calls-per-round`` ``plan_path`` calls (one after the other) between random
  reachable start/goal pairs of the node's world; every answer must be a path from the
  request's start to its goal that is collision-free in that world (fcl);
* ``--goals-per-round`` goals on ``goal_pose`` in batches of ``--batch`` published at
  ``--rate`` Hz; after each batch the plan of its newest goal must arrive, and every plan
  received must end at one of the goals, start at the world's start and be free;

until ``--plans`` calls and ``--goals`` goals are done, or ``--max-time`` runs out (then
it reports itself incomplete). Any ERROR status on ``/diagnostics`` and any refused input
also counts as a failure. Resident memory (``VmRSS`` of ``/proc/PID/status``) and threads
of the node are read after the warm-up, every few rounds and at the end. The node is
stopped with SIGINT at the end and must exit with code 0.

Usage (from the repository root, after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/soak.py                 # 1,000 calls + 5,000 goals (minutes)
    python3 bench/soak.py --quick         # 100 calls + 500 goals

Exit code 0 when complete with no failure, memory growth under ``--max-growth`` and a
clean stop; 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Callable, Dict, List, Optional, Tuple

from _machine import command_line, loopback_dds, machine_description
from _tables import bench_parser, fmt_time, progress, Table
import numpy as np
from pfaco_ros.spinner import Spinner

DIAGNOSTICS_DEPTH = 1000
#: How rclpy reports (a RuntimeWarning on stderr) a response rmw_fastrtps refused to send.
SEND_TIMEOUT = 'failed to send response (timeout)'


def build_parser() -> argparse.ArgumentParser:
    p = bench_parser(__doc__, argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument('--plans', type=int, default=1000, help='plan_path calls after warm-up')
    p.add_argument('--goals', type=int, default=5000, help='goal_pose goals after warm-up')
    p.add_argument('--quick', action='store_true', help='100 calls and 500 goals')
    p.add_argument('--rounds', type=int, default=100, help='rounds the work is split into')
    p.add_argument('--warmup-rounds', type=int, default=5,
                   help='extra rounds before the memory baseline (not counted)')
    p.add_argument('--batch', type=int, default=10, help='goals per topic batch')
    p.add_argument('--rate', type=float, default=200.0, help='goals per second in a batch')
    p.add_argument('--ants', type=int, default=10, help='colony.ants of the node')
    p.add_argument('--iterations', type=int, default=10, help='colony.iterations of the node')
    p.add_argument('--no-smooth', action='store_true', help='smooth:=false on the node')
    add_soak_arguments(p, seed_of='the start/goal pairs', domain_default='200 + pid %% 30')
    p.add_argument('--json', metavar='FILE', help='also write the figures as JSON')
    return p


def add_soak_arguments(p: argparse.ArgumentParser, *, seed_of: str,
                       domain_default: str) -> None:
    """Add the options every soak has: limits, seed, DDS domain, the node to start."""
    p.add_argument('--timeout', type=float, default=30.0, help='per answer [s]')
    p.add_argument('--max-time', type=float, default=1800.0,
                   help='stop (incomplete) after this many seconds')
    p.add_argument('--max-growth', type=float, default=0.10,
                   help='largest accepted VmRSS growth, end vs after warm-up')
    p.add_argument('--seed', type=int, default=0, help=f'seed of {seed_of}')
    p.add_argument('--domain', type=int, default=None,
                   help=f'ROS_DOMAIN_ID (default: {domain_default})')
    p.add_argument('--executable', default=None,
                   help='planner_node to start (default: the installed one)')


# ------------------------------------------------------------------ node process
def node_executable(explicit: Optional[str]) -> str:
    return explicit if explicit else installed_executable('planner_node')


def installed_executable(name: str) -> str:
    """Return the path of the installed executable ``name`` (what ``ros2 run`` runs)."""
    from ament_index_python.packages import get_package_prefix
    path = os.path.join(get_package_prefix('pfaco_ros'), 'lib', 'pfaco_ros', name)
    if not os.access(path, os.X_OK):
        raise SystemExit(f'{path} is not installed: run `make build` and source '
                         'install/setup.bash')
    return path


def proc_status(pid: int) -> Dict[str, int]:
    """Return VmRSS [kB] and Threads of a process (from /proc/PID/status)."""
    out = {}
    with open(f'/proc/{pid}/status', encoding='ascii') as f:
        for line in f:
            key, _, value = line.partition(':')
            if key in ('VmRSS', 'Threads'):
                out[key] = int(value.split()[0])
    return out


def node_sample(pid: int) -> Dict[str, float]:
    """Return VmRSS [MB], threads and CPU seconds of a process."""
    st = proc_status(pid)
    return {'rss_mb': st['VmRSS'] / 1024.0, 'threads': st['Threads'],
            'cpu_s': cpu_seconds(pid)}


def cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat', encoding='ascii') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def start_session(exe: str, node_args: List[str], peer: Callable, domain=None):
    """Start the node and, in a fresh rclpy context, its peer; return (node, context, peer).

    ``peer(context)`` builds the bench's side (a :class:`Client`, ...). Undo in reverse:
    close the peer, ``rclpy.try_shutdown(context=context)``, ``node.stop()``.
    """
    import rclpy
    from rclpy.context import Context

    node = NodeProcess(exe, node_args)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    return node, context, peer(context)


class NodeProcess:
    """The installed planner_node as a child process, its stderr scanned for crashes."""

    def __init__(self, exe: str, node_args: List[str]) -> None:
        self._log = open(os.devnull, 'w')
        self.proc = subprocess.Popen([exe] + node_args, stdout=self._log,
                                     stderr=subprocess.PIPE, text=True)
        self.pid = self.proc.pid
        #: stderr lines of the node that show a traceback or a C++ terminate.
        self.errors_tail: List[str] = []
        #: Responses rmw refused to send: the client's response reader was not matched.
        self.send_timeouts = 0
        self._drain = threading.Thread(target=self._scan, daemon=True)
        self._drain.start()

    def _scan(self) -> None:
        for line in self.proc.stderr:
            if 'Traceback' in line or 'terminate' in line:
                self.errors_tail.append(line)
            elif SEND_TIMEOUT in line:
                self.send_timeouts += 1

    def stop(self) -> Tuple[Optional[int], float]:
        """Stop the node with SIGINT (killed after 10 s); return exit code and seconds."""
        exit_code, stop_s = self.proc.poll(), 0.0
        if exit_code is None:
            t_stop = time.monotonic()
            self.proc.send_signal(signal.SIGINT)
            try:
                exit_code = self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            stop_s = time.monotonic() - t_stop
        self._drain.join(2.0)
        self._log.close()
        return exit_code, stop_s


def report(tables: List[Table], failures: List[str], node: NodeProcess, *, complete: bool,
           growth: float, max_growth: float, exit_code: Optional[int]) -> bool:
    """Print the tables, the failures and the verdict; return True if the soak passed."""
    for table in tables:
        print()
        print(table.text())
    for text in failures[:20]:
        print('FAILURE', text)
    for line in node.errors_tail[:5]:
        print('NODE STDERR', line.rstrip())
    ok = (complete and not failures and growth < max_growth and exit_code == 0
          and not node.errors_tail)
    print(f'\nresult: {"PASS" if ok else "FAIL"} ({"complete" if complete else "INCOMPLETE"},'
          f' {len(failures)} failures, RSS growth {100 * growth:+.2f} %, exit code '
          f'{exit_code})')
    print(f'command: {command_line()}')
    return ok


# ------------------------------------------------------------------- the client
class Client:
    """The soak's side of DDS: a plan_path client, goal publisher, plan and status log."""

    def __init__(self, context) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import OccupancyGrid, Path
        from nav_msgs.srv import GetPlan
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from pfaco_ros.service_client import ResendingClient

        self.node = rclpy.create_node('soak_client', context=context)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.client = ResendingClient(self.node, GetPlan, '/plan_path')
        self.goal_pub = self.node.create_publisher(PoseStamped, '/goal_pose', 100)
        self.map_pub = self.node.create_publisher(OccupancyGrid, '/map', latched)
        self._cond = threading.Condition()
        self.plans: List[np.ndarray] = []
        self.errors: List[str] = []
        self.statuses = 0
        #: (version, setup_time_s) of every ``<node>: world`` status, in order.
        self.worlds: List[tuple] = []
        self.node.create_subscription(Path, '/plan', self._on_plan, latched)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      DIAGNOSTICS_DEPTH)
        self._spinner = Spinner(context, [self.node], threads=1)

    def _on_plan(self, msg) -> None:
        from pfaco_ros import conversions as conv
        with self._cond:
            self.plans.append(conv.path_to_points(msg))
            self._cond.notify_all()

    def _on_diagnostics(self, msg) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus
        with self._cond:
            for s in msg.status:
                self.statuses += 1
                if s.level == DiagnosticStatus.ERROR:
                    self.errors.append(f'{s.name}: {s.message}')
                elif s.name.endswith(': world'):
                    values = {kv.key: kv.value for kv in s.values}
                    self.worlds.append((int(values.get('version', -1)),
                                        float(values.get('setup_time_s', 'nan'))))
            self._cond.notify_all()

    def wait(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.2))
        return True

    def call(self, start, goal, timeout: float, stamps: Optional[List[str]] = None):
        """Call plan_path; return the path's points (None: no answer within ``timeout``).

        ``stamps``, if given, gets the request's goal stamp as the node reports it.
        """
        from pfaco_ros import conversions as conv
        stamp = self.node.get_clock().now().to_msg()
        if stamps is not None:
            stamps.append(conv.format_stamp(stamp))
        req = conv.plan_request(start, goal, frame_id='map', stamp=stamp)
        future = self.client.call_async(req)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            future.cancel()
            return None
        return conv.path_to_points(future.result().plan)

    def publish_goal(self, goal) -> str:
        """Publish ``goal`` on goal_pose stamped now; return the stamp as the node logs it."""
        from pfaco_ros import conversions as conv
        stamp = self.node.get_clock().now().to_msg()
        self.goal_pub.publish(conv.point_to_pose(goal, 'map', stamp))
        return conv.format_stamp(stamp)

    def close(self) -> None:
        self._spinner.close(5.0)
        self.node.destroy_node()


# ------------------------------------------------------------------------ soak
def reachable_points(planner, count: int, rng) -> np.ndarray:
    """Return ``count`` random points [m] reachable from the world's start."""
    world = planner.world
    start_cell = planner.snap(world.start, is_goal=False)
    out = []
    while len(out) < count:
        p = np.round(rng.uniform(world.origin, world.upper), 3)
        if not world.is_free(world.cell_of(p)):
            continue
        try:
            cell = planner.snap(p, is_goal=True)
        except Exception:  # a domain error: too close to an obstacle
            continue
        if planner.connected(start_cell, cell):
            out.append(p)
    return np.array(out)


class Soak:
    """Runs the rounds and keeps the figures."""

    def __init__(self, args, client: Client, planner, pid: int) -> None:
        self.args, self.client, self.planner, self.pid = args, client, planner, pid
        self.world = planner.world
        self.rng = np.random.default_rng(args.seed)
        self.failures: List[str] = []
        self.call_times: List[float] = []
        self.batch_times: List[float] = []
        self.calls = self.goals = self.batches = 0

    def fail(self, text: str) -> None:
        self.failures.append(text)

    def service_calls(self, n: int) -> None:
        points = reachable_points(self.planner, 2 * n, self.rng)
        for start, goal in zip(points[0::2], points[1::2]):
            t0 = time.perf_counter()
            seen = len(self.client.plans)
            pts = self.client.call(start, goal, self.args.timeout)
            self.call_times.append(time.perf_counter() - t0)
            self.calls += 1
            if pts is None:
                self.fail(f'call {self.calls}: no answer within {self.args.timeout} s')
            elif len(pts) < 2:
                self.fail(f'call {self.calls}: empty path {start} -> {goal}')
            elif not (np.allclose(pts[0], start) and np.allclose(pts[-1], goal)):
                self.fail(f'call {self.calls}: answer {pts[0]} -> {pts[-1]} for {start} -> '
                          f'{goal}')
            elif not self.planner.checker.path_free(pts):
                self.fail(f'call {self.calls}: path collides')
            # Service plans are published on plan too; wait for it, so that it is not
            # taken for a plan of the next goal batch.
            elif not self.client.wait(lambda: any(np.allclose(p[-1], goal) for p in
                                                  self.client.plans[seen:]), 5.0):
                self.fail(f'call {self.calls}: its plan was not published on plan')

    def topic_goals(self, n: int) -> None:
        goals = reachable_points(self.planner, n, self.rng)
        for k in range(0, n, self.args.batch):
            batch = goals[k:k + self.args.batch]
            seen = len(self.client.plans)
            t0 = time.perf_counter()
            for j, goal in enumerate(batch):
                self.client.publish_goal(goal)
                time.sleep(max(0.0, t0 + (j + 1) / self.args.rate - time.perf_counter()))
            self.goals += len(batch)
            self.batches += 1
            last = batch[-1]
            ok = self.client.wait(lambda: any(np.allclose(p[-1], last)
                                              for p in self.client.plans[seen:]),
                                  self.args.timeout)
            self.batch_times.append(time.perf_counter() - t0)
            if not ok:
                self.fail(f'batch {self.batches}: no plan for its newest goal')
            for pts in self.client.plans[seen:]:
                if not any(np.allclose(pts[-1], g) for g in batch):
                    self.fail(f'batch {self.batches}: a plan ends at {pts[-1]}, no goal')
                elif not np.allclose(pts[0], self.world.start):
                    self.fail(f'batch {self.batches}: a plan starts at {pts[0]}')
                elif not self.planner.checker.path_free(pts):
                    self.fail(f'batch {self.batches}: a plan collides')

    def memory(self) -> Dict[str, float]:
        return {'calls': self.calls, 'goals': self.goals, **node_sample(self.pid)}


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    if args.quick:
        args.plans, args.goals, args.rounds = 100, 500, 20
    args.rounds = max(1, min(args.rounds, args.plans, max(1, args.goals // args.batch)))
    domain = args.domain if args.domain is not None else 200 + os.getpid() % 30
    loopback_dds(domain)

    import rclpy

    from pfaco_ros.core.planner import Planner
    from pfaco_ros.core.world import load_world_file
    from pfaco_ros.resources import default_world_path

    world = load_world_file(default_world_path())
    planner = Planner(world)
    exe = node_executable(args.executable)
    node_args = ['--ros-args', '-p', f'colony.ants:={args.ants}',
                 '-p', f'colony.iterations:={args.iterations}',
                 '-p', f'smooth:={"false" if args.no_smooth else "true"}',
                 '-p', 'max_planning_time:=10.0']
    print(f'soak: {args.plans} calls + {args.goals} goals in {args.rounds} rounds after '
          f'{args.warmup_rounds} warm-up rounds; node colony {args.ants} ants x '
          f'{args.iterations} iterations, smooth {not args.no_smooth}; ROS_DOMAIN_ID='
          f'{domain}, loopback only; max {args.max_time:.0f} s', flush=True)
    node, ctx, client = start_session(exe, node_args, Client, domain=domain)
    t_start = time.monotonic()
    samples: List[Dict[str, float]] = []
    exit_code, stop_s = None, 0.0
    complete = False
    try:
        if not client.client.wait_for_service(timeout_sec=60.0):
            raise SystemExit('plan_path did not appear within 60 s')
        soak = Soak(args, client, planner, node.pid)
        per_calls = args.plans // args.rounds
        per_goals = (args.goals // args.rounds) // args.batch * args.batch
        bar = progress(total=args.warmup_rounds, desc='warm-up', unit='round')
        for _ in range(args.warmup_rounds):
            soak.service_calls(per_calls)
            soak.topic_goals(per_goals)
            bar.update()
        bar.close()
        warm_failures = list(soak.failures)
        soak.calls = soak.goals = soak.batches = 0
        soak.failures = []
        soak.call_times, soak.batch_times = [], []
        errors_before = len(client.errors)
        samples.append({'point': 'after warm-up', **soak.memory()})
        t0 = time.monotonic()
        bar = progress(total=args.rounds, desc='soak', unit='round')
        for r in range(args.rounds):
            if time.monotonic() - t_start > args.max_time:
                break
            calls = per_calls if r < args.rounds - 1 else args.plans - soak.calls
            goals = per_goals if r < args.rounds - 1 else args.goals - soak.goals
            soak.service_calls(calls)
            soak.topic_goals(goals)
            if (r + 1) % max(1, args.rounds // 5) == 0 and r + 1 < args.rounds:
                samples.append({'point': f'round {r + 1}', **soak.memory()})
            bar.update()
            bar.set_postfix_str(f'failures {len(soak.failures)}, '
                                f'RSS {samples[-1]["rss_mb"]:.0f} MB')
        bar.close()
        elapsed = time.monotonic() - t0
        complete = soak.calls >= args.plans and soak.goals >= args.goals
        samples.append({'point': 'end', **soak.memory()})
        for text in client.errors[errors_before:]:
            soak.fail(f'ERROR status: {text}')
    finally:
        client.close()
        rclpy.try_shutdown(context=ctx)
        exit_code, stop_s = node.stop()

    # ------------------------------------------------------------------ report
    growth = samples[-1]['rss_mb'] / samples[0]['rss_mb'] - 1.0
    calls_t = np.array(soak.call_times or [np.nan])
    batch_t = np.array(soak.batch_times or [np.nan])
    work = Table(['work', 'count', 'failures', 'median', 'p99', 'max', 'rate'],
                 title='Soak of planner_node')
    call_failures = [f for f in soak.failures if f.startswith('call')]
    batch_failures = [f for f in soak.failures if f.startswith('batch')]
    other = [f for f in soak.failures if f not in call_failures + batch_failures]
    work.add('plan_path calls', soak.calls, len(call_failures),
             fmt_time(float(np.median(calls_t))), fmt_time(float(np.quantile(calls_t, 0.99))),
             fmt_time(float(calls_t.max())), f'{soak.calls / elapsed:.1f} /s')
    work.add(f'goal_pose goals ({soak.batches} batches of {args.batch} at '
             f'{args.rate:.0f} Hz)', soak.goals, len(batch_failures),
             fmt_time(float(np.median(batch_t))), fmt_time(float(np.quantile(batch_t, 0.99))),
             fmt_time(float(batch_t.max())), f'{soak.goals / elapsed:.1f} /s')
    work.add('ERROR statuses / refused inputs', '', len(other), '', '', '', '')
    work.note(f'time per batch: from its first goal to the plan of its newest goal; '
              f'{elapsed:.0f} s of soak after the warm-up ({len(warm_failures)} '
              f'failures in the warm-up); {client.statuses} /diagnostics statuses received')
    mem = Table(['point', 'calls', 'goals', 'VmRSS [MB]', 'threads', 'CPU [s]'],
                title='Node process')
    for s in samples:
        mem.add(s['point'], s['calls'], s['goals'], f'{s["rss_mb"]:.1f}', s['threads'],
                f'{s["cpu_s"]:.1f}')
    mem.note(f'VmRSS growth, end vs after warm-up: {100 * growth:+.2f} % (limit '
             f'{100 * args.max_growth:.0f} %); stop by SIGINT: exit code {exit_code} in '
             f'{stop_s:.2f} s')
    ok = report([work, mem], soak.failures, node, complete=complete, growth=growth,
                max_growth=args.max_growth, exit_code=exit_code)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump({'command': command_line(), 'machine': machine_description(),
                       'calls': soak.calls, 'goals': soak.goals, 'failures': soak.failures,
                       'elapsed_s': elapsed, 'memory': samples, 'rss_growth': growth,
                       'exit_code': exit_code, 'stop_s': stop_s,
                       'call_s': calls_t.tolist(), 'batch_s': batch_t.tolist()}, f, indent=1)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
