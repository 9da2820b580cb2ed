"""``plan_client``: ask a running planner_node for one plan, for users without the ros2 CLI.

Examples
--------
plan_client --start 1 -4 1 --goal 5 17 3
plan_client --start 1 -4 1 --goal 5 17 3 --timeout 60 --plot plan.png

Prints the length and number of poses and, from the node's ``/diagnostics`` and
``~/convergence``, the convergence iteration and planning time. Exit code 0 with a
path, 1 when the planner answered with no path, 2 when no answer came in time.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Dict, List, Optional, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.srv import GetPlan
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64MultiArray

from . import conversions as conv
from .core.polyline import path_length
from .core.result import IterationStats
from .service_client import ResendingClient

EXIT_OK, EXIT_NO_PATH, EXIT_NO_ANSWER = 0, 1, 2


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``plan_client``."""
    p = argparse.ArgumentParser(prog='plan_client',
                                description='Call plan_path (nav_msgs/srv/GetPlan) on a '
                                            'running planner_node and print the result.')
    p.add_argument('--start', type=float, nargs='+', required=True, metavar='X',
                   help='start X Y [Z] in the map frame [m]')
    p.add_argument('--goal', type=float, nargs='+', required=True, metavar='X',
                   help='goal X Y [Z] in the map frame [m]')
    p.add_argument('--tolerance', type=float, default=0.0,
                   help='goal tolerance [m] (default 0)')
    p.add_argument('--timeout', type=float, default=60.0,
                   help='seconds to wait for the service and the answer (default 60)')
    p.add_argument('--frame', default='map', help='frame of start and goal (default map)')
    p.add_argument('--service', default='plan_path', help='service name (default plan_path)')
    p.add_argument('--node', default='planner_node',
                   help="the planner's node name, for its ~/convergence (default "
                        'planner_node, in the namespace of the client: run both with '
                        '--ros-args -r __ns:=/uav1 for a vehicle in /uav1)')
    p.add_argument('--plot', metavar='FILE.png',
                   help='write a figure of the path and the convergence curve')
    p.add_argument('--world', metavar='FILE.yaml',
                   help='world file drawn under the path with --plot (default: the '
                        'installed paper_city.yaml)')
    return p


class _Listener:
    """Collects /diagnostics plan statuses and ~/convergence samples."""

    def __init__(self, node: Node, planner_node: str) -> None:
        self.statuses: List[Dict[str, str]] = []
        self.samples: List[tuple] = []
        # Relative unless --node is absolute: with --ros-args -r __ns:=/uav1 the client
        # listens to /uav1/planner_node/convergence, as it calls /uav1/plan_path.
        self.topic = f'{planner_node.rstrip("/")}/convergence'
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                 QoSProfile(depth=50))
        node.create_subscription(Float64MultiArray, self.topic, self._on_sample,
                                 QoSProfile(depth=1000))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name.endswith(': plan'):
                values = conv.status_values(s)
                values['_message'] = s.message
                self.statuses.append(values)

    def _on_sample(self, msg: Float64MultiArray) -> None:
        try:
            self.samples.append(conv.convergence_from_msg(msg))
        except ValueError:
            pass

    def status_for(self, stamp: str) -> Optional[Dict[str, str]]:
        for s in self.statuses:
            if s.get('goal_stamp') == stamp and s.get('source') == 'service':
                return s
        return None

    def history(self, plan_id: int) -> List[IterationStats]:
        by_iter = {h.iteration: h for pid, h in self.samples if pid == plan_id}
        return [by_iter[k] for k in sorted(by_iter)]


def _spin_until(node: Node, done, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not done():
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        rclpy.spin_once(node, timeout_sec=min(left, 0.1))
    return True


def plot_received(world, path: np.ndarray, history: Sequence[IterationStats],
                  filename: str, title: str = '') -> None:
    """Write a PNG with the received path in ``world`` and its convergence curve."""
    from .plotting import write_figure

    pts = path[:, :world.ndim]
    length = path_length(pts)
    write_figure(world, [pts], [f'plan {length:.2f} m'], title or 'plan from planner_node',
                 history, filename, best_label='colony best so far (grid path)',
                 convergence_title='convergence (from ~/convergence)',
                 no_history='no convergence samples received')


def main(argv: Optional[List[str]] = None) -> int:
    """Run the client; return the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(rclpy.utilities.remove_ros_args(['plan_client'] + argv)[1:])
    for what, p in (('--start', args.start), ('--goal', args.goal)):
        if len(p) not in (2, 3) or not all(math.isfinite(v) for v in p):
            print(f'plan_client: {what} needs 2 or 3 finite numbers', file=sys.stderr)
            return EXIT_NO_ANSWER
    rclpy.init(args=['plan_client'] + argv)
    node = rclpy.create_node('plan_client')
    try:
        return _call(node, args)
    except KeyboardInterrupt:
        return EXIT_NO_ANSWER
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _call(node: Node, args) -> int:
    listener = _Listener(node, args.node)
    # Re-sends until the node's first answer arrives: a fresh client's first response can
    # be lost in DDS discovery (pfaco_ros.service_client).
    client = ResendingClient(node, GetPlan, args.service)
    t0 = time.monotonic()
    if not client.wait_for_service(timeout_sec=args.timeout):
        print(f'plan_client: service {client.srv_name} not available after {args.timeout} s',
              file=sys.stderr)
        return EXIT_NO_ANSWER
    # Let the diagnostics and convergence subscriptions match before asking.
    _spin_until(node, lambda: (node.count_publishers('/diagnostics') > 0
                               and node.count_publishers(listener.topic) > 0), 2.0)
    stamp = node.get_clock().now().to_msg()
    future = client.call_async(conv.plan_request(args.start, args.goal, frame_id=args.frame,
                                                 stamp=stamp, tolerance=args.tolerance))
    left = max(0.1, args.timeout - (time.monotonic() - t0))
    rclpy.spin_until_future_complete(node, future, timeout_sec=left)
    if not future.done():
        future.cancel()
        print(f'plan_client: no answer from {client.srv_name} within {args.timeout} s',
              file=sys.stderr)
        return EXIT_NO_ANSWER
    wall = time.monotonic() - t0
    path_msg = future.result().plan
    key = conv.format_stamp(stamp)
    _spin_until(node, lambda: listener.status_for(key) is not None, 2.0)
    status = listener.status_for(key) or {}
    if not path_msg.poses:
        print(f"plan_client: no path: {status.get('_message', 'see the planner log')}")
        return EXIT_NO_PATH
    path = conv.path_to_points(path_msg)
    length = path_length(path)
    line = f'plan: length {length:.3f} m, {len(path)} poses'
    if status:
        line += (f", {status.get('iterations', '?')} iterations, convergence iteration "
                 f"{status.get('convergence_iteration', '?')}, planning time "
                 f"{float(status.get('planning_time_s', 'nan')):.3f} s")
    else:
        line += f', answered in {wall:.3f} s (no diagnostics received)'
    print(line)
    if args.plot:
        from .core.world import load_world_file
        world_path = args.world
        if world_path is None:
            from .resources import default_world_path
            world_path = default_world_path()
        history = listener.history(int(status['plan_id'])) if 'plan_id' in status else []
        plot_received(load_world_file(world_path), path, history, args.plot,
                      title=f"{status.get('planner', 'plan')}: {length:.2f} m")
        print(f'figure: {args.plot}')
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
