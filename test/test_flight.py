"""The flight loop over DDS: active goal, vehicle position, cancel, monitoring, anytime."""

from diagnostic_msgs.msg import DiagnosticStatus
from messages import cube, pose
from nav_msgs.msg import Odometry
import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros import conversions as conv
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.polyline import path_length
from pfaco_ros.core.world import load_world_file
from planner_harness import SMALL
from rclpy.parameter import Parameter
from visualization_msgs.msg import MarkerArray

FAST = {**SMALL, 'smooth': False}
START, GOAL = [1.0, -4.0, 1.0], [5.0, 17.0, 3.0]


def _world(h):
    return load_world_file(h.node.config.world_file)


def _markers(world, extra=()):
    """Return the world's boxes (and ``extra`` ones) as obstacle_markers."""
    boxes = [tuple(b) for b in world.boxes] + list(extra)
    return MarkerArray(markers=[cube('flight', k, (lo + hi) / 2, hi - lo)
                                for k, (lo, hi) in enumerate(np.asarray(boxes, float))])


def _flight(h, event, **match):
    return h.peer.status(': flight', event=event, **match)


def _fly(h, goal=GOAL, start=START):
    """Publish a start and a goal; return the goal's active status and its first plan."""
    h.peer.start_pub.publish(pose(start))
    h.peer.wait_for(lambda: h.node.scheduler.start is not None, 10, 'the start pose')
    n = len(h.peer.plans)
    h.peer.goal_pub.publish(pose(goal))
    active = h.peer.wait_for(lambda: _flight(h, 'active'), 10, 'the goal to be active')
    plan = h.peer.wait_for(lambda: len(h.peer.plans) > n and h.peer.plans[-1], 60, 'a plan')
    return active, conv.path_to_points(plan)


def test_goal_is_active_until_the_vehicle_reaches_it(harness):
    h = harness(FAST)
    active, pts = _fly(h)
    goal = active['flight_goal']
    assert_allclose(pts[-1], GOAL)
    h.peer.start_pub.publish(pose([4.0, 15.5, 3.0]))       # on the way: still active
    h.peer.start_pub.publish(pose([5.0, 17.0, 3.1]))       # within half a cell
    s = h.peer.wait_for(lambda: _flight(h, 'reached', flight_goal=goal), 10, 'reached')
    assert s['_level'] == DiagnosticStatus.OK
    assert h.node.scheduler.active is None
    assert len([x for x in h.peer.statuses if x.get('event') == 'reached']) == 1


def test_odometry_moves_the_vehicle_and_reaches_the_goal(harness):
    h = harness(FAST)
    active, _ = _fly(h)
    odom = Odometry()
    odom.header.frame_id = 'map'
    odom.pose.pose = pose(GOAL).pose
    h.peer.odom_pub.publish(odom)
    h.peer.wait_for(lambda: _flight(h, 'reached', flight_goal=active['flight_goal']), 10,
                    'reached by odometry')
    odom.header.frame_id = 'odom'
    h.peer.odom_pub.publish(odom)
    s = h.peer.wait_for(lambda: h.peer.status(': input', topic='odom'), 10, 'a refusal')
    assert s['error_code'] == 'TF_ERROR'


def test_cancel_clears_the_active_goal(harness):
    h = harness(FAST)
    active, _ = _fly(h)
    answer = h.peer.cancel()
    assert answer.success and str(active['flight_goal']) in answer.message
    h.peer.wait_for(lambda: _flight(h, 'cleared', flight_goal=active['flight_goal']), 10,
                    'cleared')
    answer = h.peer.cancel()
    assert not answer.success and answer.message == 'no active goal'


def test_a_blocked_plan_is_replanned_from_the_vehicle_and_an_unchanged_map_changes_nothing(
        harness):
    h = harness(FAST)
    world = _world(h)
    _, pts = _fly(h)
    # The same boxes again, five times: new world versions, the plan stays.
    n_plans = len(h.peer.plans)

    def worlds():
        return len([s for s in h.peer.statuses if s['_name'].endswith(': world')
                    and s['source'] == 'obstacle_markers'])

    for k in range(5):
        h.peer.markers_pub.publish(_markers(world))
        h.peer.wait_for(lambda: worlds() == k + 1, 30, f'world {k + 1}')
    # A box far off the route: the plan stays too.
    h.peer.markers_pub.publish(_markers(world, [([9.0, 19.0, 5.0], [9.5, 19.5, 5.5])]))
    h.peer.wait_for(lambda: worlds() == 6, 30, 'world 6')
    assert len(h.peer.plans) == n_plans and not _flight(h, 'blocked')
    # The vehicle has flown to the second waypoint; a box drops on the rest of the plan.
    vehicle = pts[1]
    h.peer.start_pub.publish(pose(vehicle))
    k = len(pts) // 2
    centre = (pts[k] + pts[k + 1]) / 2 if k + 1 < len(pts) else pts[k]
    block = (centre - 0.4, centre + 0.4)
    h.peer.markers_pub.publish(_markers(world, [block]))
    s = h.peer.wait_for(lambda: _flight(h, 'blocked'), 10, 'the blocked plan')
    assert s['_level'] == DiagnosticStatus.WARN
    replan = h.peer.wait_for(lambda: h.peer.status(': plan', source='replan'), 60, 'replan')
    assert replan['error_code'] == 'NONE' and replan['flight'] == 'switched', replan
    new = conv.path_to_points(h.peer.wait_for(
        lambda: len(h.peer.plans) > n_plans and h.peer.plans[-1], 10, 'the new plan'))
    assert_allclose(new[0], vehicle)
    assert_allclose(new[-1], GOAL)
    blocked_world = load_world_file(h.node.config.world_file).__class__.from_boxes(
        bounds_min=world.origin, bounds_max=world.upper, resolution=world.resolution,
        robot_radius=h.node.config.robot_radius,
        boxes=[tuple(b) for b in world.boxes] + [block])
    checker = Planner(blocked_world).checker
    assert not checker.path_free(pts[1:]), 'the box must block the old plan'
    assert checker.path_free(new)


def test_periodic_replans_switch_only_to_a_shorter_plan(harness):
    h = harness({**FAST, 'replan_period': 0.2, 'switch_threshold': 0.05})
    _fly(h)
    first = h.peer.wait_for(lambda: h.peer.status(': plan', source='topic'), 10, 'the plan')

    def replans():
        return [s for s in h.peer.statuses
                if s.get('source') == 'replan' and s['_name'].endswith(': plan')]

    h.peer.wait_for(lambda: len(replans()) >= 3, 30, 'three periodic replans')
    h.node.set_parameters([Parameter('replan_period', value=0.0)])
    h.peer.call(START, [8.0, 18.0, 2.0])      # answered after any replan still running
    done = replans()
    # The vehicle stays at the start, so the rest of the active plan is all of it.
    current = float(first['length_m'])
    for s in done:
        assert s['warm_start'] == 'true', 'a replan on the same grid starts warm'
        length = float(s['length_m'])
        if s['flight'] == 'switched':
            assert length < 0.95 * current, (length, current)
            current = length
        else:
            assert s['flight'] == 'kept' and length >= 0.95 * current, (length, current)
    switched = [s for s in done if s['flight'] == 'switched']
    h.peer.wait_for(lambda: len(h.peer.plans) >= 2 + len(switched), 10, 'switched plans')
    assert len(h.peer.plans) == 2 + len(switched), 'a kept replan is never published'


def test_anytime_publishes_the_first_path_before_the_final_plan(harness):
    h = harness({'colony.ants': 10, 'colony.iterations': 200, 'colony.patience': 0,
                 'smooth': False,
                 'anytime': True, 'anytime_period': 0.0})
    _fly(h)
    final = h.peer.wait_for(lambda: h.peer.status(': plan', source='topic'), 60, 'the plan')
    first = h.peer.status(': anytime', anytime='first', plan_id=final['plan_id'])
    assert first is not None and final['anytime'] == 'final'
    order = [s['_name'] for s in h.peer.statuses if s.get('plan_id') == final['plan_id']]
    assert order.index(first['_name']) < order.index(final['_name'])
    world = _world(h)
    checker = Planner(world).checker
    for plan in h.peer.plans:
        pts = conv.path_to_points(plan)
        assert checker.path_free(pts) and np.allclose(pts[-1], GOAL)


def test_tracked_service_goals_become_active(harness):
    h = harness({**FAST, 'track_service_goals': True})
    path_msg, stamp = h.peer.call(START, GOAL)
    assert path_msg.poses
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'the status')
    assert s['flight'] == 'switched' and int(s['flight_goal']) >= 1
    assert h.node.scheduler.active is not None
    h.node.set_parameters([Parameter('track_service_goals', value=False)])
    path_msg, stamp = h.peer.call(START, [8.0, 18.0, 2.0])
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'untracked')
    assert 'flight' not in s and 'flight_goal' not in s


def test_a_plan_still_running_is_checked_against_a_new_world_at_once(harness):
    # The goal's plan never ends by itself (no budget); its first path is flown.
    h = harness({'colony.ants': 10, 'colony.iterations': 1_000_000, 'colony.patience': 0,
                 'max_planning_time': 0.0,
                 'smooth': False, 'anytime': True, 'anytime_period': 0.0})
    world = _world(h)
    _, pts = _fly(h)
    first = h.peer.wait_for(lambda: h.peer.status(': anytime', anytime='first'), 10, 'first')
    k = len(pts) // 2
    block = ((pts[k] + pts[k + 1]) / 2 - 0.4, (pts[k] + pts[k + 1]) / 2 + 0.4)
    blocked_world = world.__class__.from_boxes(
        bounds_min=world.origin, bounds_max=world.upper, resolution=world.resolution,
        robot_radius=h.node.config.robot_radius,
        boxes=[tuple(b) for b in world.boxes] + [block])
    checker = Planner(blocked_world).checker
    assert not checker.path_free(pts)
    n = len(h.peer.plans)
    h.peer.markers_pub.publish(_markers(world, [block]))
    h.peer.wait_for(lambda: _flight(h, 'blocked'), 10, 'the check during the run')
    s = h.peer.wait_for(lambda: h.peer.status(': plan', plan_id=first['plan_id']), 10,
                        'the running plan to be preempted')
    assert s['error_code'] == 'CANCELLED'
    replan = h.peer.wait_for(lambda: next((x for x in h.peer.statuses
                                           if x['_name'].endswith(': anytime')
                                           and x.get('source') == 'replan'), None), 30, 'replan')
    # The preempted run's best path, repaired, is the replan's earliest path.
    assert replan['anytime'] == 'repaired', replan
    new = h.peer.wait_for(lambda: [p for p in h.peer.plans[n:]
                                   if checker.path_free(conv.path_to_points(p))], 10,
                          'a plan free in the new world')
    assert_allclose(conv.path_to_points(new[0])[-1], GOAL)
    h.node.stop()


def test_a_blocked_plan_is_replaced_first_by_its_repair_and_markers_follow(harness):
    h = harness({**FAST, 'anytime': True, 'anytime_period': 0.0})
    world = _world(h)
    _fly(h)
    done = h.peer.wait_for(lambda: h.peer.status(': plan', source='topic'), 60, 'the plan')
    assert done['error_code'] == 'NONE'

    def final_plan():             # its message may come after its status
        pts = conv.path_to_points(h.peer.plans[-1]) if h.peer.plans else None
        return [pts] if pts is not None and abs(
            path_length(pts) - float(done['length_m'])) < 1e-3 else None
    pts = h.peer.wait_for(final_plan, 10, 'the final plan')[0]
    h.peer.start_pub.publish(pose(pts[1]))
    # Two topics, no order between them: the world must not overtake the position.
    h.peer.wait_for(lambda: np.allclose(h.node.scheduler.position, pts[1]), 10, 'the vehicle')
    k = len(pts) // 2
    centre = (pts[k] + pts[k + 1]) / 2 if k + 1 < len(pts) else pts[k]
    block = (centre - 0.4, centre + 0.4)
    blocked_world = world.__class__.from_boxes(
        bounds_min=world.origin, bounds_max=world.upper, resolution=world.resolution,
        robot_radius=h.node.config.robot_radius,
        boxes=[tuple(b) for b in world.boxes] + [block])
    checker = Planner(blocked_world).checker
    assert not checker.path_free(pts[1:]), 'the box must block the old plan'
    n, m = len(h.peer.plans), len(h.peer.statuses)
    h.peer.markers_pub.publish(_markers(world, [block]))
    final = h.peer.wait_for(lambda: h.peer.status(': plan', source='replan'), 60, 'replan')
    assert final['error_code'] == 'NONE' and final['warm_start'] == 'true', final
    early = [s for s in h.peer.statuses[m:] if s['_name'].endswith(': anytime')
             and s.get('plan_id') == final['plan_id']]
    assert early and early[0]['anytime'] == 'repaired', early
    assert all(s['anytime'] != 'repaired' for s in early[1:])
    new = h.peer.wait_for(lambda: len(h.peer.plans) > n and h.peer.plans[n], 10, 'a plan')
    first = conv.path_to_points(new)
    assert checker.path_free(first), 'the repaired plan is free in the new world'
    assert_allclose(first[0], pts[1])
    assert_allclose(first[-1], GOAL)
    # The world's markers (deferred while the replan ran) carry the dropped box too.
    h.peer.wait_for(lambda: h.peer.markers and len(
        [mk for mk in h.peer.markers[-1].markers if mk.ns == 'obstacles']
    ) == len(world.boxes) + 1, 10, 'the new world markers')
