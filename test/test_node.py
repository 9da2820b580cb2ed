"""The planner node over DDS: topics, service, preemption, world updates, parameters, stop."""

import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus
from messages import cloud, cube, pose, wall_grid, wall_points
import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros import conversions as conv
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.world import load_world_file
from pfaco_ros.resources import default_params_path
from pfaco_ros.worker import MARKERS_MAX_DELAY
from planner_harness import SMALL
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray
import yaml

LONG = {'colony.ants': 10, 'colony.iterations': 1_000_000, 'colony.patience': 0,
        'max_planning_time': 0.0}


def _world(h):
    return load_world_file(h.node.config.world_file)


def _pose(h, x, y, z=0.0, frame='map'):
    return pose((x, y, z), frame=frame, stamp=h.peer.node.get_clock().now().to_msg())


def _samples(h, plan_id):
    return [s for pid, s in h.peer.samples if pid == plan_id]


def _plan_statuses(h):
    return [s for s in h.peer.statuses if s['_name'].endswith(': plan')]


def _ends_at(msg, point):
    pts = conv.path_to_points(msg)
    return len(pts) > 0 and np.allclose(pts[-1][:len(point)], point)


# ---------------------------------------------------------------------- service
def test_service_plan_topics_and_diagnostics(harness):
    h = harness()
    world = _world(h)
    path_msg, stamp = h.peer.call(world.start, world.goal)
    pts = conv.path_to_points(path_msg)
    assert path_msg.header.frame_id == 'map' and len(pts) >= 2
    assert_allclose(pts[0], world.start)
    assert_allclose(pts[-1], world.goal)
    assert Planner(world).checker.path_free(pts)
    last = path_msg.poses[-1].pose.orientation
    assert (last.x, last.y, last.z, last.w) == (0.0, 0.0, 0.0, 1.0)
    status = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10,
                             'the plan status')
    assert status['_level'] == DiagnosticStatus.OK and status['error_code'] == 'NONE'
    assert status['iterations'] == '10' and int(status['convergence_iteration']) >= 1
    assert float(status['length_m']) == pytest.approx(np.sum(np.linalg.norm(
        np.diff(pts, axis=0), axis=1)), rel=1e-3)
    plan_id = int(status['plan_id'])
    samples = h.peer.wait_for(lambda: len(_samples(h, plan_id)) == 10 and _samples(h, plan_id),
                              10, 'ten convergence samples')
    best = [s.best_length for s in sorted(samples, key=lambda s: s.iteration)]
    assert all(b2 <= b1 for b1, b2 in zip(best, best[1:]))
    plan = h.peer.wait_for(lambda: h.peer.plans and h.peer.plans[-1], 10, 'the plan topic')
    assert_allclose(conv.path_to_points(plan), pts)
    # The plan on ~/plan_markers, the world on ~/markers: each latched array is its
    # whole picture, and a plan does not re-send the world.
    arrays = h.peer.wait_for(lambda: h.peer.plan_markers, 10, 'plan markers')
    assert {m.ns for m in arrays[-1].markers[1:]} == {'plan'}
    assert arrays[-1].markers[0].action == Marker.DELETEALL
    worlds = h.peer.wait_for(lambda: h.peer.markers, 10, 'world markers')
    namespaces = [m.ns for m in worlds[-1].markers]
    assert namespaces.count('obstacles') == len(world.boxes) and 'bounds' in namespaces
    assert 'plan' not in namespaces and all('plan' not in [m.ns for m in a.markers]
                                            for a in h.peer.markers)


def test_convergence_samples_only_for_a_subscriber(harness, monkeypatch):
    # Nobody listening: no sample is built (a fast colony runs thousands of iterations a
    # second, in the planner thread); a subscriber that comes back gets them again.
    h = harness()
    world = _world(h)
    built = []
    make = conv.convergence_msg
    monkeypatch.setattr(conv, 'convergence_msg', lambda *a: built.append(a) or make(*a))
    h.peer.node.destroy_subscription(h.peer.convergence_sub)
    pub = next(p for p in h.node.publishers if p.topic_name.endswith('/convergence'))
    h.peer.wait_for(lambda: pub.get_subscription_count() == 0, 10, 'the subscription gone')
    h.peer.call(world.start, world.goal)
    status = h.peer.wait_for(lambda: h.peer.status(': plan'), 10, 'the plan status')
    assert status['iterations'] == '10' and built == []
    h.peer.convergence_sub = h.peer.node.create_subscription(
        Float64MultiArray, 'planner_node/convergence', h.peer._on_sample, 1000)
    h.peer.wait_for(lambda: pub.get_subscription_count() == 1, 10, 'the subscription back')
    h.peer.call(world.start, world.goal)
    plans = h.peer.wait_for(lambda: _plan_statuses(h)[1:] and _plan_statuses(h), 10,
                            'the second plan status')
    plan_id = int(plans[1]['plan_id'])
    h.peer.wait_for(lambda: len(_samples(h, plan_id)) == 10, 10, 'ten convergence samples')
    assert len(built) == 10


def test_service_failures_keep_the_node_serving(harness):
    h = harness()
    world = _world(h)
    start = world.start

    def failed(goal, code, **kw):
        path_msg, stamp = h.peer.call(start if 'start' not in kw else kw.pop('start'),
                                      goal, **kw)
        assert not path_msg.poses
        s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, code)
        assert s['_level'] == DiagnosticStatus.ERROR and s['error_code'] == code, s
        return s

    failed([3.0, 1.0, 1.0], 'GOAL_OCCUPIED')
    failed([30.0, 1.0, 1.0], 'GOAL_OUTSIDE_MAP')
    failed(world.goal, 'START_OUTSIDE_MAP', start=[-9.0, 0.0, 1.0])
    failed([math.nan, 1.0, 1.0], 'INVALID_POSE')
    s = failed(world.goal, 'TF_ERROR', frame='odom')
    assert "'odom'" in s['_message'] and "'map'" in s['_message']
    path_msg, stamp = h.peer.call(start, [3.0, 1.0, 1.0], tolerance=2.0)
    pts = conv.path_to_points(path_msg)
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'moved goal')
    assert s['_level'] == DiagnosticStatus.WARN and 0.0 < float(s['goal_moved_m']) <= 2.0
    assert np.linalg.norm(pts[-1] - [3.0, 1.0, 1.0]) <= 2.0
    assert Planner(world).checker.path_free(pts)
    path_msg, _ = h.peer.call(start, start)
    assert len(path_msg.poses) >= 1 and _ends_at(path_msg, start), 'start == goal is a plan'
    path_msg, _ = h.peer.call(start, world.goal)
    assert _ends_at(path_msg, world.goal)


def test_concurrent_calls_each_get_their_own_answer(harness):
    h = harness()
    world = _world(h)
    h.peer.call(world.start, world.goal)
    goals = [[8.0, 18.0, 2.0], [0.0, 18.0, 1.0], [9.0, -5.0, 1.0], [5.0, 17.0, 3.0],
             [1.0, 4.0, 5.0]]
    futures = [h.peer.call_async(world.start, g) for g in goals]
    for k in range(3):
        h.peer.goal_pub.publish(_pose(h, 8.0, 18.0 - k, 2.0))
    for goal, future in zip(goals, futures):
        path_msg, _ = h.peer.result(future, 60)
        assert _ends_at(path_msg, goal), goal
        assert Planner(world).checker.path_free(conv.path_to_points(path_msg))
    h.peer.wait_for(lambda: any(_ends_at(p, [8.0, 16.0, 2.0]) for p in h.peer.plans), 60,
                    'the newest topic goal')


def test_service_is_not_blocking_topics(harness):
    h = harness({**LONG, 'max_planning_time': 6.0})       # the call ends by its budget
    world = _world(h)
    future = h.peer.call_async(world.start, world.goal)
    h.peer.wait_for(lambda: h.peer.samples, 60, 'the long plan to run')
    # While the call waits for its plan, topic callbacks keep being served.
    h.peer.start_pub.publish(_pose(h, 1.0, -4.0, 1.0))
    h.peer.goal_pub.publish(_pose(h, math.nan, 0.0, 0.0))
    h.peer.wait_for(lambda: h.peer.status(': input', topic='goal_pose'), 10, 'a refusal')
    h.peer.wait_for(lambda: h.node.scheduler.start is not None, 10, 'the start pose')
    assert not future.done()
    h.node.set_parameters([Parameter('colony.iterations', value=10)])
    h.peer.goal_pub.publish(_pose(h, 8.0, 18.0, 2.0))
    h.peer.map_pub.publish(wall_grid())
    path_msg, _ = h.peer.result(future, 60)
    assert path_msg.poses
    h.peer.wait_for(lambda: any(_ends_at(p, [8.0, 18.0]) for p in h.peer.plans), 60,
                    'the topic goal to be planned after the call')


def _a_call_planning(h):
    """Send a call of the world's start and goal; return it once it is being planned."""
    world = _world(h)
    assert h.peer.client.wait_for_service(timeout_sec=10.0)
    stamp = h.peer.node.get_clock().now().to_msg()
    request = conv.plan_request(world.start, world.goal, frame_id='map', stamp=stamp)
    first = h.peer.client.call_async(request)
    h.peer.wait_for(lambda: h.node.scheduler.running is not None, 60, 'the plan to run')
    return world, stamp, request, first


def test_a_copy_of_a_request_still_being_planned_joins_its_plan(harness):
    """A client sends its request again while it is planned (a re-send): one plan, two answers."""
    h = harness({**LONG, 'max_planning_time': 2.5, 'planner_threads': 1})
    world, stamp, request, first = _a_call_planning(h)
    copy = h.peer.client.call_async(request)            # the same client, the same bytes
    first.goal_stamp = copy.goal_stamp = conv.format_stamp(stamp)
    answers = [h.peer.result(future, 60)[0] for future in (first, copy)]
    assert answers[0].poses and answers[0].poses == answers[1].poses
    # A later call (planned after any copy on the one thread) flushes the statuses.
    inside = np.mean(world.boxes[0], axis=0)
    _, later = h.peer.call(world.start, inside)
    h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=later), 30, 'the later call')
    plans = [s for s in _plan_statuses(h) if s['goal_stamp'] == first.goal_stamp]
    assert len(plans) == 1, f'the copy was planned again: {len(plans)} plans'


def test_a_copy_sent_after_a_parameter_change_is_planned_with_the_new_parameters(harness):
    """A byte-identical call sent after ``planner`` changed does not join the old plan."""
    h = harness({**LONG, 'max_planning_time': 2.5, 'planner_threads': 1})
    _, stamp, request, first = _a_call_planning(h)
    h.node.set_parameters([Parameter('planner', value='astar')])
    second = h.peer.client.call_async(request)          # the same bytes: an A* plan now
    first.goal_stamp = second.goal_stamp = conv.format_stamp(stamp)
    answers = [h.peer.result(future, 60)[0] for future in (first, second)]
    assert answers[0].poses and answers[1].poses
    h.peer.wait_for(lambda: len([s for s in _plan_statuses(h)
                                 if s['goal_stamp'] == first.goal_stamp]) >= 2, 10,
                    'a plan status for each call')
    planners = sorted(s['planner'] for s in _plan_statuses(h)
                      if s['goal_stamp'] == first.goal_stamp)
    assert planners == ['astar', 'pfaco'], f'planned with {planners}'


# ------------------------------------------------------------------------ topics
def test_goal_topic_plans_from_start_pose(harness):
    h = harness()
    world = _world(h)
    h.peer.goal_pub.publish(_pose(h, *world.goal))
    plan = h.peer.wait_for(lambda: [p for p in h.peer.plans if _ends_at(p, world.goal)], 60,
                           'a plan from the default start')[-1]
    assert_allclose(conv.path_to_points(plan)[0], world.start)
    h.peer.start_pub.publish(_pose(h, 8.0, -4.0, 2.0))
    h.peer.wait_for(lambda: h.node.scheduler.start is not None, 10, 'the start pose')
    h.peer.goal_pub.publish(_pose(h, 8.0, 18.0, 2.0))
    plan = h.peer.wait_for(lambda: [p for p in h.peer.plans if _ends_at(p, [8, 18, 2])], 60,
                           'a plan from the start pose')[-1]
    pts = conv.path_to_points(plan)
    assert_allclose(pts[0], [8.0, -4.0, 2.0])
    assert Planner(world).checker.path_free(pts)


def test_new_goal_preempts_the_running_plan(harness):
    h = harness(LONG)
    world = _world(h)
    goal_a, goal_b = world.goal, np.array([8.0, 18.0, 2.0])
    h.peer.goal_pub.publish(_pose(h, *goal_a))
    first = h.peer.wait_for(lambda: h.peer.samples, 60, 'plan A to run')[0][0]
    h.node.set_parameters([Parameter('colony.iterations', value=10)])
    h.peer.goal_pub.publish(_pose(h, *goal_b))
    h.peer.wait_for(lambda: any(_ends_at(p, goal_b) for p in h.peer.plans), 60, 'plan B')
    s = h.peer.wait_for(lambda: h.peer.status(': plan', plan_id=str(first)), 10, 'A status')
    assert s['error_code'] == 'CANCELLED' and 'preempted' in s['_message']
    assert s['_level'] == DiagnosticStatus.WARN
    assert not any(_ends_at(p, goal_a) for p in h.peer.plans), 'A must never be published'


def test_goal_storm_plans_only_the_newest(harness):
    h = harness(LONG)
    world = _world(h)
    h.peer.goal_pub.publish(_pose(h, *world.goal))
    h.peer.wait_for(lambda: h.peer.samples, 60, 'a running plan')
    goals = [np.array([8.0, 18.0 - 0.1 * k, 2.0]) for k in range(100)]
    for k, goal in enumerate(goals):
        if k == 90:
            h.node.set_parameters([Parameter('colony.iterations', value=10)])
        h.peer.goal_pub.publish(_pose(h, *goal))
        time.sleep(0.01)  # 100 Hz
    h.peer.wait_for(lambda: any(_ends_at(p, goals[-1]) for p in h.peer.plans), 60,
                    'the newest goal')
    # No pile-up: the planner threads and at most one colony watchdog beside each.
    planner_threads = [t.name for t in threading.enumerate() if t.name.startswith('pfaco')]
    assert len(planner_threads) <= 2 * h.node.config.planner_threads, planner_threads
    for plan in h.peer.plans:
        pts = conv.path_to_points(plan)
        assert any(np.allclose(pts[-1], g) for g in goals), 'a plan answers one of the goals'
        assert Planner(world).checker.path_free(pts)


def test_a_call_whose_path_a_new_map_blocks_is_planned_again_on_it(harness):
    # Seconds of colony, no time limit: the map arrives while the call's run goes on.
    h = harness({**LONG, 'colony.iterations': 1000})
    world = _world(h)
    future = h.peer.call_async(world.start, world.goal)
    h.peer.wait_for(lambda: h.peer.samples, 60, 'the plan to run on the world file')
    h.node.set_parameters([Parameter('colony.iterations', value=10)])   # for the rerun
    grid = wall_grid()
    h.peer.map_pub.publish(grid)
    h.peer.wait_for(lambda: h.peer.status(': world', source='map'), 10, 'the map')
    assert not future.done(), 'the run is not cancelled by the map'
    path_msg, stamp = h.peer.result(future, 60)
    pts = conv.path_to_points(path_msg)
    assert len(pts) >= 2 and np.all(pts[:, 2] == 0.0)
    assert_allclose(pts[0, :2], world.start[:2])
    assert_allclose(pts[-1, :2], world.goal[:2])
    grid_world = conv.grid_to_world(grid, robot_radius=h.node.config.robot_radius)
    assert Planner(grid_world).checker.path_free(pts[:, :2])
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'the status')
    assert s['world'].startswith('map') and s['_level'] == DiagnosticStatus.OK
    assert s['world_reruns'] == '1' and s['iterations'] == '10', 'blocked (3D on 2D): rerun'


def test_obstacle_cloud_becomes_the_world(harness):
    h = harness()
    world = _world(h)
    walls = cloud(wall_points())
    h.peer.cloud_pub.publish(walls)
    h.peer.wait_for(lambda: h.peer.status(': world', source='obstacles'), 30, 'cloud world')
    cfg = h.node.config
    cloud_world, _ = conv.cloud_to_world(walls, bounds_min=cfg.bounds_min,
                                         bounds_max=cfg.bounds_max, resolution=cfg.resolution,
                                         robot_radius=cfg.robot_radius)
    path_msg, _ = h.peer.call(world.start, world.goal)
    pts = conv.path_to_points(path_msg)
    assert _ends_at(path_msg, world.goal)
    checker = Planner(cloud_world).checker
    assert checker.path_free(pts)
    assert not checker.segment_free(world.start, world.goal), 'the wall must be in the way'
    # A malformed cloud is refused; the cloud world stays.
    bad = cloud(wall_points())
    bad.row_step += 1
    h.peer.cloud_pub.publish(bad)
    s = h.peer.wait_for(lambda: h.peer.status(': input', topic='obstacles'), 10, 'refusal')
    assert s['error_code'] == 'INVALID_WORLD'
    path_msg, stamp = h.peer.call(world.start, world.goal)
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'status')
    assert s['world'].startswith('obstacles')


def test_obstacle_markers_become_the_world(harness):
    h = harness()
    world = _world(h)
    walls = MarkerArray(markers=[cube('walls', 0, (2.5, 5.5, 3.0), (9.0, 1.0, 6.0)),
                                 cube('walls', 1, (5.0, 12.0, 3.0), (4.0, 1.0, 6.0))])
    h.peer.markers_pub.publish(walls)
    h.peer.wait_for(lambda: h.peer.status(': world', source='obstacle_markers'), 30, 'boxes')
    cfg = h.node.config
    obstacles, _ = conv.MarkerObstacles().apply(walls)
    box_world = conv.markers_to_world(obstacles, bounds_min=cfg.bounds_min,
                                      bounds_max=cfg.bounds_max, resolution=cfg.resolution,
                                      robot_radius=cfg.robot_radius)
    path_msg, _ = h.peer.call(world.start, world.goal)
    assert Planner(box_world).checker.path_free(conv.path_to_points(path_msg))
    n_worlds = len([s for s in h.peer.statuses if s['_name'].endswith(': world')])
    h.peer.markers_pub.publish(MarkerArray(markers=[Marker(action=Marker.DELETEALL)]))
    h.peer.wait_for(lambda: len([s for s in h.peer.statuses
                                 if s['_name'].endswith(': world')]) > n_worlds, 30, 'clear')
    path_msg, _ = h.peer.call(world.start, world.goal)
    assert len(path_msg.poses) == 2, 'an empty world gives the straight line'


def test_world_markers_come_while_goals_keep_the_flight_loop_busy(harness):
    """Back-to-back flight jobs defer the new world's markers at most MARKERS_MAX_DELAY."""
    h = harness({**LONG, 'planner_threads': 1})       # its one thread always planning
    h.peer.wait_for(lambda: h.peer.markers, 30, "the world_file world's markers")
    h.peer.start_pub.publish(_pose(h, 1.0, -4.0, 1.0))
    h.peer.wait_for(lambda: h.node.scheduler.start is not None, 10, 'the start')
    goals = [(8.0, 18.0, 2.0), (0.0, 18.0, 1.0)]        # free in both worlds
    h.peer.goal_pub.publish(_pose(h, *goals[0]))
    h.peer.wait_for(lambda: h.node.scheduler.running is not None, 60, 'a flight job')
    seen = len(h.peer.markers)
    h.peer.map_pub.publish(wall_grid())
    h.peer.wait_for(lambda: (w := h.node.scheduler.prepared) is not None
                    and w.source == 'map', 30, 'the map prepared')
    end = time.monotonic() + 10 * MARKERS_MAX_DELAY
    k = 0
    while len(h.peer.markers) == seen:      # each goal preempts the one before: never idle
        assert time.monotonic() < end, 'no markers of the new world while goals came'
        k += 1
        h.peer.goal_pub.publish(_pose(h, *goals[k % 2]))
        time.sleep(0.1)
    assert k >= 2, 'the flight loop did not stay busy before the markers came'
    drawn = {m.ns for m in h.peer.markers[-1].markers}
    assert 'obstacles' in drawn


def test_a_marker_set_that_cannot_be_built_leaves_the_planner_thread_serving(
        harness, monkeypatch):
    """A failure building the world's markers on an idle planner thread is logged only."""
    failed = []

    def fail(*args, **kwargs):
        failed.append(True)
        raise MemoryError('world markers of a huge map')
    monkeypatch.setattr(conv, 'world_markers', fail)
    h = harness({'planner_threads': 1})
    h.peer.wait_for(lambda: failed, 60, 'the markers of the world_file world')
    monkeypatch.undo()
    world = _world(h)
    path_msg, _ = h.peer.call(world.start, world.goal)
    assert path_msg.poses, 'the planner thread died of the markers'
    assert h.node.worker_alive


def test_bad_input_is_refused_and_the_node_keeps_serving(harness):
    h = harness(LONG)
    world = _world(h)
    h.peer.goal_pub.publish(_pose(h, *world.goal))
    plan_id = h.peer.wait_for(lambda: h.peer.samples, 60, 'a running plan')[0][0]
    bad_grid = wall_grid()
    bad_grid.info.width = 25
    h.peer.map_pub.publish(bad_grid)
    h.peer.goal_pub.publish(_pose(h, math.nan, 0.0, 1.0))
    h.peer.goal_pub.publish(_pose(h, 1.0, 0.0, 1.0, frame='odom'))
    h.peer.wait_for(lambda: (h.peer.status(': input', topic='map')
                             and h.peer.status(': input', topic='goal_pose',
                                               error_code='INVALID_POSE')
                             and h.peer.status(': input', topic='goal_pose',
                                               error_code='TF_ERROR')), 10, 'refusals')
    assert h.peer.status(': plan', plan_id=str(plan_id)) is None, 'bad input must not preempt'
    h.node.set_parameters([Parameter('colony.iterations', value=10)])
    h.peer.goal_pub.publish(_pose(h, 8.0, 18.0, 2.0))
    plan = h.peer.wait_for(lambda: [p for p in h.peer.plans if _ends_at(p, [8, 18, 2])], 60,
                           'a plan after bad input')[-1]
    assert Planner(world).checker.path_free(conv.path_to_points(plan))


def test_without_a_world_plans_answer_no_map_until_a_map_arrives(harness):
    h = harness({**SMALL, 'world_file': '/nonexistent/world.yaml'})
    path_msg, stamp = h.peer.call([1.0, -4.0, 1.0], [5.0, 17.0, 3.0])
    assert not path_msg.poses
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'NO_MAP')
    assert s['error_code'] == 'NO_MAP'
    h.peer.map_pub.publish(wall_grid())
    h.peer.wait_for(lambda: h.peer.status(': world', source='map'), 30, 'the map world')
    path_msg, _ = h.peer.call([1.0, -4.0, 1.0], [5.0, 17.0, 3.0])
    assert _ends_at(path_msg, [5.0, 17.0, 0.0])


# -------------------------------------------------------------------- parameters
def _flatten(tree, prefix=''):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _flatten(value, f'{prefix}{key}.')
        else:
            yield prefix + key, value


def test_parameters_from_config_yaml(harness):
    path = default_params_path()
    h = harness({}, args=['--ros-args', '--params-file', path])
    with open(path, encoding='utf-8') as f:
        expected = dict(_flatten(yaml.safe_load(f)['/**/planner_node']['ros__parameters']))
    assert expected, 'config/planner.yaml sets no parameter'
    for name, value in expected.items():
        got = h.node.get_parameter(name).value
        if isinstance(value, list):
            assert list(got) == value, name
        else:
            assert got == value, name
    assert h.node.config.settings.ants == expected['colony.ants']


# ---------------------------------------------------------------------- shutdown
def test_stop_while_planning_is_prompt_and_clean(harness, monkeypatch):
    errors = []
    monkeypatch.setattr(threading, 'excepthook', lambda args: errors.append(args))
    h = harness(LONG)
    world = _world(h)
    future = h.peer.call_async(world.start, world.goal)
    h.peer.wait_for(lambda: h.peer.samples, 60, 'the long plan to run')
    t0 = time.monotonic()
    h.node.stop()
    assert time.monotonic() - t0 < 2.0
    assert not h.node.worker_alive
    path_msg, _ = h.peer.result(future, 10)
    assert not path_msg.poses, 'a call cut short by shutdown gets an empty path'
    assert not errors
