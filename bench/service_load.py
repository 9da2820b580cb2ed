#!/usr/bin/env python3
"""Service latency while a map streams: concurrent plan_path clients on paper_city.

Starts the installed ``planner_node`` with config/planner.yaml (50 ants x 50
iterations, smoothing on) on paper_city, streams the paper_city boxes on
``obstacle_markers`` at ``--rate`` Hz and lets ``--clients`` threads each call
``plan_path`` ``--calls`` times in a row (the paper's start and goal). The stream is
``unchanged`` (the same boxes every time), ``changing`` (one small box off the route
moves between two places: other obstacles, same cells), ``blocking`` (a box moves
between the route's gap east of the first building and a place off the route, so a path
planned while it is away is blocked once it is back: a rerun) or ``none``. Prints the
latency of every call (request sent -> answer received) as median / p90 / p99 / max,
how many answers were empty, and the load average at the start and end of each run.
A second table says where the calls' time goes, from each call's plan status on
``/diagnostics`` (matched by the goal stamp): the queue wait (the node took the request
-> its first run started: ``first_plan_started``, so a rerun's earlier run is not
counted as queue), the answered run's planning time, the rest (earlier runs of a
rerun, the checks on the newest world, DDS), the worlds published while the call was
open and the reruns. ``--planner-threads`` sets the node's ``planner_threads``
(default: the node's, the usable cores).

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=74
    python3 bench/service_load.py --stream unchanged changing
    python3 bench/service_load.py --stream unchanged changing blocking
    python3 bench/service_load.py --stream unchanged changing --planner-threads 1
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os
import sys
import threading
import time
from typing import Dict, List, Optional

from _machine import command_line
from _planning import PAPER_WORLD
from _tables import bench_parser, Table
import numpy as np
from soak import Client, cpu_seconds, DIAGNOSTICS_DEPTH, node_executable, start_session
from storm_timeline import seconds


def paper_markers(world, extra: Optional[tuple]):
    """Return the boxes of ``world`` (and the box ``extra``) as one MarkerArray."""
    from geometry_msgs.msg import Point, Pose, Vector3
    from visualization_msgs.msg import Marker, MarkerArray
    boxes = [tuple(map(tuple, b)) for b in world.boxes]
    if extra is not None:
        boxes.append(extra)
    markers = []
    for k, (lo, hi) in enumerate(boxes):
        c = [(a + b) / 2 for a, b in zip(lo, hi)]
        m = Marker(ns='paper_city', id=k, type=Marker.CUBE, action=Marker.ADD)
        m.header.frame_id = 'map'
        m.pose = Pose(position=Point(x=c[0], y=c[1], z=c[2]))
        m.pose.orientation.w = 1.0
        m.scale = Vector3(x=hi[0] - lo[0], y=hi[1] - lo[1], z=hi[2] - lo[2])
        markers.append(m)
    return MarkerArray(markers=markers)


#: Two places of the small off-route box of the ``changing`` stream [m].
OFF_ROUTE = [((9.0, -5.5, 5.0), (9.5, -5.0, 5.5)), ((9.0, 19.0, 5.0), (9.5, 19.5, 5.5))]
#: The ``blocking`` stream's box: in the gap east of the first building, where the
#: seed-0 paths of config/planner.yaml pass (x 7.3-7.7 at z 3-4), then off the route [m].
ON_ROUTE = [((7.0, -0.5, 2.5), (8.3, 2.5, 4.5)), OFF_ROUTE[1]]
#: The extra box of each stream, by world number (None: no extra box).
EXTRA = {'changing': OFF_ROUTE, 'blocking': ON_ROUTE}


@dataclass
class Call:
    """One plan_path call as the bench saw it, and its plan status."""

    stamp: str
    """The request's goal stamp (``sec.nanosec``): the key of its plan status."""
    sent: float
    """Wall time [s] (``time.time``) the request was sent."""
    latency: float
    """Request sent -> answer received [s]; inf without an answer."""
    worlds: int = 0
    """Worlds published on the stream while the call was open."""
    status: Dict[str, str] = field(default_factory=dict)
    """The key-values of its plan status (empty if it never arrived)."""


def run(args, stream: str, exe: str, world) -> tuple:
    """Run one node and one load; return (calls, wall time, node CPU time) [s]."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from visualization_msgs.msg import MarkerArray
    node_args = ['--ros-args', '--params-file', args.params, '-p', f'world_file:={PAPER_WORLD}']
    if args.planner_threads is not None:
        node_args += ['-p', f'planner_threads:={args.planner_threads}']
    for param in args.param:
        node_args += ['-p', param]
    node, ctx, client = start_session(exe, node_args, Client)
    markers_pub = client.node.create_publisher(MarkerArray, '/obstacle_markers', 10)
    calls: List[Call] = []
    published: List[float] = []            # wall time of each world on the stream
    statuses: Dict[str, Dict[str, str]] = {}
    empty = [0]
    lock = threading.Lock()
    halt = threading.Event()

    def on_diagnostics(msg) -> None:
        for s in msg.status:
            if s.name.endswith(': plan'):
                values = {kv.key: kv.value for kv in s.values}
                if values.get('source') == 'service':
                    with lock:
                        statuses[values.get('goal_stamp', '')] = values
    client.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics,
                                    DIAGNOSTICS_DEPTH)
    try:
        assert client.client.wait_for_service(timeout_sec=30.0), 'no plan_path'
        client.call(world.start, world.goal, 120.0)       # compile / load the kernels

        def streamer():
            k = 0
            while not halt.wait(1.0 / args.rate):
                extra = EXTRA[stream][k % 2] if stream in EXTRA else None
                markers_pub.publish(paper_markers(world, extra))
                with lock:
                    published.append(time.time())
                k += 1

        def caller():
            for _ in range(args.calls):
                stamps: List[str] = []
                sent, t0 = time.time(), time.perf_counter()
                pts = client.call(world.start, world.goal, 60.0, stamps)
                with lock:
                    calls.append(Call(stamps[0], sent, time.perf_counter() - t0
                                      if pts is not None else float('inf')))
                    empty[0] += pts is None or len(pts) == 0

        threads = [threading.Thread(target=caller) for _ in range(args.clients)]
        feeder = threading.Thread(target=streamer, daemon=True)
        if stream != 'none':
            feeder.start()
            time.sleep(0.5)
        cpu0, t0 = cpu_seconds(node.pid), time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        wall, cpu = time.perf_counter() - t0, cpu_seconds(node.pid) - cpu0
        client.wait(lambda: all(c.stamp in statuses for c in calls), 5.0)
    finally:
        halt.set()
        client.close()
        rclpy.try_shutdown(context=ctx)
        node.stop()
    times = np.asarray(published)
    for c in calls:
        c.status = statuses.get(c.stamp, {})
        c.worlds = int(np.count_nonzero((times >= c.sent) & (times <= c.sent + c.latency)))
    print(f'  {stream}: {len(calls)} calls, {empty[0]} empty', file=sys.stderr)
    return calls, wall, cpu


def breakdown(stream: str, calls: List[Call], table: Table) -> None:
    """Add where the calls' time went (median / p99 of each part) to ``table``."""
    known = [c for c in calls if 'plan_started' in c.status and 'planning_time_s' in c.status]
    if not known:
        table.add(stream, 0, *['-'] * 6)
        return
    # The queue ends when the first run starts (a rerun's plan_started is later: its
    # first run and the check belong to the rest). Statuses of builds before
    # first_plan_started have only plan_started.
    queue = np.array([seconds(c.status.get('first_plan_started', c.status['plan_started']))
                      - seconds(c.status['goal_received']) for c in known])
    plan = np.array([float(c.status['planning_time_s']) for c in known])
    rest = np.array([c.latency for c in known]) - queue - plan
    worlds = np.array([c.worlds for c in known])
    reruns = sum(int(c.status.get('world_reruns', 0)) for c in known)

    def q(x):
        return f'{np.median(x):.3f} / {np.quantile(x, 0.99):.3f}'
    table.add(stream, len(known), q(queue), q(plan), q(rest),
              f'{np.median(worlds):.0f} / {worlds.max()}', reruns,
              sum('planned_world' in c.status for c in known))


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__)
    p.add_argument('--stream', nargs='+', default=['none', 'unchanged', 'changing'],
                   choices=['none', 'unchanged', 'changing', 'blocking'])
    p.add_argument('--clients', type=int, default=8)
    p.add_argument('--calls', type=int, default=25, help='calls per client')
    p.add_argument('--rate', type=float, default=5.0, help='stream rate [Hz]')
    p.add_argument('--node', help='planner_node executable (default: the installed one)')
    p.add_argument('--planner-threads', type=int, default=None,
                   help="the node's planner_threads (default: the node's default)")
    p.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                   help='another node parameter (repeatable), e.g. planner_threads:=1')
    p.add_argument('--params', default=os.path.join(os.path.dirname(PAPER_WORLD), '..',
                                                    'planner.yaml'))
    args = p.parse_args(argv)
    from pfaco_ros.core.world import load_world_file
    world = load_world_file(str(PAPER_WORLD))
    exe = node_executable(args.node)
    table = Table(['stream', 'calls', 'median [s]', 'p90 [s]', 'p99 [s]', 'max [s]',
                   'calls/s', 'node CPU/call', 'load average at start / end'],
                  f'plan_path latency, {args.clients} clients x {args.calls} calls, '
                  f'obstacle_markers at {args.rate:g} Hz, paper_city')
    parts = Table(['stream', 'calls', 'queue wait [s]', 'answered run [s]', 'rest [s]',
                   'worlds during a call', 'reruns', 'answered on a newer world'],
                  'where the time goes (median / p99; worlds: median / max): queue wait = '
                  'request taken -> its first run started; rest = latency - both')
    for stream in args.stream:
        load = os.getloadavg()[0]
        calls, wall, cpu = run(args, stream, exe, world)
        breakdown(stream, calls, parts)
        lat = np.asarray([c.latency for c in calls])
        q = np.quantile(lat, [0.5, 0.9, 0.99]) if len(lat) else [np.nan] * 3
        # CPU per call (the stream's conversions included) does not depend on how
        # busy the machine is; latency does.
        table.add(stream, len(lat), *(f'{x:.3f}' for x in q), f'{lat.max():.3f}',
                  f'{len(lat) / wall:.1f}', f'{1000 * cpu / max(len(lat), 1):.0f} ms',
                  f'{load:.2f} / {os.getloadavg()[0]:.2f}')
    print(table.text())
    print(parts.text())
    print(f'command: {command_line()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
