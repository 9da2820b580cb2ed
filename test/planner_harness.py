"""Test harness of the planner node: its own rclpy context, an executor thread, a peer node.

Every wait is on a condition that the peer's callbacks notify, or on a future, each with
a timeout; nothing sleeps blindly.
"""

import os
import threading
import time
from typing import Callable, List, Optional

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from nav_msgs.srv import GetPlan
from pfaco_ros import conversions as conv
from pfaco_ros.node import PlannerNode
from pfaco_ros.service_client import ResendingClient
from pfaco_ros.spinner import Spinner
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

#: First plans in a fresh process may compile numba kernels.
FIRST_PLAN_TIMEOUT = 90.0
#: Small colony for fast tests.
SMALL = {'colony.ants': 10, 'colony.iterations': 10}


def dds_domain(offset: int = 0) -> int:
    """Return a DDS domain for this test process (100..199), distinct per process."""
    return 100 + (os.getpid() + offset) % 100


def isolate_dds(domain: int) -> None:
    """Keep DDS on loopback and on ``domain`` (for rclpy.init and child processes)."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(domain)


def dds_context(offset: int = 0, args=None) -> Context:
    """Return an rclpy context initialised on loopback DDS and this process's domain."""
    domain = dds_domain(offset)
    isolate_dds(domain)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, args=args)
    return ctx


def hold(monkeypatch, module, name: str, timeout: float = 30.0):
    """Hold calls of ``module.name`` until released; return (entered, release) events.

    The stand-in sets ``entered``, waits up to ``timeout`` s for ``release`` (asserting it
    came), then calls the real function: a large message's conversion, still under way.
    """
    real = getattr(module, name)
    entered, release = threading.Event(), threading.Event()

    def held(*args, **kwargs):
        entered.set()
        assert release.wait(timeout)
        return real(*args, **kwargs)
    monkeypatch.setattr(module, name, held)
    return entered, release


def latched() -> QoSProfile:
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Peer:
    """A node that talks to the planner over DDS and records what it hears.

    Its names are relative, so a peer in ``namespace`` talks to the planner node started
    in that namespace (``--ros-args -r __ns:=/uav1``); /diagnostics is shared by all.
    """

    def __init__(self, context: Context, namespace: str = '/', node_name='planner_node',
                 node_in_context: bool = False):
        self.node = rclpy.create_node('test_peer', namespace=namespace, context=context)
        self._cond = threading.Condition()
        self.plans: List[Path] = []
        self.samples: List[tuple] = []
        self.statuses: List[dict] = []
        self.markers: List[MarkerArray] = []
        self.plan_markers: List[MarkerArray] = []
        n = self.node
        self.map_pub = n.create_publisher(OccupancyGrid, 'map', latched())
        self.cloud_pub = n.create_publisher(PointCloud2, 'obstacles', 5)
        self.markers_pub = n.create_publisher(MarkerArray, 'obstacle_markers', 10)
        self.start_pub = n.create_publisher(PoseStamped, 'start_pose', 10)
        self.goal_pub = n.create_publisher(PoseStamped, 'goal_pose', 10)
        self.odom_pub = n.create_publisher(Odometry, 'odom', 10)
        n.create_subscription(Path, 'plan', self._record(self.plans), latched())
        self.convergence_sub = n.create_subscription(
            Float64MultiArray, f'{node_name}/convergence', self._on_sample, 1000)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)
        n.create_subscription(MarkerArray, f'{node_name}/markers',
                              self._record(self.markers), latched())
        n.create_subscription(MarkerArray, f'{node_name}/plan_markers',
                              self._record(self.plan_markers), latched())
        # A node in another process may lose a fresh client's first response (DDS
        # discovery, pfaco_ros.service_client); one in this context shares its DDS
        # participant and matches locally: there a copy is never needed.
        self.client = (n.create_client(GetPlan, 'plan_path') if node_in_context
                       else ResendingClient(n, GetPlan, 'plan_path'))
        self.cancel_client = n.create_client(Trigger, f'{node_name}/cancel')

    def _record(self, store):
        def callback(msg):
            with self._cond:
                store.append(msg)
                self._cond.notify_all()
        return callback

    def _on_sample(self, msg):
        with self._cond:
            self.samples.append(conv.convergence_from_msg(msg))
            self._cond.notify_all()

    def _on_diagnostics(self, msg):
        with self._cond:
            for s in msg.status:
                values = conv.status_values(s)
                values.update(_name=s.name, _level=s.level, _message=s.message)
                self.statuses.append(values)
            self._cond.notify_all()

    def wait_for(self, predicate: Callable[[], object], timeout: float, what: str = ''):
        """Wait until ``predicate()`` is truthy (re-checked on every message); return it."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                value = predicate()
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f'timed out after {timeout} s waiting for {what}')
                self._cond.wait(min(left, 0.2))

    def status(self, name_suffix: str, **match) -> Optional[dict]:
        """Return the latest status whose name ends with ``name_suffix`` and matches."""
        for s in reversed(self.statuses):
            if s['_name'].endswith(name_suffix) and all(s.get(k) == v
                                                        for k, v in match.items()):
                return s
        return None

    def call(self, start, goal, *, tolerance: float = 0.0, frame: str = 'map',
             timeout: float = FIRST_PLAN_TIMEOUT):
        """Call plan_path and return ``(path, goal_stamp)``."""
        assert self.client.wait_for_service(timeout_sec=10.0), 'plan_path not available'
        future = self.call_async(start, goal, tolerance=tolerance, frame=frame)
        return self.result(future, timeout)

    def call_async(self, start, goal, *, tolerance: float = 0.0, frame: str = 'map'):
        stamp = self.node.get_clock().now().to_msg()
        future = self.client.call_async(conv.plan_request(start, goal, frame_id=frame,
                                                          stamp=stamp, tolerance=tolerance))
        future.goal_stamp = conv.format_stamp(stamp)
        return future

    def cancel(self, timeout: float = 10.0):
        """Call ``~/cancel``; return its response (success, message)."""
        assert self.cancel_client.wait_for_service(timeout_sec=10.0), 'no ~/cancel'
        future = self.cancel_client.call_async(Trigger.Request())
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        assert done.wait(timeout), f'~/cancel gave no answer within {timeout} s'
        return future.result()

    def result(self, future, timeout: float):
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        assert done.wait(timeout), f'plan_path gave no answer within {timeout} s'
        return future.result().plan, future.goal_stamp


class Harness:
    """A PlannerNode and a Peer in one context, each spun by its own executor thread.

    The node gets the executor ``main()`` spins (``node_executor()``: rclpy's
    EventsExecutor); the peer, a separate program in real use, its own single-threaded
    one. (On one shared executor the peer's callbacks for the node's per-iteration
    messages slowed the node's plans through contention for the GIL: 1.5-2x on an idle
    machine, far more on a busy one.)
    """

    def __init__(self, context: Context, overrides: Optional[dict] = None):
        params = [Parameter(k, value=v) for k, v in (overrides or {}).items()]
        self.node = PlannerNode(context=context, parameter_overrides=params)
        self.peer = Peer(context, node_in_context=True)
        self.spinner = Spinner(context, [self.node], events=True)
        self.peer_spinner = Spinner(context, [self.peer.node], threads=1)

    def wait_matched(self, timeout: float = 10.0) -> None:
        """Wait until every publisher on both sides has matched its subscriber.

        Discovery has no future to wait on, so this polls the match counts.
        """
        p = self.peer
        # The node's publishers through rclpy's public Node.publishers (which also
        # holds /rosout and /parameter_events: those are not waited for).
        ours = {'/plan', '/diagnostics', '/planner_node/convergence', '/planner_node/markers',
                '/planner_node/plan_markers'}
        pubs = [pub for pub in self.node.publishers if pub.topic_name in ours]
        assert len(pubs) == len(ours), [pub.topic_name for pub in self.node.publishers]
        pubs += [p.map_pub, p.cloud_pub, p.markers_pub, p.start_pub, p.goal_pub, p.odom_pub]
        deadline = time.monotonic() + timeout
        while not all(pub.get_subscription_count() > 0 for pub in pubs):
            if time.monotonic() > deadline:
                raise AssertionError('publishers and subscriptions did not match')
            time.sleep(0.01)

    def close(self) -> None:
        self.node.stop()
        self.spinner.close()
        self.peer_spinner.close()
        self.node.destroy_node()
        self.peer.node.destroy_node()


def open_harness(overrides: Optional[dict] = None, args=None, offset: int = 0) -> Harness:
    """Return a matched Harness in a fresh context on this process's DDS domain.

    ``overrides`` default to :data:`SMALL`; close it with :func:`close_harness`.
    """
    ctx = dds_context(offset, args)
    h = Harness(ctx, SMALL if overrides is None else overrides)
    h.context = ctx
    h.wait_matched()
    return h


def close_harness(h: Harness) -> None:
    """Close a harness of :func:`open_harness` and shut its context down."""
    h.close()
    rclpy.try_shutdown(context=h.context)
