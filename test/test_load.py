"""Load: a 50 Hz goal storm for 10 s, and concurrent service clients during topic goals.

Bounded in count and time (500 goals; 4 clients x 5 calls); the figures the storm
prints (``pytest -s``) are quoted in docs/robustness.md. Timing is not asserted:
behaviour is (newest goal planned, every plan valid for its goal, no thread pile-up,
no answer lost or crossed).
"""

import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus
from messages import pose
from nav_msgs.srv import GetPlan
import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros import conversions as conv
from pfaco_ros.core.errors import PlanningError
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.world import load_world_file
from pfaco_ros.spinner import Spinner
from planner_harness import SMALL
import rclpy

STORM_HZ, STORM_S = 50.0, 10.0


def reachable_points(world, count, seed):
    """Return ``count`` distinct points [m] reachable from the world's start."""
    planner = Planner(world)
    start_cell = planner.snap(world.start, is_goal=False)
    rng = np.random.default_rng(seed)
    out, seen = [], set()
    while len(out) < count:
        p = np.round(rng.uniform(world.origin, world.upper), 3)
        if tuple(p) in seen or not world.is_free(world.cell_of(p)):
            continue
        try:
            cell = planner.snap(p, is_goal=True)
        except PlanningError:
            continue
        if planner.connected(start_cell, cell):
            out.append(p)
            seen.add(tuple(p))
    return out


def _threads():
    """Return the threads, and those that plan or watch plans (not the inbox nor answers)."""
    names = [t.name for t in threading.enumerate()]
    return len(names), sum(n.startswith(('pfaco-planner', 'pfaco-watchdog', 'pfaco-flight'))
                           for n in names)


def test_goal_storm_50hz_for_10s_plans_only_the_newest(harness):
    h = harness({**SMALL, 'smooth': False})
    world = load_world_file(h.node.config.world_file)
    checker = Planner(world).checker
    goals = reachable_points(world, int(STORM_HZ * STORM_S), seed=5)
    h.peer.call(world.start, world.goal)                     # warm: kernels, pools
    h.peer.wait_for(lambda: h.peer.plans, 10, 'the warm-up plan')
    before = len(h.peer.plans)
    baseline, _ = _threads()
    index = {}
    samples = []
    t0 = time.monotonic()
    for k, goal in enumerate(goals):
        stamp = h.node.get_clock().now().to_msg()
        index[conv.format_stamp(stamp)] = k
        h.peer.goal_pub.publish(pose(goal, stamp=stamp))
        samples.append((time.monotonic() - t0, *_threads()))
        time.sleep(max(0.0, t0 + (k + 1) / STORM_HZ - time.monotonic()))  # pacing only
    storm = time.monotonic() - t0
    last = conv.format_stamp(stamp)
    s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=last), 60, 'the newest')
    assert s['_level'] == DiagnosticStatus.OK, s
    plans = h.peer.wait_for(lambda: [p for p in h.peer.plans if np.allclose(
        conv.path_to_points(p)[-1], goals[-1])] and h.peer.plans[before:], 10, 'its plan')
    # Every plan published answers one goal, from the start, collision-free, and
    # plans come out in the order of their goals.
    answered = []
    for plan in plans:
        pts = conv.path_to_points(plan)
        k = [i for i, g in enumerate(goals) if np.allclose(pts[-1], g)]
        assert len(k) == 1, 'a plan ends at exactly one of the goals'
        assert_allclose(pts[0], world.start)
        assert checker.path_free(pts)
        answered.append(k[0])
    assert answered == sorted(set(answered)) and answered[-1] == len(goals) - 1
    # Only the newest goal is ever started: plan ids grow with goal indices.
    statuses = sorted((int(x['plan_id']), index[x['goal_stamp']], x) for x in h.peer.statuses
                      if x['_name'].endswith(': plan') and x.get('goal_stamp') in index)
    order = [k for _, k, _ in statuses]
    assert order == sorted(set(order)), 'never an older goal after a newer one'
    cancelled = [x for _, _, x in statuses if x['error_code'] == 'CANCELLED']
    assert all('preempted' in x['_message'] for x in cancelled)
    assert not [x for _, _, x in statuses if x['error_code'] not in ('NONE', 'CANCELLED')]
    ok = [k for _, k, x in statuses if x['error_code'] == 'NONE']
    # No thread piles up: at most the executor's pool fills and one watchdog runs.
    most = max(n for _, n, _ in samples)
    assert most <= baseline + 9, (baseline, most)
    assert max(p for _, _, p in samples) <= 2 * h.node.config.planner_threads + 1, \
        'the planner threads, at most one watchdog beside each, and the flight watch'
    early = max(n for t, n, _ in samples if t < 2.0)
    assert max(n for t, n, _ in samples if t > storm - 2.0) <= early + 1
    assert h.node.scheduler.waiting_goal is None
    print(f'\nstorm: {len(goals)} goals in {storm:.1f} s ({len(goals) / storm:.1f} Hz); '
          f'plans started {len(statuses)}, completed {len(ok)}, preempted {len(cancelled)}, '
          f'no status (replaced while waiting) {len(goals) - len(statuses)}; plans received '
          f'{len(answered)} (all valid, in goal order); threads {baseline} before, at most '
          f'{most} during, planner threads at most {max(p for _, _, p in samples)}')


def test_concurrent_clients_during_topic_goals_each_get_their_own_answer(harness):
    h = harness()
    world = load_world_file(h.node.config.world_file)
    checker = Planner(world).checker
    points = reachable_points(world, 40, seed=9)
    n_clients, n_calls = 4, 5
    clients = [rclpy.create_node(f'client_{k}', context=h.context) for k in range(n_clients)]
    spinner = Spinner(h.context, clients, threads=1)
    answers = [[] for _ in clients]
    errors = []

    def run(k):
        cli = clients[k].create_client(GetPlan, '/plan_path')
        try:
            assert cli.wait_for_service(timeout_sec=10.0)
            for j in range(n_calls):
                start, goal = points[2 * (k * n_calls + j)], points[2 * (k * n_calls + j) + 1]
                stamp = clients[k].get_clock().now().to_msg()
                req = GetPlan.Request(start=pose(start, stamp=stamp),
                                      goal=pose(goal, stamp=stamp))
                future = cli.call_async(req)
                done = threading.Event()
                future.add_done_callback(lambda _: done.set())
                assert done.wait(60.0), f'client {k} call {j}: no answer'
                answers[k].append((start, goal, conv.path_to_points(future.result().plan),
                                   conv.format_stamp(stamp)))
        except Exception as exc:  # reported in the test thread
            errors.append(exc)

    try:
        threads = [threading.Thread(target=run, args=(k,)) for k in range(n_clients)]
        for t in threads:
            t.start()
        topic_goals = []
        deadline = time.monotonic() + 120.0
        while any(t.is_alive() for t in threads) and time.monotonic() < deadline:
            goal = points[(len(topic_goals) * 7) % len(points)]
            topic_goals.append(goal)
            h.peer.goal_pub.publish(pose(goal))
            time.sleep(0.05)  # 20 Hz, while the calls run
        for t in threads:
            t.join(10.0)
        assert not errors, errors
    finally:
        spinner.close()
        for c in clients:
            c.destroy_node()
    for k, mine in enumerate(answers):
        assert len(mine) == n_calls, f'client {k} lost answers'
        for start, goal, pts, stamp in mine:
            assert len(pts) >= 2, 'every call answered with a path'
            assert_allclose(pts[0], start, err_msg='an answer crossed with another call')
            assert_allclose(pts[-1], goal, err_msg='an answer crossed with another call')
            assert checker.path_free(pts)
            s = h.peer.wait_for(lambda: h.peer.status(': plan', goal_stamp=stamp), 10, 'it')
            assert s['source'] == 'service' and s['goal'] == conv.format_point(goal)
    assert len(topic_goals) >= 5
    h.peer.wait_for(lambda: any(np.allclose(conv.path_to_points(p)[-1], topic_goals[-1])
                                for p in h.peer.plans), 60, 'the newest topic goal')
