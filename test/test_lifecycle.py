"""planner_node as a managed (lifecycle) node: every transition over DDS, and what each state does.

Transitions are driven with lifecycle_msgs' ChangeState, GetState and GetAvailableTransitions
from the peer node, as ``ros2 lifecycle`` or Nav2's lifecycle manager would.
"""

import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from messages import cube, pose, wall_grid
from pfaco_ros import conversions as conv
from pfaco_ros import worker
from pfaco_ros.core.world import load_world_file
from planner_harness import FIRST_PLAN_TIMEOUT, hold, SMALL
import pytest
from visualization_msgs.msg import MarkerArray

LONG = {'colony.ants': 10, 'colony.iterations': 1_000_000, 'colony.patience': 0,
        'max_planning_time': 0.0}
MANUAL = {'lifecycle': True, 'autostart': False}
#: Start and goal on both sides of wall_grid()'s wall (2D, in the default world's bounds).
MAP_START, MAP_GOAL = (1.0, -4.0), (1.0, 10.0)


class Lifecycle:
    """A client of the node's lifecycle services, as ``ros2 lifecycle`` is."""

    def __init__(self, peer, node='/planner_node'):
        n = peer.node
        self.change_client = n.create_client(ChangeState, f'{node}/change_state')
        self.state_client = n.create_client(GetState, f'{node}/get_state')
        self.transitions_client = n.create_client(GetAvailableTransitions,
                                                  f'{node}/get_available_transitions')
        for client in (self.change_client, self.state_client, self.transitions_client):
            assert client.wait_for_service(timeout_sec=10.0), client.srv_name

    @staticmethod
    def call(client, request, timeout=30.0):
        """Call a lifecycle service of the node and return its answer."""
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        assert done.wait(timeout), f'{client.srv_name} gave no answer within {timeout} s'
        return future.result()

    def change(self, transition_id: int) -> bool:
        request = ChangeState.Request()
        request.transition.id = transition_id
        return self.call(self.change_client, request).success

    def state(self) -> str:
        return self.call(self.state_client, GetState.Request()).current_state.label

    def transitions(self) -> set:
        answer = self.call(self.transitions_client, GetAvailableTransitions.Request())
        return {t.transition.label for t in answer.available_transitions}


def _refused_call(h, start, goal, state):
    """Call plan_path; assert an empty path and a NOT_ACTIVE plan status naming ``state``."""
    path_msg, stamp = h.peer.call(start, goal)
    assert not path_msg.poses
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'NOT_ACTIVE')
    assert s['_level'] == DiagnosticStatus.ERROR and s['error_code'] == 'NOT_ACTIVE', s
    assert f'is {state}' in s['_message'] and 'change_state' in s['_message'], s
    return s


def _world_statuses(h):
    return [s for s in h.peer.statuses if s['_name'].endswith(': world')]


def _pose(h, point):
    return pose(point, stamp=h.peer.node.get_clock().now().to_msg())


def test_without_lifecycle_the_node_offers_no_lifecycle_interface(harness):
    h = harness()
    h.peer.client.wait_for_service(timeout_sec=10.0)
    services = {name for name, _ in h.peer.node.get_service_names_and_types_by_node(
        'planner_node', '/')}
    topics = {name for name, _ in h.peer.node.get_publisher_names_and_types_by_node(
        'planner_node', '/')}
    assert '/plan_path' in services and '/plan' in topics
    assert not {s for s in services if 'state' in s or 'transition' in s}, services
    assert '/planner_node/transition_event' not in topics


def test_every_transition_from_unconfigured_to_finalized(harness):
    h = harness({**SMALL, **MANUAL})
    life = Lifecycle(h.peer)
    world = load_world_file(h.node.config.world_file)
    answer = life.call(life.state_client, GetState.Request())
    assert (answer.current_state.id, answer.current_state.label) == (
        State.PRIMARY_STATE_UNCONFIGURED, 'unconfigured')
    assert life.transitions() == {'configure', 'shutdown'}
    assert not life.change(Transition.TRANSITION_ACTIVATE), 'activate needs configure first'
    assert life.state() == 'unconfigured'
    # Unconfigured: no world is loaded, plans are refused, world inputs too.
    _refused_call(h, world.start, world.goal, 'unconfigured')
    assert not _world_statuses(h)
    h.peer.map_pub.publish(wall_grid())
    s = h.peer.wait_for(lambda: h.peer.status(': input', topic='map'), 10, 'map refused')
    assert s['error_code'] == 'NOT_ACTIVE' and 'unconfigured' in s['_message']

    # configure loads world_file; an inactive node still plans nothing.
    assert life.change(Transition.TRANSITION_CONFIGURE)
    assert life.state() == 'inactive'
    assert life.transitions() == {'activate', 'cleanup', 'shutdown'}
    first = h.peer.wait_for(lambda: _world_statuses(h), 30, 'the world_file world')[-1]
    assert first['source'] == 'world_file paper_city.yaml'
    _refused_call(h, world.start, world.goal, 'inactive')
    h.peer.goal_pub.publish(_pose(h, world.goal))
    s = h.peer.wait_for(lambda: h.peer.status(': input', topic='goal_pose'), 10, 'goal')
    assert s['error_code'] == 'NOT_ACTIVE' and 'is inactive' in s['_message']
    assert h.node.scheduler.active is None, 'a refused goal is not the active goal'

    # activate: plans as an unmanaged node does.
    assert life.change(Transition.TRANSITION_ACTIVATE)
    assert life.state() == 'active'
    assert life.transitions() == {'deactivate', 'shutdown'}
    path_msg, _ = h.peer.call(world.start, world.goal, timeout=FIRST_PLAN_TIMEOUT)
    assert conv.path_to_points(path_msg)[-1] == pytest.approx(world.goal)

    # deactivate, cleanup (the world is dropped), configure again: world_file read again.
    assert life.change(Transition.TRANSITION_DEACTIVATE)
    assert life.state() == 'inactive'
    _refused_call(h, world.start, world.goal, 'inactive')
    assert life.change(Transition.TRANSITION_CLEANUP)
    assert life.state() == 'unconfigured'
    assert life.change(Transition.TRANSITION_CONFIGURE)
    again = h.peer.wait_for(lambda: [s for s in _world_statuses(h)
                                     if s['version'] != first['version']], 30,
                            'world_file loaded again')[-1]
    assert again['source'] == 'world_file paper_city.yaml'

    # shutdown from inactive: finalized, the planner thread ends, calls get an empty path.
    assert life.change(Transition.TRANSITION_INACTIVE_SHUTDOWN)
    assert life.state() == 'finalized'
    assert life.transitions() == set()
    h.peer.wait_for(lambda: not h.node.worker_alive, 10, 'the planner thread to end')
    path_msg, _ = h.peer.call(world.start, world.goal, timeout=10.0)
    assert not path_msg.poses


def test_cleanup_drops_the_world_and_shutdown_from_unconfigured(harness):
    # No world_file: the only world is the map, so after cleanup there is none.
    h = harness({**SMALL, 'lifecycle': True, 'world_file': ''})
    life = Lifecycle(h.peer)
    assert life.state() == 'active', 'autostart configures and activates'
    h.peer.map_pub.publish(wall_grid())
    h.peer.wait_for(lambda: h.peer.status(': world', source='map'), 30, 'the map world')
    path_msg, _ = h.peer.call(MAP_START, MAP_GOAL, timeout=FIRST_PLAN_TIMEOUT)
    assert conv.path_to_points(path_msg)[-1][:2] == pytest.approx(MAP_GOAL)
    assert life.change(Transition.TRANSITION_DEACTIVATE)
    assert life.change(Transition.TRANSITION_CLEANUP)
    h.peer.start_pub.publish(_pose(h, MAP_START))
    s = h.peer.wait_for(lambda: h.peer.status(': input', topic='start_pose'), 10,
                        'start_pose refused while unconfigured')
    assert s['error_code'] == 'NOT_ACTIVE'
    assert life.change(Transition.TRANSITION_CONFIGURE)
    assert life.change(Transition.TRANSITION_ACTIVATE)
    path_msg, stamp = h.peer.call(MAP_START, MAP_GOAL)
    assert not path_msg.poses
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'NO_MAP')
    assert s['error_code'] == 'NO_MAP', 'cleanup must have dropped the map'
    assert life.change(Transition.TRANSITION_DEACTIVATE)
    assert life.change(Transition.TRANSITION_CLEANUP)
    assert life.change(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert life.state() == 'finalized'
    h.peer.wait_for(lambda: not h.node.worker_alive, 10, 'the planner thread to end')


def test_deactivate_and_shutdown_cancel_the_running_plan(harness):
    h = harness({**LONG, 'lifecycle': True})
    life = Lifecycle(h.peer)
    world = load_world_file(h.node.config.world_file)
    assert life.state() == 'active'

    def cancelled_by(transition_id, why):
        count = len(h.peer.samples)
        h.peer.goal_pub.publish(_pose(h, world.goal))
        plan_id = h.peer.wait_for(lambda: h.peer.samples[count:], FIRST_PLAN_TIMEOUT,
                                  'the long plan to run')[0][0]
        assert life.change(transition_id)
        s = h.peer.wait_for(lambda: h.peer.status(': plan', plan_id=str(plan_id)), 10,
                            'the cancelled plan')
        assert s['error_code'] == 'CANCELLED' and why in s['_message'], s

    cancelled_by(Transition.TRANSITION_DEACTIVATE, 'deactivated')
    assert life.state() == 'inactive'
    assert life.change(Transition.TRANSITION_ACTIVATE)
    cancelled_by(Transition.TRANSITION_ACTIVE_SHUTDOWN, 'shutting down')
    assert life.state() == 'finalized'
    assert not h.peer.plans, 'a cancelled plan is never published'


def _wall_marker(mid):
    return MarkerArray(markers=[cube('walls', mid, (2.5, 5.5, 3.0), (9.0, 1.0, 6.0))])


@pytest.mark.parametrize('topic,conversion,message', [
    ('map', 'grid_to_world', wall_grid),
    ('obstacle_markers', 'markers_to_world', lambda: _wall_marker(1))])
def test_a_world_still_converting_at_cleanup_is_refused_not_set_after_it(
        harness, monkeypatch, topic, conversion, message):
    h = harness({**SMALL, 'lifecycle': True})          # autostart: active
    life = Lifecycle(h.peer)
    h.peer.wait_for(lambda: h.node.scheduler.prepared is not None, 60, 'the world_file world')
    converting, release = hold(monkeypatch, conv, conversion)   # still under way
    publisher = {'map': h.peer.map_pub, 'obstacle_markers': h.peer.markers_pub}[topic]
    publisher.publish(message())
    assert converting.wait(30), 'the message did not reach the conversion'
    assert life.change(Transition.TRANSITION_DEACTIVATE)
    assert life.change(Transition.TRANSITION_CLEANUP)
    release.set()
    s = h.peer.wait_for(lambda: h.peer.status(': input', topic=topic), 30, 'the refusal')
    assert s['error_code'] == 'NOT_ACTIVE' and 'unconfigured' in s['_message'], s
    assert h.node.scheduler.world is None, 'a world was set after cleanup'
    if topic != 'obstacle_markers':
        return
    # Nor did the refused message's marker set survive cleanup: a new marker after the
    # next configure is the only box.
    monkeypatch.undo()
    assert life.change(Transition.TRANSITION_CONFIGURE)
    assert life.change(Transition.TRANSITION_ACTIVATE)
    h.peer.markers_pub.publish(_wall_marker(2))
    state = h.peer.wait_for(
        lambda: (w := h.node.scheduler.world) is not None and w.source == topic and w, 30,
        'the new marker world')
    assert len(state.world.boxes) == 1, 'a marker of before cleanup is back'


def test_a_marker_set_converted_across_cleanup_and_reactivation_is_dropped(
        harness, monkeypatch):
    """A conversion begun before cleanup and ended after configure+activate sets nothing."""
    h = harness({**SMALL, 'lifecycle': True})
    life = Lifecycle(h.peer)
    h.peer.wait_for(lambda: h.node.scheduler.prepared is not None, 60, 'the world_file world')
    converting, release = hold(monkeypatch, conv, 'markers_to_world')
    h.peer.markers_pub.publish(_wall_marker(1))        # before cleanup
    assert converting.wait(30), 'the message did not reach the conversion'
    for transition in (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP,
                       Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
        assert life.change(transition)
    release.set()
    monkeypatch.undo()
    h.peer.markers_pub.publish(_wall_marker(2))        # the new session's only marker
    state = h.peer.wait_for(
        lambda: (w := h.node.scheduler.world) is not None
        and w.source == 'obstacle_markers' and w, 30, 'the new marker world')
    assert len(state.world.boxes) == 1, 'a marker of before cleanup is back'


def test_a_world_prepared_across_cleanup_is_forgotten(harness, monkeypatch):
    """A world whose planner is still being built at cleanup is neither planned on nor drawn."""
    h = harness({**SMALL, 'lifecycle': True})
    life = Lifecycle(h.peer)
    h.peer.wait_for(lambda: h.node.scheduler.prepared is not None, 60, 'the world_file world')
    real = worker.Planner
    building, release, built = threading.Event(), threading.Event(), threading.Event()

    def held(world):                     # a large map's move graph, still being built
        building.set()
        assert release.wait(30)
        try:
            return real(world)
        finally:
            built.set()
    monkeypatch.setattr(worker, 'Planner', held)
    h.peer.map_pub.publish(wall_grid())
    assert building.wait(30), 'the map was not prepared'
    assert life.change(Transition.TRANSITION_DEACTIVATE)
    assert life.change(Transition.TRANSITION_CLEANUP)
    seen = len(h.peer.markers)
    release.set()
    assert built.wait(30)
    time.sleep(0.5)                      # the thread ends the preparation, idles (draws)
    assert h.node.scheduler.prepared is None, 'the dropped map is prepared again'
    drawn = [sorted({m.ns for m in a.markers}) for a in h.peer.markers[seen:]]
    assert not any(drawn), f'the dropped map was drawn: {drawn}'
