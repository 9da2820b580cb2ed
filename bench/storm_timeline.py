#!/usr/bin/env python3
"""Where a slow goal batch spends its time: a timeline of the node's plan statuses.

Starts the installed ``planner_node`` (loopback DDS, colony 10 ants x 10 iterations) and
publishes ``--batches`` batches of ``--batch`` goals at ``--rate`` Hz on ``goal_pose``, as
``bench/soak.py`` does; after each batch it waits for the plan of the newest goal. Every
``<node>: plan`` status is recorded with its arrival time and ``goal_stamp``, so for each
batch slower than ``--slow`` seconds the table shows when the node first showed that it
had received a later goal of the batch (the plan of an earlier goal cancelled, or a plan
of a later goal answered) and how long the newest goal's planning itself took.

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/storm_timeline.py                # 300 batches of 10 at 200 Hz
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import List, Optional

from benchlib import command_line, progress, Table
import numpy as np
from soak import Client, node_executable, NodeProcess, reachable_points


class TimelineClient(Client):
    """The soak's client, also logging every plan status with its arrival time."""

    def __init__(self, context) -> None:
        self.timeline: List[tuple] = []
        super().__init__(context)

    def _on_diagnostics(self, msg) -> None:
        now = time.perf_counter()
        for s in msg.status:
            if s.name.endswith(': plan'):
                v = {kv.key: kv.value for kv in s.values}
                self.timeline.append((now, v.get('goal_stamp'), v.get('error_code'),
                                      float(v.get('planning_time_s', 'nan'))))
        super()._on_diagnostics(msg)


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--batches', type=int, default=300)
    p.add_argument('--batch', type=int, default=10, help='goals per batch')
    p.add_argument('--rate', type=float, default=200.0, help='goals per second in a batch')
    p.add_argument('--slow', type=float, default=1.0, help='report batches slower than [s]')
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--domain', type=int, default=231, help='ROS_DOMAIN_ID (at most 232)')
    args = p.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # loopback only
    os.environ['ROS_DOMAIN_ID'] = str(args.domain)

    import rclpy
    from rclpy.context import Context

    from pfaco_ros.core.planner import Planner
    from pfaco_ros.core.world import load_world_file
    from pfaco_ros.resources import default_world_path

    planner = Planner(load_world_file(default_world_path()))
    node = NodeProcess(node_executable(None), [
        '--ros-args', '-p', 'colony.ants:=10', '-p', 'colony.iterations:=10',
        '-p', 'max_planning_time:=10.0'])
    ctx = Context()
    rclpy.init(context=ctx, domain_id=args.domain)
    client = TimelineClient(ctx)
    rng = np.random.default_rng(args.seed)
    batches = []
    try:
        if not client.client.wait_for_service(timeout_sec=60.0):
            raise SystemExit('plan_path did not appear within 60 s')
        bar = progress(total=args.batches, desc='batches', unit='batch')
        for _ in range(args.batches):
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
    print(f'command: {command_line()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
