"""Faults: bugs met inside callbacks, a vanishing client, worlds replaced during a plan.

Each test injects a fault into a running node (a callback that raises, a client that
disappears before its answer, maps replaced while a plan runs) and checks that the node
reports it, stays up, and answers the next valid request correctly.
"""

import threading

from diagnostic_msgs.msg import DiagnosticStatus
from messages import DEFAULT_MAP, grid, pose, wall_grid
from nav_msgs.srv import GetPlan
import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros import conversions as conv
from pfaco_ros import node as node_module
from pfaco_ros.core import runner
from pfaco_ros.core.errors import PlanningTimeoutError
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.scheduler import WorldSource
from pfaco_ros.core.world import load_world_file
from planner_harness import SMALL
import rclpy
from rclpy.parameter import Parameter
from test_robustness import Session


def _boom(*args, **kwargs):
    raise RuntimeError('injected fault')


# ---------------------------------------------------------------- callback bugs
def test_a_bug_in_any_callback_is_reported_and_the_node_stays_up(harness, monkeypatch):
    h = harness({**SMALL, 'smooth': False})
    t = Session(h)
    t.serving('start-up')
    # Subscriptions: without the guard rclpy re-raises from spin() and the node ends.
    for topic, name, publish in [
            ('map', 'grid_to_world', lambda: h.peer.map_pub.publish(wall_grid())),
            ('goal_pose', 'check_pose', lambda: h.peer.goal_pub.publish(pose(t.goal))),
            ('start_pose', 'check_pose', lambda: h.peer.start_pub.publish(pose(t.start)))]:
        with monkeypatch.context() as m:
            m.setattr(conv, name, _boom)
            mark = t.mark()
            publish()
            s = h.peer.wait_for(lambda: t.after(mark, ': input', topic=topic), 10, topic)
        assert s['error_code'] == 'UNKNOWN' and 'injected fault' in s['_message'], s
        assert h.spinner.alive and h.node.worker_alive
        t.serving(f'a bug in the {topic} callback')
    # The planner thread: the call gets an empty path and an ERROR status.
    with monkeypatch.context() as m:
        m.setattr(runner, 'resolve_goal', _boom)
        pts, s = t.call(t.request(t.start, t.goal))
    assert len(pts) == 0 and s['error_code'] == 'UNKNOWN' and 'injected' in s['_message']
    assert s['_level'] == DiagnosticStatus.ERROR
    t.serving('a bug in the planner thread')
    # The service callback itself: the caller still gets an (empty) answer.
    with monkeypatch.context() as m:
        m.setattr(h.node.scheduler, 'submit_call', _boom)   # called by the callback
        mark = t.mark()
        future = h.peer.client.call_async(t.request(t.start, t.goal))
        future.goal_stamp = ''
        path_msg, _ = h.peer.result(future, 10)
        s = h.peer.wait_for(lambda: t.after(mark, ': input', topic='plan_path'), 10, 'report')
    assert not path_msg.poses and s['error_code'] == 'UNKNOWN'
    t.serving('a bug in the service callback')
    # The parameter callback: a refusal with the reason, never an exception.
    with monkeypatch.context() as m:
        m.setattr(node_module.NodeConfig, 'from_values', _boom_type_error)
        result = h.node.set_parameters([Parameter('colony.ants', value=12)])[0]
    assert not result.successful and 'invalid value' in result.reason
    assert h.node.get_parameter('colony.ants').value == SMALL['colony.ants']
    t.serving('a bug in the parameter callback')


def _boom_type_error(*args, **kwargs):
    raise TypeError('injected fault')


def test_a_client_that_vanishes_before_its_answer_does_not_hurt(harness):
    h = harness({'colony.ants': 10, 'colony.iterations': 1_000_000, 'colony.patience': 0,
                 'max_planning_time': 1.0,
                 'smooth': False})
    t = Session(h)
    gone = rclpy.create_node('vanishing_client', context=h.context)
    client = gone.create_client(GetPlan, '/plan_path')
    h.peer_spinner.executor.add_node(gone)
    assert client.wait_for_service(timeout_sec=10.0)
    pending = client.call_async(t.request(t.start, t.goal))
    h.peer.wait_for(lambda: h.peer.samples, 60, 'the plan to run')
    h.peer_spinner.executor.remove_node(gone)
    gone.destroy_node()
    pending.cancel()
    # The plan ends by its 1 s budget and its answer goes to a client that is gone.
    h.peer.wait_for(lambda: h.peer.status(': plan', source='service'), 30, 'the answer')
    assert h.spinner.alive and h.node.worker_alive
    pts, s = t.call(t.request(t.start, t.goal))
    assert s['_level'] == DiagnosticStatus.WARN and s['stopped_by'] == 'timeout'
    assert Planner(t.world).checker.path_free(pts)


# ------------------------------------------------------------- worlds replaced
def _gap_grid(gap_left: bool, width: int):
    """Return a map with a wall across y in [5, 6), its gap left (x < 0) or right (x > 8)."""
    values = np.zeros((52, width), np.int8)
    if gap_left:
        values[22:24, 4:] = 100
    else:
        values[22:24, :20] = 100
    return grid(values.ravel(), width, 52, **DEFAULT_MAP)


def test_maps_replaced_during_a_plan_never_mix_in_the_answer(harness):
    # Runs end by their 2 s budget, so a run that is not cancelled answers by itself.
    h = harness({'colony.ants': 10, 'colony.iterations': 1_000_000, 'colony.patience': 0,
                 'max_planning_time': 2.0,
                 'smooth': False})
    base = load_world_file(h.node.config.world_file)
    radius = h.node.config.robot_radius
    # Two maps told apart by their size; no path is free in both (the gaps differ).
    maps = {24: _gap_grid(True, 24), 26: _gap_grid(False, 26)}
    checkers = {w: Planner(conv.grid_to_world(m, robot_radius=radius)).checker
                for w, m in maps.items()}

    def planned_on(status):
        version = status['world'].split('version ')[1].rstrip(')')
        world = h.peer.wait_for(lambda: h.peer.status(': world', version=version), 10,
                                'its world')
        return int(world['cells'].split('x')[0])

    def check(pts, status, width):
        assert planned_on(status) == width
        other = 26 if width == 24 else 24
        assert checkers[width].path_free(pts[:, :2]), 'free in the world it names'
        assert not checkers[other].path_free(pts[:, :2]), 'so not planned in the other one'
        plan_id = int(status['plan_id'])
        iterations = sorted(s.iteration for pid, s in h.peer.samples if pid == plan_id)
        # One fresh run: numbered from 1, no number twice (a second run would repeat
        # them). Gaps may occur: at thousands of iterations a second the convergence
        # topic's reliable history (depth 100) can overrun a busy subscriber.
        assert iterations[0] == 1 and len(set(iterations)) == len(iterations), 'one fresh run'

    def run_ids():
        return {pid for pid, _ in h.peer.samples}

    def new_run(seen):
        return h.peer.wait_for(lambda: run_ids() - seen, 30, 'a new run')

    # A service call is not cancelled by new maps: its one run ends by its 2 s budget,
    # which leaves no time to check it on the newest map (nor to plan again), so it is
    # answered on the world it was planned on, and says so.
    def worlds():
        return [x for x in h.peer.statuses if x['_name'].endswith(': world')]

    before = run_ids()
    future = h.peer.call_async(base.start, base.goal)
    new_run(before)
    for width in (24, 26, 24):
        count = len(worlds())
        h.peer.map_pub.publish(maps[width])
        h.peer.wait_for(lambda: len(worlds()) > count, 10, 'the new map')
    path_msg, stamp = h.peer.result(future, 60)
    pts = conv.path_to_points(path_msg)
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'the status')
    assert s['world_reruns'] == '0' and s['stopped_by'] == 'timeout', s
    assert s['world'].startswith('world_file') and 'planned_world' not in s, s
    assert run_ids() - before == {int(s['plan_id'])}, 'one run, never cancelled'
    assert len(pts) >= 2
    assert_allclose(pts[0, :2], base.start[:2])
    assert_allclose(pts[-1, :2], base.goal[:2])
    assert Planner(base).checker.path_free(pts[:, :len(base.shape)]), 'free where reported'
    assert len([x for x in h.peer.statuses if x.get('goal_stamp') == stamp]) == 1
    # The next request is planned on the newest map.
    h.node.set_parameters([Parameter('colony.iterations', value=10),
                           Parameter('max_planning_time', value=10.0)])
    path_msg, stamp = h.peer.call(base.start, base.goal)
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'the status')
    check(conv.path_to_points(path_msg), s, 24)
    # A topic goal: rerun once on a new map; the plan published is free in that map.
    h.node.set_parameters([Parameter('colony.iterations', value=1_000_000),
                           Parameter('colony.patience', value=0),
                           Parameter('max_planning_time', value=2.0)])
    goal = [8.0, 18.0, 0.0]
    h.peer.start_pub.publish(pose(base.start))
    h.peer.wait_for(lambda: h.node.scheduler.start is not None, 10, 'the start pose')
    stamp = h.node.get_clock().now().to_msg()
    seen = run_ids()
    h.peer.goal_pub.publish(pose(goal, stamp=stamp))
    seen |= new_run(seen)
    h.peer.map_pub.publish(maps[26])
    new_run(seen)
    key = conv.format_stamp(stamp)
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=key), 60, 'the plan')
    assert s['world_reruns'] == '1', s
    plan = h.peer.wait_for(lambda: [p for p in h.peer.plans if np.allclose(
        conv.path_to_points(p)[-1, :2], goal[:2])], 10, 'the plan topic')[-1]
    check(conv.path_to_points(plan), s, 26)


def test_a_rerun_out_of_time_answers_with_the_run_before_and_names_its_world(harness):
    """The status of a call answered by the run before a rerun is that run's (review 1).

    The rerun (on the newest world, which blocks the first path) finds no path in what
    is left of the budget: the answer is the first path, so its status must name the
    first run's world and plan id, and the world that blocks it.
    """
    h = harness({**SMALL, 'smooth': False, 'planner_threads': 2})
    base = load_world_file(h.node.config.world_file)
    worker, scheduler = h.node._worker, h.node.scheduler
    h.peer.map_pub.publish(_gap_grid(True, 24))
    h.peer.wait_for(lambda: (p := scheduler.prepared) is not None
                    and p.source is WorldSource.MAP, 10, 'the 24 map')
    real, runs = worker._plan, []

    def plan(job, state, planner, cfg, values, goal_q, budget, used=None):
        runs.append((job.id, state))
        if len(runs) > 1:                   # the rerun: nothing in what is left
            raise PlanningTimeoutError('no ant reached the goal in what was left')
        result = real(job, state, planner, cfg, values, goal_q, budget, used)
        # Meanwhile a map whose wall blocks that path is set and prepared (by the
        # other planner thread).
        h.peer.map_pub.publish(_gap_grid(False, 26))
        h.peer.wait_for(lambda: scheduler.prepared.version > state.version, 10, 'the 26 map')
        return result
    worker._plan = plan
    try:
        path_msg, stamp = h.peer.call(base.start, base.goal)
    finally:
        del worker._plan
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'the status')
    (first_id, first), (rerun_id, newest) = runs
    assert first.world.shape[0] == 24 and newest.world.shape[0] == 26 and rerun_id != first_id
    pts = conv.path_to_points(path_msg)
    assert Planner(first.world).checker.path_free(pts[:, :2]), "the first run's path"
    assert not Planner(newest.world).checker.path_free(pts[:, :2])
    assert s['world'] == first.key and s['plan_id'] == str(first_id), s
    assert s['blocked_in'] == newest.key and s['_level'] == DiagnosticStatus.WARN, s


def test_a_flood_of_maps_starves_no_request_and_mixes_no_world(harness):
    h = harness({**SMALL, 'smooth': False})
    base = load_world_file(h.node.config.world_file)
    radius = h.node.config.robot_radius
    maps = {24: _gap_grid(True, 24), 26: _gap_grid(False, 26)}
    checkers = {w: Planner(conv.grid_to_world(m, robot_radius=radius)).checker
                for w, m in maps.items()}
    stop = threading.Event()

    def flood():
        for k in range(400):                 # at most 400 maps, about 20 a second
            if stop.is_set():
                return
            h.peer.map_pub.publish(maps[24 if k % 2 == 0 else 26])
            stop.wait(0.05)

    flooder = threading.Thread(target=flood)
    flooder.start()
    widths = []
    try:
        for _ in range(12):
            path_msg, stamp = h.peer.call(base.start, base.goal, timeout=60)
            pts = conv.path_to_points(path_msg)
            assert len(pts) >= 2, 'each call gets a path despite the flood of maps'
            s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'it')
            if not s['world'].startswith('map'):
                continue                      # planned before the first map arrived
            version = s['world'].split('version ')[1].rstrip(')')
            world = h.peer.wait_for(lambda: h.peer.status(': world', version=version), 10,
                                    'its world')
            width = int(world['cells'].split('x')[0])
            assert checkers[width].path_free(pts[:, :2])
            assert not checkers[50 - width].path_free(pts[:, :2])
            assert int(s['world_reruns']) <= 2
            widths.append(width)
    finally:
        stop.set()
        flooder.join(10)
    assert len(widths) >= 10
