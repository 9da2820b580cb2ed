#!/usr/bin/env python3
"""How long a new world's ~/markers wait while goals keep the flight loop busy.

Starts the installed ``planner_node`` with one planner thread and a colony that runs until
it is preempted (10^6 iterations, no time limit), so every goal keeps the thread planning
until the next one comes. A peer publishes a start, then for each of ``--trials`` trials:
a goal, a new map (the default world's wall grid, shifted every other trial so that each
map has other obstacles), and goals at ``--rate`` Hz, each preempting the one before. It
measures the time from the map's ``<node>: world`` status (the world prepared) to the
node's next ``~/markers`` message, while the goals still come (at most ``--timeout`` s).
``worker.MARKERS_MAX_DELAY`` (1 s) bounds it; before that bound the markers never came
while goals did. Prints a table with the load average.

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/markers_delay.py                 # 10 trials

Exit code 0 when every trial's markers came within ``--timeout``, 1 otherwise.
"""

from __future__ import annotations

import os
import statistics
import sys
import threading
import time
from typing import List, Optional

from _machine import command_line, loopback_dds, peer_node
from _tables import bench_parser, Table
from soak import node_executable, NodeProcess

NODE_ARGS = ['--ros-args', '-p', 'colony.ants:=10', '-p', 'colony.iterations:=1000000',
             '-p', 'colony.patience:=0', '-p', 'max_planning_time:=0.0',
             '-p', 'planner_threads:=1']
START = (1.0, -4.0, 1.0)
GOALS = [(8.0, 18.0, 2.0), (0.0, 18.0, 1.0)]     # free in paper_city and in the wall grid


def _wall_grid(shift: float):
    """Return paper_city's bounds as a 2D map with a wall at y in [5, 6) for x < 7 [m]."""
    import numpy as np
    from nav_msgs.msg import OccupancyGrid
    values = np.zeros((52, 24), np.int8)
    values[22:24, 0:18] = 100
    msg = OccupancyGrid()
    msg.header.frame_id = 'map'
    msg.info.width, msg.info.height, msg.info.resolution = 24, 52, 0.5
    msg.info.origin.position.x, msg.info.origin.position.y = -2.0 - shift, -6.0
    msg.info.origin.orientation.w = 1.0
    msg.data = values.ravel().tobytes()
    return msg


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__)
    p.add_argument('--trials', type=int, default=10)
    p.add_argument('--rate', type=float, default=10.0, help='goals per second [Hz]')
    p.add_argument('--timeout', type=float, default=10.0,
                   help='per trial, from the world prepared to its markers [s]')
    p.add_argument('--domain', type=int, default=191, help='ROS_DOMAIN_ID')
    p.add_argument('--node', default=None, help='planner_node executable (default: installed)')
    args = p.parse_args(argv)
    loopback_dds(args.domain)

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import OccupancyGrid
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    from pfaco_ros import conversions as conv
    from pfaco_ros.spinner import Spinner

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ctx, peer = peer_node(args.domain, 'markers_delay_peer')
    cond = threading.Condition()
    markers: List[float] = []          # arrival times [s, monotonic]
    worlds: List[tuple] = []           # (arrival time, source) of each world status

    def on_markers(_msg) -> None:
        with cond:
            markers.append(time.monotonic())
            cond.notify_all()

    def on_diagnostics(msg) -> None:
        with cond:
            for s in msg.status:
                if s.name.endswith(': world'):
                    worlds.append((time.monotonic(), conv.status_values(s).get('source')))
            cond.notify_all()

    def wait(predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        with cond:
            while not predicate():
                if time.monotonic() >= end:
                    return False
                cond.wait(min(end - time.monotonic(), 0.2))
        return True

    peer.create_subscription(MarkerArray, '/planner_node/markers', on_markers, latched)
    peer.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 100)
    map_pub = peer.create_publisher(OccupancyGrid, '/map', latched)
    start_pub = peer.create_publisher(PoseStamped, '/start_pose', 10)
    goal_pub = peer.create_publisher(PoseStamped, '/goal_pose', 10)
    spinner = Spinner(ctx, [peer], threads=1)

    def pose(point) -> PoseStamped:
        return conv.point_to_pose(point, 'map', peer.get_clock().now().to_msg())

    node = NodeProcess(node_executable(args.node), NODE_ARGS)
    delays: List[Optional[float]] = []
    try:
        if not wait(lambda: markers, 90.0):
            print('markers_delay: the node sent no markers of its world_file world',
                  file=sys.stderr)
            return 1
        while goal_pub.get_subscription_count() == 0 or map_pub.get_subscription_count() == 0:
            time.sleep(0.05)
        start_pub.publish(pose(START))
        for trial in range(args.trials):
            goal_pub.publish(pose(GOALS[0]))
            time.sleep(0.5)                   # the goal's plan runs
            with cond:
                seen_worlds, seen_markers = len(worlds), len(markers)
            map_pub.publish(_wall_grid(0.5 * (trial % 2)))
            if not wait(lambda: any(src == 'map' for _, src in worlds[seen_worlds:]), 30.0):
                delays.append(None)
                continue
            prepared = next(t for t, src in worlds[seen_worlds:] if src == 'map')
            k = 0
            while len(markers) == seen_markers and time.monotonic() - prepared < args.timeout:
                k += 1
                goal_pub.publish(pose(GOALS[k % 2]))
                time.sleep(1.0 / args.rate)
            with cond:
                came = markers[seen_markers] if len(markers) > seen_markers else None
            delays.append(None if came is None else came - prepared)
    finally:
        node.stop()
        spinner.close(2.0)
        peer.destroy_node()
        rclpy.try_shutdown(context=ctx)

    got = [d for d in delays if d is not None]
    table = Table(['trials', 'markers within timeout', 'median [s]', 'max [s]',
                   'load average (1 min)'],
                  title=f'~/markers after a new world, goals at {args.rate:g} Hz preempting '
                        'each other (one planner thread)')
    table.add(len(delays), len(got), f'{statistics.median(got):.2f}' if got else None,
              f'{max(got):.2f}' if got else None, f'{os.getloadavg()[0]:.2f}')
    table.note(f'command: {command_line()}')
    print(table.text())
    return 0 if len(got) == len(delays) else 1


if __name__ == '__main__':
    sys.exit(main())
