#!/usr/bin/env python3
"""Fresh clients calling plan_path right after wait_for_service: how many first calls are lost.

Starts the installed ``planner_node`` (loopback DDS, a 5 x 5 colony, so answers come in
milliseconds) and runs rounds of ``--clients`` fresh clients at once, each in its own rclpy
context (its own DDS participant, as a new process would have; all in this one process,
which makes the loss frequent: with one client per process it is rare): create the
client, wait for the service, optionally sleep ``--delay``, call ``plan_path`` once and wait
``--timeout`` seconds for the answer. A call without an answer by then is *lost*; the
same client then sends the same request once more, to see whether a second request of
that client is answered.

``--plain`` uses rclpy's ``Client`` as any user's code would; the default is this
project's :class:`pfaco_ros.service_client.ResendingClient` (plan_client, the benches and
the tests' peer of a node process), which copies the request after 2 s, 4 s more, ...
until the first answer arrives. The node runs with every ``failed to send response
(timeout)`` warning shown (the responses rmw_fastrtps dropped because the client's
response reader was not matched within its 100 ms): the table counts them apart from the
responses that were written and still not delivered. docs/robustness.md, "A call that
gets no answer", has the figures.

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    python3 bench/service_race.py --plain          # rclpy's Client: some first calls lost
    python3 bench/service_race.py                  # ResendingClient: none

Exit code 0 when every call got its answer within ``--timeout``, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from typing import List, Optional

from _machine import command_line, loopback_dds
from _tables import bench_parser, Table
from soak import node_executable, SEND_TIMEOUT

#: A goal outside paper_city's bounds: refused at once (GOAL_OUTSIDE_MAP), so the answer
#: leaves the node within milliseconds of the request, inside rmw's 100 ms match wait.
FAR_GOAL = (500.0, 17.0, 3.0)
NODE_ARGS = ['--ros-args', '-p', 'colony.ants:=5', '-p', 'colony.iterations:=5',
             '-p', 'smooth:=false']


def one_client(k: int, args, out: dict) -> None:
    """One fresh participant: client, wait_for_service, one call; record what happened."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from nav_msgs.srv import GetPlan
    from pfaco_ros import conversions as conv
    from pfaco_ros.service_client import ResendingClient

    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f'race_client_{k}', context=ctx)
    client = (node.create_client(GetPlan, '/plan_path') if args.plain
              else ResendingClient(node, GetPlan, '/plan_path'))
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        if not client.wait_for_service(timeout_sec=30.0):
            out[k] = 'no service'
            return
        time.sleep(args.delay)
        stamp = node.get_clock().now().to_msg()
        request = conv.plan_request((1.0, -4.0, 1.0), FAR_GOAL, frame_id='map', stamp=stamp)
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=args.timeout)
        if future.done():
            out[k] = 'answered' if not getattr(client, 'resends', 0) else 'answered (copied)'
            return
        future.cancel()
        again = client.call_async(request)
        executor.spin_until_future_complete(again, timeout_sec=args.timeout)
        out[k] = 'lost, sent again: ' + ('answered' if again.done() else 'lost')
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__, argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument('--clients', type=int, default=24, help='fresh clients per round')
    p.add_argument('--rounds', type=int, default=12)
    p.add_argument('--timeout', type=float, default=10.0, help='per answer [s]')
    p.add_argument('--delay', type=float, default=0.0,
                   help='sleep between wait_for_service and the call [s]')
    p.add_argument('--plain', action='store_true', help="rclpy's Client, no copies")
    p.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default 234)')
    p.add_argument('--executable', default=None, help='planner_node (default: installed)')
    args = p.parse_args(argv)
    loopback_dds(args.domain if args.domain is not None else 234)
    from soak import NodeProcess
    from nav_msgs.srv import GetPlan
    for cls in (GetPlan, GetPlan.Request, GetPlan.Response):
        type(cls).__import_type_support__()    # once, before the client threads race for it

    node = NodeProcess(node_executable(args.executable), NODE_ARGS)
    outcomes: List[str] = []
    try:
        for _ in range(args.rounds):
            out: dict = {}
            threads = [threading.Thread(target=one_client, args=(k, args, out))
                       for k in range(args.clients)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            outcomes += [out.get(k, 'client failed') for k in range(args.clients)]
    finally:
        code, _ = node.stop()
    table = Table(['outcome', 'calls'], title=('rclpy Client' if args.plain
                                               else 'ResendingClient')
                  + f': {args.rounds} rounds x {args.clients} fresh clients, '
                  f'delay {args.delay:g} s, timeout {args.timeout:g} s')
    for outcome in sorted(set(outcomes)):
        table.add(outcome, outcomes.count(outcome))
    lost = sum(o.startswith('lost') or o in ('no service', 'client failed') for o in outcomes)
    table.note(f'node exit code {code}; responses rmw_fastrtps refused to send ("{SEND_TIMEOUT}" '
               f'in the node log): {node.send_timeouts}; the other lost ones were written')
    print(table.text())
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    print(f'\nresult: {"PASS" if lost == 0 else "FAIL"} ({lost} of {len(outcomes)} first calls '
          f'unanswered); load average at the end {load}')
    print(f'command: {command_line()}')
    return 0 if lost == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
