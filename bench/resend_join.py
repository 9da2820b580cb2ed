#!/usr/bin/env python3
"""A fresh client's first plan longer than its 2 s re-send: how many plans the node runs.

Starts the installed ``planner_node`` with ``max_planning_time`` ``--budget`` s (default
3 s) and a colony that runs until that budget (10^6 iterations), then runs the installed
``plan_client`` ``--calls`` times, one after the other: each is a fresh client whose
``ResendingClient`` sends its request again after 2 s without an answer, while the node
still plans it. A peer counts the node's ``<node>: plan`` statuses for each call's
``goal_stamp`` (one per plan run for it). Before the node joined a copy to the plan of its
pending original, every call was planned twice. Prints a table with the load average.

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/resend_join.py                   # 5 calls

Exit code 0 when every call was answered and planned once, 1 otherwise.
"""

from __future__ import annotations

import collections
import os
import subprocess
import sys
import threading
import time
from typing import List, Optional

from _machine import command_line, loopback_dds, peer_node
from _tables import bench_parser, Table
from soak import node_executable, NodeProcess


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__)
    p.add_argument('--calls', type=int, default=5)
    p.add_argument('--budget', type=float, default=3.0, help='max_planning_time [s]')
    p.add_argument('--domain', type=int, default=192, help='ROS_DOMAIN_ID')
    p.add_argument('--node', default=None, help='planner_node executable (default: installed)')
    args = p.parse_args(argv)
    loopback_dds(args.domain)

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from pfaco_ros import conversions as conv
    from pfaco_ros.spinner import Spinner

    ctx, peer = peer_node(args.domain, 'resend_join_peer')
    lock = threading.Lock()
    plans: collections.Counter = collections.Counter()     # plan statuses per goal_stamp

    def on_diagnostics(msg) -> None:
        for s in msg.status:
            if s.name.endswith(': plan'):
                with lock:
                    plans[conv.status_values(s).get('goal_stamp')] += 1

    peer.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 100)
    spinner = Spinner(ctx, [peer], threads=1)
    node_bin = node_executable(args.node)
    client_bin = os.path.join(os.path.dirname(node_bin), 'plan_client')
    node = NodeProcess(node_bin, ['--ros-args', '-p', f'max_planning_time:={args.budget}',
                                  '-p', 'colony.iterations:=1000000',
                                  '-p', 'colony.patience:=0'])
    rows = []
    try:
        for _ in range(args.calls):
            with lock:
                before = set(plans)
            t0 = time.monotonic()
            done = subprocess.run([client_bin, '--start', '1', '-4', '1', '--goal', '5', '17',
                                   '3', '--timeout', '90'], capture_output=True, text=True)
            wall = time.monotonic() - t0
            time.sleep(args.budget + 1.0)    # a second plan of a copy ends within its budget
            with lock:
                new = {k: n for k, n in plans.items() if k not in before}
            rows.append((done.returncode, wall, sum(new.values())))
    finally:
        node.stop()
        spinner.close(2.0)
        peer.destroy_node()
        rclpy.try_shutdown(context=ctx)

    table = Table(['call', 'plan_client exit', 'answered after [s]', 'plans run for it'],
                  title=f'fresh plan_client calls, max_planning_time {args.budget:g} s '
                        f'(its re-send after 2 s); load average {os.getloadavg()[0]:.2f}')
    for k, (rc, wall, n) in enumerate(rows, 1):
        table.add(k, rc, f'{wall:.2f}', n)
    table.note(f'command: {command_line()}')
    print(table.text())
    return 0 if all(rc == 0 and n == 1 for rc, _, n in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
