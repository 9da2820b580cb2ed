"""QoS profiles of the node's topics, and the reporting of inputs that cannot arrive.

Maps and the plan are RELIABLE + TRANSIENT_LOCAL, depth 1 (a late subscriber still gets
the last one); every profile can be overridden with ``qos_overrides.<topic>.*``. An input
whose publisher offers an incompatible QoS, or that loses messages, is reported through
the ``warn`` callback given to :func:`subscribe` (the node logs it and publishes a WARN
status naming the topic).

The incompatible-QoS event is not relied on alone: it comes once, when DDS discovers the
publisher, and an RMW may lose one raised before an executor set its callback (reported
for rmw_cyclonedds; not seen with rmw_fastrtps here). :class:`UnheardPublishers` also
reads the ROS graph, once the node spins and then every second, and reports each
incompatible publisher once, whichever of the two sees it first; and it sends the standing
warnings again to a ``/diagnostics`` listener that matches later, because the status is
sent once and a listener not matched yet at start-up missed it (docs/robustness.md, *A
publisher up before the node starts*).
"""

from __future__ import annotations

import threading
from typing import Callable, Dict, Optional, Set, Tuple

from rclpy.event_handler import (PublisherEventCallbacks, SubscriptionEventCallbacks,
                                 UnsupportedEventTypeError)
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_check_compatible,
                       qos_policy_name_from_kind, QoSCompatibility, QoSProfile,
                       ReliabilityPolicy)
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


#: The period of :meth:`UnheardPublishers.check` [s]: how late at most a publisher whose
#: event was missed is reported. Each check reads the graph once per input (well under a
#: millisecond for a few publishers, on the spinning thread).
UNHEARD_CHECK_PERIOD = 1.0

#: The policy named by each error of rmw's QoS check (``rmw_qos_profile_check_compatible``),
#: by a word of its reason, in the order rmw checks them.
_REASON_POLICIES = (('reliable', 'RELIABILITY'), ('transient local', 'DURABILITY'),
                    ('deadline', 'DEADLINE'), ('liveliness', 'LIVELINESS'))


def incompatible_policy(offered: QoSProfile, requested: QoSProfile) -> Optional[str]:
    """Return the policy that keeps ``offered`` from ``requested``, or None if they match.

    Parameters
    ----------
    offered : QoSProfile
        A publisher's QoS (as the ROS graph reports it).
    requested : QoSProfile
        The subscription's QoS (after the ``qos_overrides.*`` parameters).

    Returns
    -------
    str or None
        The policy's name as the incompatible-QoS event gives it ('RELIABILITY', ...);
        'QOS' for an error rmw names otherwise; None when they can match (rmw's WARNING,
        a policy left to the system default, counts as a match: DDS decides).
    """
    compatibility, reason = qos_check_compatible(offered, requested)
    if compatibility != QoSCompatibility.ERROR:
        return None
    reason = reason.lower()
    return next((policy for word, policy in _REASON_POLICIES if word in reason), 'QOS')


def incompatible_text(node: Node, topic: str, qos: QoSProfile, policy: str) -> str:
    """Return the warning about a publisher ``topic``'s subscription cannot hear."""
    return (f'a publisher offers QoS incompatible with this subscription ({policy}): '
            f'nothing it sends arrives; publish with {describe(qos)}, or override '
            f'qos_overrides.{node.resolve_topic_name(topic)}.subscription.*')


class UnheardPublishers:
    """Report each publisher an input cannot hear once: from its event or from the graph.

    Parameters
    ----------
    node : Node
        The node whose inputs are watched.
    warn : callable
        ``warn(topic, text, policy=..., log=True)``: as for :func:`subscribe`; with
        ``log=False`` only the status is sent (:meth:`repeat`).

    Notes
    -----
    The event counts the incompatible publishers a subscription met (``total_count``);
    the graph names them (``endpoint_gid``). A publisher the event reported before the
    graph showed it is counted as *pending* and not reported again when the graph shows it.
    """

    def __init__(self, node: Node, warn: Warn) -> None:
        self._node = node
        self._warn = warn
        self._lock = threading.Lock()
        self._inputs: Dict[str, object] = {}          # topic -> subscription
        self._seen: Dict[str, Set[Tuple[int, ...]]] = {}   # topic -> gids reported
        self._reported: Dict[str, int] = {}          # topic -> publishers reported
        self._pending: Dict[str, int] = {}           # topic -> reported by the event only
        #: topic -> {gid or event number: (text, policy)}: what :meth:`repeat` sends.
        self._standing: Dict[str, Dict[object, Tuple[str, str]]] = {}

    def watch(self, topic: str, subscription) -> None:
        """Watch ``subscription`` of input ``topic``."""
        with self._lock:
            self._inputs[topic] = subscription
            self._seen.setdefault(topic, set())
            self._reported.setdefault(topic, 0)
            self._pending.setdefault(topic, 0)

    def check(self) -> None:
        """Report every incompatible publisher in the graph not reported yet."""
        with self._lock:
            topics = list(self._inputs)
        for topic in topics:
            self._check(topic)

    def event(self, topic: str, info) -> None:
        """Take an incompatible-QoS event of ``topic``: report what the graph has not."""
        self._check(topic)
        with self._lock:
            missing = info.total_count - self._reported[topic]
            if missing <= 0:                 # the graph check reported it (now or before)
                return
            self._reported[topic] += missing
            self._pending[topic] += missing
        self._report(topic, ('event', info.total_count),
                     qos_policy_name_from_kind(info.last_policy_kind))

    def repeat(self) -> None:
        """Send the status of every standing warning again, without a log line.

        For a ``/diagnostics`` listener that matched after the warning: a status is sent
        once, volatile, and a warning found while the node starts (its first second) is
        otherwise lost to every listener not matched yet.
        """
        with self._lock:
            standing = [(topic, text, policy) for topic, texts in self._standing.items()
                        for text, policy in texts.values()]
        for topic, text, policy in standing:
            self._warn(topic, text, policy=policy, log=False)

    def _report(self, topic: str, key, policy: str) -> None:
        text = incompatible_text(self._node, topic, self._inputs[topic].qos_profile, policy)
        with self._lock:
            self._standing.setdefault(topic, {})[key] = (text, policy)
        self._warn(topic, text, policy=policy)

    def _check(self, topic: str) -> None:
        with self._lock:
            subscription = self._inputs[topic]
        qos = subscription.qos_profile
        try:
            publishers = self._node.get_publishers_info_by_topic(subscription.topic_name)
        except Exception:  # the node shutting down: nothing to report any more
            return
        for info in publishers:
            policy = incompatible_policy(info.qos_profile, qos)
            if policy is None:
                continue
            gid = tuple(info.endpoint_gid)
            with self._lock:
                if gid in self._seen[topic]:
                    continue
                self._seen[topic].add(gid)
                if self._pending[topic] > 0:     # its event already warned
                    self._pending[topic] -= 1
                    continue
                self._reported[topic] += 1
            self._report(topic, gid, policy)


def subscribe(node: Node, msg_type, topic: str, callback: Callable, qos: QoSProfile, *,
              group, warn: Warn, unheard: Optional[UnheardPublishers] = None):
    """Subscribe to an input; a publisher it cannot hear, or lost data, goes to ``warn``.

    With ``unheard``, incompatible publishers are reported by it (event and graph, once
    each); without, by the event alone.
    """
    def incompatible(info) -> None:
        if unheard is not None:
            unheard.event(topic, info)
            return
        policy = qos_policy_name_from_kind(info.last_policy_kind)
        warn(topic, incompatible_text(node, topic, qos, policy), policy=policy)

    def lost(info) -> None:
        warn(topic, f'{info.total_count_change} message(s) lost ({info.total_count} in all): '
             f'publish with {describe(qos)}', policy='message_lost')

    events = SubscriptionEventCallbacks(incompatible_qos=incompatible, message_lost=lost)
    kwargs = dict(callback_group=group, qos_overriding_options=overrides())
    try:
        sub = node.create_subscription(msg_type, topic, callback, qos,
                                       event_callbacks=events, **kwargs)
    except UnsupportedEventTypeError:  # an RMW without message_lost: keep the rest
        events.message_lost = None
        sub = node.create_subscription(msg_type, topic, callback, qos,
                                       event_callbacks=events, **kwargs)
    if unheard is not None:
        unheard.watch(topic, sub)
    return sub


def publisher(node: Node, msg_type, topic: str, qos: QoSProfile,
              group: Optional[object] = None, matched: Optional[Callable] = None):
    """Create a publisher whose QoS a user may override.

    ``matched(info)`` is called when a subscription matches it or leaves (rclpy's matched
    event, ``info.current_count_change`` > 0 for a new one).
    """
    events = PublisherEventCallbacks(matched=matched) if matched is not None else None
    return node.create_publisher(msg_type, topic, qos, qos_overriding_options=overrides(),
                                 callback_group=group, event_callbacks=events)
