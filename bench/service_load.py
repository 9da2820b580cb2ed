#!/usr/bin/env python3
"""Service latency while a map streams: concurrent plan_path clients on paper_city.

Starts the installed ``planner_node`` with config/planner.yaml (50 ants x 50
iterations, smoothing on) on paper_city, streams the paper_city boxes on
``obstacle_markers`` at ``--rate`` Hz and lets ``--clients`` threads each call
``plan_path`` ``--calls`` times in a row (the paper's start and goal). The stream is
``unchanged`` (the same boxes every time), ``changing`` (one small box off the route
moves between two places: other obstacles, same cells) or ``none``. Prints the
latency of every call (request sent -> answer received) as median / p90 / p99 / max,
how many answers were empty, and the load average at the start and end of each run.
``--planner-threads`` sets the node's ``planner_threads`` (default: the node's, the
usable cores).

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=74
    python3 bench/service_load.py --stream unchanged changing
    python3 bench/service_load.py --stream unchanged changing --planner-threads 1
"""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import List, Optional

from _machine import command_line
from _planning import PAPER_WORLD
from _tables import bench_parser, Table
import numpy as np
from soak import Client, cpu_seconds, node_executable, start_session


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


def run(args, stream: str, exe: str, world) -> tuple:
    """Run one node and one load; return (latencies, wall time, node CPU time) [s].

    A call without an answer has latency inf.
    """
    import rclpy
    from visualization_msgs.msg import MarkerArray
    node_args = ['--ros-args', '--params-file', args.params, '-p', f'world_file:={PAPER_WORLD}']
    if args.planner_threads is not None:
        node_args += ['-p', f'planner_threads:={args.planner_threads}']
    for param in args.param:
        node_args += ['-p', param]
    node, ctx, client = start_session(exe, node_args, Client)
    markers_pub = client.node.create_publisher(MarkerArray, '/obstacle_markers', 10)
    latencies: List[float] = []
    empty = [0]
    lock = threading.Lock()
    halt = threading.Event()
    try:
        assert client.client.wait_for_service(timeout_sec=30.0), 'no plan_path'
        client.call(world.start, world.goal, 120.0)       # compile / load the kernels

        def streamer():
            k = 0
            while not halt.wait(1.0 / args.rate):
                extra = OFF_ROUTE[k % 2] if stream == 'changing' else None
                markers_pub.publish(paper_markers(world, extra))
                k += 1

        def caller():
            for _ in range(args.calls):
                t0 = time.perf_counter()
                pts = client.call(world.start, world.goal, 60.0)
                with lock:
                    latencies.append(time.perf_counter() - t0 if pts is not None
                                     else float('inf'))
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
    finally:
        halt.set()
        client.close()
        rclpy.try_shutdown(context=ctx)
        node.stop()
    print(f'  {stream}: {len(latencies)} calls, {empty[0]} empty', file=sys.stderr)
    return latencies, wall, cpu


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__)
    p.add_argument('--stream', nargs='+', default=['none', 'unchanged', 'changing'],
                   choices=['none', 'unchanged', 'changing'])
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
    for stream in args.stream:
        load = os.getloadavg()[0]
        lat, wall, cpu = run(args, stream, exe, world)
        lat = np.asarray(lat)
        q = np.quantile(lat, [0.5, 0.9, 0.99]) if len(lat) else [np.nan] * 3
        # CPU per call (the stream's conversions included) does not depend on how
        # busy the machine is; latency does.
        table.add(stream, len(lat), *(f'{x:.3f}' for x in q), f'{lat.max():.3f}',
                  f'{len(lat) / wall:.1f}', f'{1000 * cpu / max(len(lat), 1):.0f} ms',
                  f'{load:.2f} / {os.getloadavg()[0]:.2f}')
    print(table.text())
    print(f'command: {command_line()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
