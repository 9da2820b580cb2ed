"""QoS profiles of the node's topics, and the reporting of inputs that cannot arrive.

Maps and the plan are RELIABLE + TRANSIENT_LOCAL, depth 1 (a late subscriber still gets
the last one); every profile can be overridden with ``qos_overrides.<topic>.*``. An input
whose publisher offers an incompatible QoS, or that loses messages, is reported through
the ``warn`` callback given to :func:`subscribe` (the node logs it and publishes a WARN
status naming the topic).
"""

from __future__ import annotations

from typing import Callable, Optional

from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_policy_name_from_kind,
                       QoSProfile, ReliabilityPolicy)
from rclpy.qos_overriding_options import QoSOverridingOptions, QoSPolicyKind

#: ``warn(topic, text, policy=...)``: how :func:`subscribe` reports an input problem.
Warn = Callable[..., None]


def latched() -> QoSProfile:
    """Return RELIABLE + TRANSIENT_LOCAL, depth 1: late subscribers get the last message."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def reliable(depth: int) -> QoSProfile:
    """Return RELIABLE + VOLATILE with ``depth`` messages kept."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def describe(qos: QoSProfile) -> str:
    """Return a QoS as a user would set it: 'reliable, transient_local, depth 1'."""
    return (f'{qos.reliability.name.lower()}, {qos.durability.name.lower()}, '
            f'depth {qos.depth}')


def overrides() -> QoSOverridingOptions:
    """Return the policies a user may override per topic (``qos_overrides.<topic>.*``)."""
    return QoSOverridingOptions(policy_kinds=(QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH,
                                              QoSPolicyKind.RELIABILITY,
                                              QoSPolicyKind.DURABILITY))


def subscribe(node: Node, msg_type, topic: str, callback: Callable, qos: QoSProfile, *,
              group, warn: Warn):
    """Subscribe to an input; a publisher it cannot hear, or lost data, goes to ``warn``."""
    def incompatible(info) -> None:
        policy = qos_policy_name_from_kind(info.last_policy_kind)
        warn(topic, f'a publisher offers QoS incompatible with this subscription ({policy}): '
             f'nothing it sends arrives; publish with {describe(qos)}, or override '
             f'qos_overrides.{node.resolve_topic_name(topic)}.subscription.*', policy=policy)

    def lost(info) -> None:
        warn(topic, f'{info.total_count_change} message(s) lost ({info.total_count} in all): '
             f'publish with {describe(qos)}', policy='message_lost')

    events = SubscriptionEventCallbacks(incompatible_qos=incompatible, message_lost=lost)
    kwargs = dict(callback_group=group, qos_overriding_options=overrides())
    try:
        return node.create_subscription(msg_type, topic, callback, qos,
                                        event_callbacks=events, **kwargs)
    except UnsupportedEventTypeError:  # an RMW without message_lost: keep the rest
        events.message_lost = None
        return node.create_subscription(msg_type, topic, callback, qos,
                                        event_callbacks=events, **kwargs)


def publisher(node: Node, msg_type, topic: str, qos: QoSProfile,
              group: Optional[object] = None):
    """Create a publisher whose QoS a user may override."""
    return node.create_publisher(msg_type, topic, qos, qos_overriding_options=overrides(),
                                 callback_group=group)
