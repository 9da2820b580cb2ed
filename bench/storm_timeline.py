#!/usr/bin/env python3
"""Where a slow goal batch spends its time: a timeline of the node's plan statuses.

Starts the installed ``planner_node`` (loopback DDS, colony 10 ants x 10 iterations) and
publishes ``--batches`` batches of ``--batch`` goals at ``--rate`` Hz on ``goal_pose``, as
``bench/soak.py`` does; after each batch it waits for the plan of the newest goal. Every
``<node>: plan`` status is recorded with its arrival time and ``goal_stamp``, so for each
batch slower than ``--slow`` seconds the table shows when the node first showed that it
had received a later goal of the batch (the plan of an earlier goal cancelled, or a plan
of a later goal answered) and how long the newest goal's planning itself took.

With ``--map-rate`` the world (paper_city's boxes as ``obstacle_markers``) is republished
at that rate beside the goals, as a mapper would. Every plan status carries the goal's
stamp, when the node's callback took it (``goal_received``) and when its plan started
(``plan_started``), so the summary gives, over every goal whose plan started, the delay
from publication to callback and from publication to the plan's start (median, p90, p99,
max), and the bursts whose newest goal got no plan. Where the time goes, stage by stage:
a probe subscriber of this process (its own idle executor) also takes every goal, so
"publication -> the probe" is DDS's share (loopback, reliable), "the probe ... the
callback" what the node adds before its callback runs (executor threads, the interpreter
held by its other threads, CPU), and "the callback -> the plan start" the wait for a
planner thread (a plan before it finishing or stopping). The load average is printed
at the start and the end (a shared machine inflates every tail).

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/storm_timeline.py                  # 100 bursts of 10 at 200 Hz (~1 min)
    python3 bench/storm_timeline.py --map-rate 5     # ... with the map republished at 5 Hz
    python3 bench/storm_timeline.py --minutes 5 --map-rate 5    # the 5-minute run
    python3 bench/storm_timeline.py --map-rate 5 --planner-threads 1    # one thread
"""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import List, Optional

from _machine import command_line, loopback_dds
from _tables import bench_parser, progress, Table
import numpy as np
from soak import Client, node_executable, reachable_points, start_session


class TimelineClient(Client):
    """The soak's client, also logging every plan status with its arrival time."""

    def __init__(self, context) -> None:
        self.timeline: List[tuple] = []
        #: The key-values of every plan status (goal_stamp, goal_received, plan_started).
        self.delays: List[dict] = []
        super().__init__(context)
        from geometry_msgs.msg import PoseStamped
        from visualization_msgs.msg import MarkerArray
        self.markers_pub = self.node.create_publisher(MarkerArray, '/obstacle_markers', 10)
        self.start_pub = self.node.create_publisher(PoseStamped, '/start_pose', 10)
        #: goal_stamp -> when the probe subscriber took the goal (``sec.nanosec``).
        self.probed: dict = {}
        self.node.create_subscription(PoseStamped, '/goal_pose', self._on_probe, 100)

    def _on_probe(self, msg) -> None:
        from pfaco_ros import conversions as conv
        self.probed[conv.format_stamp(msg.header.stamp)] = conv.format_stamp(
            self.node.get_clock().now().to_msg())

    def _on_diagnostics(self, msg) -> None:
        now = time.perf_counter()
        for s in msg.status:
            if s.name.endswith(': plan'):
                v = {kv.key: kv.value for kv in s.values}
                self.timeline.append((now, v.get('goal_stamp'), v.get('error_code'),
                                      float(v.get('planning_time_s', 'nan'))))
                self.delays.append(v)
        super()._on_diagnostics(msg)


def city_markers(world):
    """Return the boxes of ``world`` as an ``obstacle_markers`` MarkerArray of cubes."""
    from visualization_msgs.msg import Marker, MarkerArray
    out = MarkerArray()
    for k, (lo, hi) in enumerate(world.boxes):
        m = Marker(ns='city', id=k, type=Marker.CUBE, action=Marker.ADD)
        m.header.frame_id = 'map'
        m.pose.position.x, m.pose.position.y, m.pose.position.z = ((lo + hi) / 2.0).tolist()
        m.pose.orientation.w = 1.0
        m.scale.x, m.scale.y, m.scale.z = (hi - lo).tolist()
        out.markers.append(m)
    return out


def seconds(stamp: str) -> float:
    """Return a ``sec.nanosec`` stamp as seconds."""
    sec, _, nsec = stamp.partition('.')
    return int(sec) + int(nsec) * 1e-9


def delay_table(delays: List[dict], stamps: set, probed: Optional[dict] = None) -> Table:
    """Return the delays of our goals whose plan started, stage by stage.

    ``probed`` maps a goal's stamp to when this process's probe subscriber took it.
    """
    got = {}
    for v in delays:   # a rerun on a new world repeats a goal: keep its first start
        g = v.get('goal_stamp')
        if g in stamps and v.get('plan_started') and g not in got:
            got[g] = {**v, 'goal_stamp': g, 'probe': (probed or {}).get(g)}
    table = Table(['from', 'to', 'goals', 'median', 'p90', 'p99', 'max'],
                  title='Delays of goals whose plan started')
    for a, b, what in (('goal_stamp', 'goal_received', ('publication', 'the callback')),
                       ('goal_stamp', 'plan_started', ('publication', 'the plan start')),
                       ('goal_stamp', 'probe', ('publication', 'the probe (DDS)')),
                       ('probe', 'goal_received', ('the probe', 'the callback')),
                       ('goal_received', 'plan_started', ('the callback', 'the plan start'))):
        d = np.array([seconds(v[b]) - seconds(v[a]) for v in got.values()
                      if v.get(a) and v.get(b)])
        if d.size:
            table.add(*what, d.size, *(f'{1000 * x:.0f} ms' for x in (
                np.median(d), np.percentile(d, 90), np.percentile(d, 99), d.max())))
    return table


def load_average() -> str:
    """Return the 1, 5 and 15 minute load averages."""
    return ', '.join(f'{x:.2f}' for x in os.getloadavg())


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__)
    p.add_argument('--batches', type=int, default=100)
    p.add_argument('--minutes', type=float, default=0.0,
                   help='run this long instead of --batches bursts')
    p.add_argument('--map-rate', type=float, default=0.0,
                   help='republish the world as obstacle_markers at this rate [Hz]')
    p.add_argument('--batch', type=int, default=10, help='goals per batch')
    p.add_argument('--rate', type=float, default=200.0, help='goals per second in a batch')
    p.add_argument('--slow', type=float, default=1.0, help='report batches slower than [s]')
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--domain', type=int, default=231, help='ROS_DOMAIN_ID (at most 232)')
    p.add_argument('--planner-threads', type=int, default=None,
                   help="the node's planner_threads (default: the node's default)")
    p.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                   help='another node parameter (repeatable), e.g. planner_threads:=1')
    args = p.parse_args(argv)
    loopback_dds(args.domain)

    import rclpy

    from pfaco_ros import conversions as conv
    from pfaco_ros.core.planner import Planner
    from pfaco_ros.core.world import load_world_file
    from pfaco_ros.resources import default_world_path

    world = load_world_file(default_world_path())
    planner = Planner(world)
    node_args = ['--ros-args', '-p', 'colony.ants:=10', '-p', 'colony.iterations:=10',
                 '-p', 'max_planning_time:=10.0']
    if args.planner_threads is not None:
        node_args += ['-p', f'planner_threads:={args.planner_threads}']
    for param in args.param:
        node_args += ['-p', param]
    load_start = load_average()
    node, ctx, client = start_session(node_executable(None), node_args, TimelineClient,
                                      domain=args.domain)
    rng = np.random.default_rng(args.seed)
    batches = []
    try:
        if not client.client.wait_for_service(timeout_sec=60.0):
            raise SystemExit('plan_path did not appear within 60 s')
        halt = threading.Event()
        mapper = None
        if args.map_rate > 0:
            markers = city_markers(world)
            # Worlds from messages have no default start: give the node one.
            start = conv.point_to_pose(world.start, 'map', client.node.get_clock().now().to_msg())
            client.start_pub.publish(start)

            def stream_map():
                while not halt.wait(1.0 / args.map_rate):
                    client.markers_pub.publish(markers)

            mapper = threading.Thread(target=stream_map, daemon=True)
            mapper.start()
        end = time.perf_counter() + 60.0 * args.minutes
        total = None if args.minutes else args.batches
        bar = progress(total=total, desc='batches', unit='batch')
        while (time.perf_counter() < end) if args.minutes else (len(batches) < args.batches):
            goals = reachable_points(planner, args.batch, rng)
            seen = len(client.plans)
            t0 = time.perf_counter()
            stamps = []
            for j, goal in enumerate(goals):
                stamps.append(client.publish_goal(goal))
                time.sleep(max(0.0, t0 + (j + 1) / args.rate - time.perf_counter()))
            last = goals[-1]
            ok = client.wait(lambda: any(np.allclose(q[-1], last)
                                         for q in client.plans[seen:]), 30.0)
            batches.append((t0, time.perf_counter() - t0, stamps, ok))
            bar.update()
        bar.close()
        halt.set()
        if mapper is not None:
            mapper.join(2.0)
    finally:
        client.close()
        rclpy.try_shutdown(context=ctx)
        exit_code, _ = node.stop()

    took = np.array([b[1] for b in batches])
    table = Table(['batch', 'took', 'later goals seen at', 'newest goal planned in',
                   'statuses of this batch'], title='Slow batches')
    for k, (t0, dt, stamps, ok) in enumerate(batches):
        if dt <= args.slow:
            continue
        index = {s: i for i, s in enumerate(stamps)}
        mine = [(t - t0, index[g], code, pt) for t, g, code, pt in client.timeline
                if g in index]
        later = [t for t, i, code, _ in mine if (i == 0 and code == 'CANCELLED') or i > 0]
        newest = [pt for _, i, code, pt in mine if i == len(stamps) - 1 and code == 'NONE']
        table.add(k, f'{dt:.2f} s', f'+{min(later):.2f} s' if later else '-',
                  f'{newest[0]:.3f} s' if newest else '-',
                  ', '.join(f'goal {i} {code} +{t:.2f}' for t, i, code, _ in mine))
    table.note(f'{len(batches)} batches of {args.batch} at {args.rate:.0f} Hz: median '
               f'{np.median(took):.3f} s, {(took > args.slow).sum()} over {args.slow} s, '
               f'max {took.max():.2f} s; {sum(not b[3] for b in batches)} without a plan for '
               f'the newest goal; node exit code {exit_code}')
    print()
    print(table.text())
    print()
    print(delay_table(client.delays, {s for b in batches for s in b[2]}, client.probed).text())
    setup = np.array([t for _, t in client.worlds])
    if setup.size:
        print(f'worlds prepared by the node: {setup.size}, Planner(world) median '
              f'{1000 * np.median(setup):.0f} ms, max {1000 * setup.max():.0f} ms')
    print(f'bursts without a plan for their newest goal: {sum(not b[3] for b in batches)} of '
          f'{len(batches)}; load average (1, 5, 15 min) at the start {load_start}, at the '
          f'end {load_average()}')
    print(f'command: {command_line()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
