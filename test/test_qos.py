"""Publishers an input cannot hear: found in the ROS graph, reported once with the event."""

import time
from types import SimpleNamespace

from pfaco_ros.qos import incompatible_policy, reliable, subscribe, UnheardPublishers
from planner_harness import dds_context
import pytest
import rclpy
from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSPolicyKind, QoSProfile,
                       ReliabilityPolicy)
from sensor_msgs.msg import PointCloud2


@pytest.fixture
def nodes():
    """Two nodes in one loopback context, never spun: no event callback can run."""
    ctx = dds_context(offset=60)
    sub_node = rclpy.create_node('qos_sub', context=ctx)
    pub_node = rclpy.create_node('qos_pub', context=ctx)
    yield sub_node, pub_node
    sub_node.destroy_node()
    pub_node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _wait_in_graph(node, topic: str, count: int) -> None:
    deadline = time.monotonic() + 10.0
    while len(node.get_publishers_info_by_topic(topic)) < count:
        assert time.monotonic() < deadline, f'{count} publisher(s) of {topic} not in the graph'
        time.sleep(0.02)


def _event(total_count: int) -> SimpleNamespace:
    """Return what rclpy's incompatible-QoS event gives: a count and the last policy."""
    return SimpleNamespace(total_count=total_count,
                           last_policy_kind=int(QoSPolicyKind.RELIABILITY))


def test_the_policy_that_keeps_a_publisher_out_is_named():
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    assert incompatible_policy(qos_profile_sensor_data, reliable(1)) == 'RELIABILITY'
    assert incompatible_policy(reliable(1), latched) == 'DURABILITY'
    assert incompatible_policy(reliable(1), reliable(1)) is None
    assert incompatible_policy(latched, qos_profile_sensor_data) is None


def test_a_publisher_found_only_in_the_graph_is_reported_once_and_not_again_by_its_event(
        nodes):
    sub_node, pub_node = nodes
    warnings = []
    unheard = UnheardPublishers(sub_node, lambda topic, text, **kw: warnings.append(
        (topic, text, kw)))
    subscribe(sub_node, PointCloud2, 'obstacles', lambda msg: None, reliable(1), group=None,
              warn=None, unheard=unheard)
    pub_node.create_publisher(PointCloud2, '/obstacles', qos_profile_sensor_data)
    pub_node.create_publisher(PointCloud2, '/obstacles', reliable(1))   # one it can hear
    _wait_in_graph(sub_node, '/obstacles', 2)
    unheard.check()
    assert len(warnings) == 1
    topic, text, kw = warnings[0]
    assert topic == 'obstacles' and kw == {'policy': 'RELIABILITY'}
    assert 'publish with reliable, volatile, depth 1' in text
    assert 'qos_overrides./obstacles.subscription.*' in text
    unheard.check()
    unheard.event('obstacles', _event(1))
    assert len(warnings) == 1                  # the same publisher: no second warning
    unheard.repeat()                           # a late /diagnostics listener: status only
    assert warnings[1][2] == {'policy': 'RELIABILITY', 'log': False}


def test_a_publisher_its_event_reported_first_is_not_reported_again_by_the_graph(nodes):
    sub_node, pub_node = nodes
    warnings = []
    unheard = UnheardPublishers(sub_node, lambda topic, text, **kw: warnings.append(kw))
    subscribe(sub_node, PointCloud2, 'obstacles', lambda msg: None, reliable(1), group=None,
              warn=None, unheard=unheard)
    # The event can come before the graph shows the publisher: it warns at once ...
    unheard.event('obstacles', _event(1))
    assert warnings == [{'policy': 'RELIABILITY'}]
    pub_node.create_publisher(PointCloud2, '/obstacles', qos_profile_sensor_data)
    _wait_in_graph(sub_node, '/obstacles', 1)
    unheard.check()                            # ... and the graph's publisher is that one
    assert len(warnings) == 1
    pub_node.create_publisher(PointCloud2, '/obstacles', qos_profile_sensor_data)
    _wait_in_graph(sub_node, '/obstacles', 2)
    unheard.check()                            # a second one is new
    assert len(warnings) == 2
