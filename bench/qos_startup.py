#!/usr/bin/env python3
"""A publisher the node cannot hear, up before the node starts: reported once, every time.

Keeps a best-effort ``PointCloud2`` publisher on ``/obstacles`` up (the node's
subscription is reliable: they cannot match), then starts the installed ``planner_node``
``--starts`` times. Each start waits up to ``--timeout`` seconds for the node's WARN line
``obstacles: a publisher offers QoS incompatible ...`` on stderr, then counts those lines
and the ``<node>: input`` WARN statuses on ``/diagnostics`` naming ``/obstacles`` (one of
each is expected: none is a missed warning, two a duplicate), and stops the node with
SIGINT. Prints a table of the starts.

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/qos_startup.py                   # 20 starts

Exit code 0 when every start reported the publisher exactly once, 1 otherwise.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import List, Optional

from _machine import command_line, loopback_dds, peer_node
from _tables import bench_parser, Table
from soak import node_executable

WARNING = 'obstacles: a publisher offers QoS incompatible'


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__)
    p.add_argument('--starts', type=int, default=20)
    p.add_argument('--timeout', type=float, default=20.0,
                   help='per start, from the spawn to the warning [s]')
    p.add_argument('--settle', type=float, default=1.0,
                   help='wait after the warning, for a duplicate [s]')
    p.add_argument('--domain', type=int, default=73, help='ROS_DOMAIN_ID')
    args = p.parse_args(argv)
    loopback_dds(args.domain)

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2

    from pfaco_ros.spinner import Spinner

    ctx, peer = peer_node(args.domain, 'qos_startup_peer')
    lock = threading.Lock()
    statuses: List[int] = [0]

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for s in msg.status:
            values = {kv.key: kv.value for kv in s.values}
            if (s.name.endswith(': input') and s.level == DiagnosticStatus.WARN
                    and values.get('topic') == '/obstacles'):
                with lock:
                    statuses[0] += 1

    peer.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 100)
    lossy = peer.create_publisher(PointCloud2, '/obstacles', qos_profile_sensor_data)
    spinner = Spinner(ctx, [peer], threads=1)
    exe = node_executable(None)
    rows = []
    try:
        for _ in range(args.starts):
            with lock:
                statuses[0] = 0
            err = tempfile.TemporaryFile('w+')
            t0 = time.monotonic()
            proc = subprocess.Popen([exe, '--ros-args', '-p', 'colony.ants:=10'],
                                    stdout=subprocess.DEVNULL, stderr=err, text=True)
            seen: Optional[float] = None
            while time.monotonic() - t0 < args.timeout and proc.poll() is None:
                err.seek(0)
                if WARNING in err.read():
                    seen = time.monotonic() - t0
                    break
                time.sleep(0.05)
            time.sleep(args.settle)
            proc.send_signal(signal.SIGINT)
            code = proc.wait(15.0)
            err.seek(0)
            logs = err.read().count(WARNING)
            with lock:
                rows.append((seen, logs, statuses[0], code))
    finally:
        spinner.close()
        peer.destroy_publisher(lossy)
        peer.destroy_node()
        rclpy.try_shutdown(context=ctx)
    table = Table(['start', 'warned after', 'WARN logs', '/diagnostics WARNs', 'exit'],
                  title='A best-effort /obstacles publisher up before each start')
    for k, (seen, logs, diag, code) in enumerate(rows):
        table.add(k + 1, f'{seen:.2f} s' if seen is not None else 'MISSED', logs, diag, code)
    missed = sum(1 for r in rows if r[1] == 0)
    once = sum(1 for r in rows if r[1] == 1 and r[2] >= 1)
    table.note(f'{missed} of {len(rows)} starts missed the warning; {once} warned exactly once '
               f'(log) with a /diagnostics WARN; load average {os.getloadavg()[0]:.1f}; '
               'measured while the machine was shared')
    print(table.text())
    print(f'command: {command_line()}')
    return 0 if once == len(rows) else 1


if __name__ == '__main__':
    sys.exit(main())
