#!/usr/bin/env python3
"""Map-update soak of the installed planner_node: a new OccupancyGrid every round (issue 5).

The node builds a new planner (move graph, components, fcl boxes) for every map it
receives. This starts the installed ``planner_node`` on loopback DDS with a point robot
(``robot_radius:=0``), then publishes ``--maps`` different 2D maps of ``--size`` x
``--size`` cells with ``--density`` isolated random obstacle cells (thousands of fcl
boxes each: the worst case for the per-map work), one after the other. After each map it
waits for the node's ``<node>: world`` status of that map, then asks ``plan_path`` for a
plan between two opposite corners (kept free; every map is checked to connect them before
it is sent) and checks the answer: from the start to the goal, collision-free in that
map (fcl). A failure is: no world status or no answer within ``--timeout``, an empty or
wrong path, a path that collides, any ERROR status. ``VmRSS`` of the node is read after
``--warmup`` maps, every fifth of the run and at the end; the node is stopped with SIGINT
and must exit with code 0.

Usage (from the repository root, after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/soak_maps.py            # 500 maps after 20 warm-up maps
    python3 bench/soak_maps.py --quick    # 60 maps after 10

Exit code 0 when complete with no failure, memory growth under ``--max-growth`` and a
clean stop; 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Dict, List, Optional

from _machine import loopback_dds
from _tables import bench_parser, fmt_time, progress, Table
import numpy as np
from soak import add_soak_arguments, Client, node_executable, node_sample, report, start_session


def build_parser() -> argparse.ArgumentParser:
    p = bench_parser(__doc__, argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument('--maps', type=int, default=500, help='maps after the warm-up')
    p.add_argument('--warmup', type=int, default=20, help='maps before the memory baseline')
    p.add_argument('--quick', action='store_true', help='60 maps after 10')
    p.add_argument('--size', type=int, default=300, help='cells per side')
    p.add_argument('--resolution', type=float, default=0.05, help='cell size [m]')
    p.add_argument('--density', type=float, default=0.05,
                   help='fraction of cells that are obstacles')
    add_soak_arguments(p, seed_of='the maps',
                       domain_default='230 + pid %% 3; Fast DDS allows up to 232')
    return p


class Maps:
    """Random maps whose opposite corners are connected, with their local checkers."""

    CORNER = 10          # cells kept free around the start and goal corners

    def __init__(self, args) -> None:
        self.args = args
        self.rng = np.random.default_rng(args.seed)
        side = args.size * args.resolution
        half = self.CORNER * args.resolution / 2
        self.start = np.array([half, half])
        self.goal = np.array([side - half, side - half])

    def next(self):
        """Return (OccupancyGrid, Planner of the same world, fcl boxes)."""
        from nav_msgs.msg import OccupancyGrid

        from pfaco_ros import conversions as conv
        from pfaco_ros.core.planner import Planner

        a, n, c = self.args, self.args.size, self.CORNER
        while True:
            occupied = self.rng.random((n, n)) < a.density        # [row y, column x]
            occupied[:c, :c] = occupied[-c:, -c:] = False
            msg = OccupancyGrid()
            msg.header.frame_id = 'map'
            msg.info.width = msg.info.height = n
            msg.info.resolution = a.resolution
            msg.info.origin.orientation.w = 1.0
            msg.data = np.where(occupied, 100, 0).astype(np.int8).ravel().tobytes()
            world = conv.grid_to_world(msg, map_frame='map', robot_radius=0.0)
            planner = Planner(world)
            if planner.connected(planner.snap(self.start, is_goal=False),
                                 planner.snap(self.goal, is_goal=True)):
                return msg, planner, planner.checker.box_count


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    if args.quick:
        args.maps, args.warmup = 60, 10
    domain = args.domain if args.domain is not None else 230 + os.getpid() % 3
    loopback_dds(domain)

    import rclpy

    maps = Maps(args)
    exe = node_executable(args.executable)
    node_args = ['--ros-args', '-p', 'robot_radius:=0.0', '-p', 'colony.ants:=10',
                 '-p', 'colony.iterations:=10', '-p', 'max_planning_time:=10.0']
    print(f'map soak: {args.maps} maps after {args.warmup} warm-up maps; {args.size} x '
          f'{args.size} cells of {args.resolution} m, {100 * args.density:.0f} % random '
          f'obstacle cells; node colony 10 ants x 10 iterations, point robot; '
          f'ROS_DOMAIN_ID={domain}, loopback only; max {args.max_time:.0f} s', flush=True)
    node, ctx, client = start_session(exe, node_args, Client, domain=domain)
    failures: List[str] = []
    world_times: List[float] = []
    setup_times: List[float] = []
    call_times: List[float] = []
    box_counts: List[int] = []
    samples: List[Dict[str, float]] = []
    exit_code, stop_s, done, complete = None, 0.0, 0, False
    t_start = time.monotonic()

    def memory(point: str) -> None:
        samples.append({'point': point, 'maps': done, **node_sample(node.pid)})

    def one_map(k: int) -> None:
        msg, planner, boxes = maps.next()
        box_counts.append(boxes)
        seen = len(client.worlds)
        t0 = time.perf_counter()
        client.map_pub.publish(msg)
        if not client.wait(lambda: len(client.worlds) > seen, args.timeout):
            failures.append(f'map {k}: no world status within {args.timeout} s')
            return
        world_times.append(time.perf_counter() - t0)
        setup_times.append(client.worlds[-1][1])
        t1 = time.perf_counter()
        pts = client.call(maps.start, maps.goal, args.timeout)
        call_times.append(time.perf_counter() - t1)
        if pts is not None and len(pts) and np.any(pts[:, 2:] != 0.0):
            failures.append(f'map {k}: a 2D plan with z != 0')
            return
        if pts is not None:
            pts = pts[:, :2]
        if pts is None:
            failures.append(f'map {k}: no answer within {args.timeout} s')
        elif len(pts) < 2:
            failures.append(f'map {k}: empty path')
        elif not (np.allclose(pts[0], maps.start) and np.allclose(pts[-1], maps.goal)):
            failures.append(f'map {k}: answer {pts[0]} -> {pts[-1]}')
        elif not planner.checker.path_free(pts):
            failures.append(f'map {k}: path collides')

    try:
        if not client.client.wait_for_service(timeout_sec=60.0):
            raise SystemExit('plan_path did not appear within 60 s')
        bar = progress(total=args.warmup, desc='warm-up', unit='map')
        for k in range(args.warmup):
            one_map(k)
            bar.update()
        bar.close()
        warm_failures = list(failures)
        failures.clear()
        world_times.clear(), setup_times.clear(), call_times.clear(), box_counts.clear()
        errors_before = len(client.errors)
        memory('after warm-up')
        t0 = time.monotonic()
        bar = progress(total=args.maps, desc='maps', unit='map')
        for k in range(args.maps):
            if time.monotonic() - t_start > args.max_time:
                break
            one_map(k)
            done += 1
            if done % max(1, args.maps // 5) == 0 and done < args.maps:
                memory(f'map {done}')
            bar.update()
            bar.set_postfix_str(f'failures {len(failures)}, RSS {samples[-1]["rss_mb"]:.0f} MB')
        bar.close()
        elapsed = time.monotonic() - t0
        complete = done >= args.maps
        memory('end')
        failures.extend(f'ERROR status: {t}' for t in client.errors[errors_before:])
    finally:
        client.close()
        rclpy.try_shutdown(context=ctx)
        exit_code, stop_s = node.stop()

    growth = samples[-1]['rss_mb'] / samples[0]['rss_mb'] - 1.0
    work = Table(['work', 'count', 'failures', 'median', 'p99', 'max'],
                 title='Map soak of planner_node')
    for name, values in (('map -> its world status', world_times),
                         ('  of which Planner(world) in the node', setup_times),
                         ('plan_path call on that map', call_times)):
        v = np.array(values or [np.nan])
        work.add(name, len(values), len(failures) if name.startswith('map') else '',
                 fmt_time(float(np.median(v))), fmt_time(float(np.quantile(v, 0.99))),
                 fmt_time(float(v.max())))
    work.note(f'{elapsed:.0f} s after the warm-up ({len(warm_failures)} failures in the '
              f'warm-up); fcl boxes per map: median {int(np.median(box_counts or [0]))}')
    mem = Table(['point', 'maps', 'VmRSS [MB]', 'threads', 'CPU [s]'], title='Node process')
    for s in samples:
        mem.add(s['point'], s['maps'], f'{s["rss_mb"]:.1f}', s['threads'], f'{s["cpu_s"]:.1f}')
    mem.note(f'VmRSS growth, end vs after warm-up: {100 * growth:+.2f} % (limit '
             f'{100 * args.max_growth:.0f} %); stop by SIGINT: exit code {exit_code} in '
             f'{stop_s:.2f} s')
    ok = report([work, mem], failures, node, complete=complete, growth=growth,
                max_growth=args.max_growth, exit_code=exit_code)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
