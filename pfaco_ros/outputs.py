"""What the node sends out: publishing that cannot raise into a callback, and statuses.

Every status goes to ``/diagnostics`` named after the node (``uav1/planner_node: plan``
in ``/uav1``); a refused input is also logged (throttled). After SIGINT the context is
gone and ``/rosout`` with it: nothing is published or logged then.
"""

from __future__ import annotations

from typing import Dict, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Path
from rclpy.node import Node

from . import conversions as conv
from .core.errors import PlanningError
from .core.result import IterationStats
from .core.scheduler import FlightEvent

#: The ``hardware_id`` of every status.
HARDWARE_ID = 'pfaco_ros'


class Outputs:
    """The node's publishers, with the status and error reports built on them."""

    def __init__(self, node: Node, *, plan, convergence, diagnostics, markers,
                 plan_markers) -> None:
        self._node = node
        self.plan = plan
        self.convergence = convergence
        # The world's markers and the plan's on two topics: a plan must not re-send a
        # world of up to 200,000 voxels (4.8 MB, 0.2-0.3 s of serialising per plan on a
        # warehouse map); each topic's latched message is still its whole picture.
        self.markers = markers
        self.plan_markers = plan_markers
        self._diagnostics = diagnostics

    @property
    def log(self):
        """Return the node's logger."""
        return self._node.get_logger()

    def ok(self) -> bool:
        """Return True unless the node is going down (its context shut down)."""
        return self._node.context.ok()

    def now(self):
        """Return the node's clock as a stamp."""
        return self._node.get_clock().now().to_msg()

    def name(self, part: str) -> str:
        """Return a status name: 'uav1/planner_node: part' for the node in /uav1."""
        return f'{self._node.get_fully_qualified_name().lstrip("/")}: {part}'

    def empty_path(self, frame_id: str) -> Path:
        """Return the path that answers a plan without result: no poses, stamped now."""
        msg = Path()
        msg.header.frame_id = frame_id
        msg.header.stamp = self.now()
        return msg

    def publish(self, publisher, msg) -> None:
        """Publish, unless the node is going down (then a closed context is expected)."""
        if not self.ok():
            return
        try:
            publisher.publish(msg)
        except Exception as exc:  # rclpy raises several types when shut down
            if self.ok():
                self.log.error(f'cannot publish on {publisher.topic_name}: {exc!r}')

    def convergence_sample(self, plan_id: int, stats: IterationStats) -> bool:
        """Publish one ``~/convergence`` sample, only if someone subscribes; say if it was sent.

        A fast colony runs thousands of iterations a second, and each sample is built
        and published in the planner thread, holding the GIL: with nobody listening (as
        Nav2 does for its optional topics) the sample is not even built.
        """
        if not self.ok() or self.convergence.get_subscription_count() == 0:
            return False
        self.publish(self.convergence, conv.convergence_msg(plan_id, stats))
        return True

    def status(self, status: DiagnosticStatus) -> None:
        """Publish one status on ``/diagnostics``."""
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.now()
        self.publish(self._diagnostics, msg)

    def report(self, part: str, level: int, message: str,
               values: Optional[Dict[str, object]] = None) -> None:
        """Publish the status ``<node>: part`` (``level`` a DiagnosticStatus level)."""
        self.status(conv.diagnostic_status(level=level, name=self.name(part),
                                           hardware_id=HARDWARE_ID, message=message,
                                           values=values))

    def input_error(self, topic: str, exc: PlanningError) -> None:
        """Report a refused input: log (throttled) and an ERROR status; the node goes on."""
        text = f'{topic} refused: {exc.code}: {exc}'
        self.log.error(text, throttle_duration_sec=1.0)
        self.report('input', DiagnosticStatus.ERROR, text,
                    {'topic': topic, 'error_code': exc.code})

    def input_warning(self, topic: str, text: str, log: bool = True, **values: str) -> None:
        """Report an input that cannot arrive: a WARN log and a WARN status naming it.

        ``log=False`` sends the status alone (a standing warning sent again).
        """
        message = f'{topic}: {text}'
        if log:
            self.log.warn(message, throttle_duration_sec=1.0)
        self.report('input', DiagnosticStatus.WARN, message,
                    {'topic': self._node.resolve_topic_name(topic), **values})

    def callback_error(self, what: str, exc: Exception) -> None:
        """Report a bug met by a callback as a refused input; never raise."""
        try:
            self.input_error(what, PlanningError(f'internal error: {exc!r}'))
        except Exception:  # reporting failed too (e.g. shutting down): stay up
            pass

    def flight(self, event: FlightEvent, goal: int, **values: object) -> None:
        """Publish the status of a flight-loop event of goal number ``goal``."""
        # WARN for a blocked plan: the vehicle must not fly on into the obstacle.
        level = DiagnosticStatus.WARN if event == FlightEvent.BLOCKED else DiagnosticStatus.OK
        self.report('flight', level, f'goal {goal}: {event}',
                    {'flight_goal': goal, **values, 'event': event})
