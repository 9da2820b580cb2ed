#!/usr/bin/env python3
"""Large clouds arrive on their first publish: the installed node with its default QoS.

Starts the installed ``planner_node`` (loopback DDS, default parameters: ``obstacles`` is
reliable, volatile, depth 1) and a reliable publisher on ``/obstacles``; once they have
matched, publishes ``--tries`` clouds of ``--points`` random points in the node's bounds
(12 bytes a point: 10^6 points are 12 MB), each exactly once, and waits for the node's
``<node>: world`` status of that cloud. Prints how many arrived, and the time from the
publish to the status (which includes the node's conversion and ``Planner(world)``).

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/clouds.py                        # 20 clouds of 10^6 points
    python3 bench/clouds.py --reliability best_effort   # the former default, for comparison

Exit code 0 when every cloud built a world, 1 otherwise.
"""

from __future__ import annotations

import sys
import time
from typing import List, Optional

from _machine import command_line, loopback_dds
from _tables import bench_parser, Table
import numpy as np
from soak import Client, node_executable, start_session


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__)
    p.add_argument('--tries', type=int, default=20)
    p.add_argument('--points', type=int, default=1_000_000)
    p.add_argument('--timeout', type=float, default=30.0, help='per cloud [s]')
    p.add_argument('--reliability', default='', choices=['', 'reliable', 'best_effort'],
                   help="override the node's obstacles subscription (default: keep it)")
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--domain', type=int, default=72, help='ROS_DOMAIN_ID')
    args = p.parse_args(argv)
    loopback_dds(args.domain)

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2, PointField

    node_args = ['--ros-args']
    if args.reliability:
        node_args += ['-p', f'qos_overrides./obstacles.subscription.reliability:='
                            f'{args.reliability}']
    node, ctx, client = start_session(node_executable(None), node_args, Client,
                                      domain=args.domain)
    pub = client.node.create_publisher(PointCloud2, '/obstacles', QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE))
    rng = np.random.default_rng(args.seed)
    times: List[Optional[float]] = []
    try:
        if not client.client.wait_for_service(timeout_sec=60.0):
            raise SystemExit('plan_path did not appear within 60 s')
        deadline = time.monotonic() + 30.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)          # discovery has no future to wait on
        for _ in range(args.tries):
            pts = rng.uniform([-2.0, -6.0, 0.0], [10.0, 20.0, 6.0],
                              size=(args.points, 3)).astype('<f4')
            msg = PointCloud2(height=1, width=args.points, point_step=12,
                              row_step=12 * args.points, is_dense=True,
                              data=pts.tobytes(), fields=[
                                  PointField(name=n, offset=4 * k, datatype=PointField.FLOAT32,
                                             count=1) for k, n in enumerate('xyz')])
            msg.header.frame_id = 'map'
            seen = len(client.worlds)
            t0 = time.perf_counter()
            pub.publish(msg)                      # once: no retry hides a lost cloud
            ok = client.wait(lambda: len(client.worlds) > seen, args.timeout)
            times.append(time.perf_counter() - t0 if ok else None)
    finally:
        client.close()
        rclpy.try_shutdown(context=ctx)
        exit_code, _ = node.stop()
    got = [t for t in times if t is not None]
    table = Table(['obstacles QoS', 'clouds', 'MB each', 'built a world', 'median', 'max'],
                  title='Clouds published once each')
    table.add(args.reliability or 'default (reliable)', len(times),
              f'{12 * args.points / 1e6:.1f}', len(got),
              f'{np.median(got):.2f} s' if got else '-', f'{max(got):.2f} s' if got else '-')
    table.note(f'node exit code {exit_code}; measured while the machine was shared')
    print(table.text())
    print(f'command: {command_line()}')
    return 0 if len(got) == len(times) else 1


if __name__ == '__main__':
    sys.exit(main())
