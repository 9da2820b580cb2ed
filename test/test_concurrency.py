"""Several planner threads: plans at the same time, each cancelled on its own, same paths.

The scheduler's rules with more than one thread asking it for tasks (no DDS), the core
planning on one prepared world from two threads at once, and the node answering two
``plan_path`` calls at the same time with ``planner_threads`` 2 (seen in the plan
statuses: the second plan starts before the first one ends).
"""

import threading

from numpy.testing import assert_array_equal
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.scheduler import (CancelReason, Scheduler, TaskKind, usable_cores,
                                      Verdict, WorldSource)
from pfaco_ros.core.settings import Settings
from planner_harness import SMALL
from test_scheduler import _prepared, _world   # the scheduler tests' tiny worlds


def test_two_threads_run_two_calls_at_once_each_with_its_own_cancel():
    s = Scheduler()
    _prepared(s)
    a, b = s.submit_call('a'), s.submit_call('b')
    first, second = s.next_task(timeout=0.0), s.next_task(timeout=0.0)
    assert (first.job, second.job) == (a, b), 'the second thread takes the next call'
    assert s.running_jobs == (a, b)
    goal = s.submit_goal('goal')
    assert not a.cancelled() and not b.cancelled(), 'a topic goal never cancels a call'
    third = s.next_task(timeout=0.0)
    assert third.job is goal and s.running_jobs == (a, b, goal)
    s.submit_goal('newer')
    assert goal.cancelled() and not a.cancelled() and not b.cancelled()
    assert s.settle(goal) is Verdict.PREEMPTED
    assert s.settle(a) is Verdict.FINISH and s.running_jobs == (b,)
    newer = s.next_task(timeout=0.0).job
    # A world with other cells cancels each running flight job for a rerun; a call
    # finishes (and is checked on the newest world).
    s.set_world(_world(width=5.0), WorldSource.MAP)
    assert newer.cancelled() and newer.reason is CancelReason.WORLD and not b.cancelled()
    assert s.settle(newer) is Verdict.RERUN
    assert s.settle(b) is Verdict.FINISH


def test_flight_jobs_run_one_at_a_time_so_plans_come_out_in_goal_order():
    s = Scheduler()
    _prepared(s)
    first = s.submit_goal('goal 1')
    assert s.next_task(timeout=0.0).job is first
    assert s.settle(first) is Verdict.FINISH    # finished, but not yet published
    second = s.submit_goal('goal 2')
    call = s.submit_call('call')
    assert s.next_task(timeout=0.0).job is call, 'a call runs beside it'
    assert s.next_task(timeout=0.0) is None, 'goal 2 waits until goal 1 is answered'
    s.finished(first)
    assert s.next_task(timeout=0.0).job is second
    s.submit_goal('goal 3')                     # preempts goal 2: nothing of it is published
    assert s.settle(second) is Verdict.PREEMPTED
    assert s.next_task(timeout=0.0).job.request == 'goal 3'


def test_one_thread_prepares_a_new_world_and_the_others_start_no_plan_meanwhile():
    s = Scheduler()
    old = _prepared(s)
    s.submit_call('a')
    state = s.set_world(_world(boxes=[([1.0, 1.0], [2.0, 2.0])]), WorldSource.MAP)
    prepare = s.next_task(timeout=0.0)
    assert prepare.kind is TaskKind.PREPARE and prepare.state is state
    assert s.next_task(timeout=0.0) is None, 'no plan on the old world, no second prepare'
    got = []
    other = threading.Thread(target=lambda: got.append(s.next_task(timeout=10.0)))
    other.start()
    other.join(0.2)
    assert other.is_alive(), 'the other thread waits for the world'
    s.set_prepared(state, Planner(state.world))
    other.join(10.0)
    assert got[0].kind is TaskKind.RUN and got[0].state is state and state is not old


def test_a_failed_preparation_does_not_block_the_other_threads():
    s = Scheduler()
    _prepared(s)
    s.submit_call('a')
    state = s.set_world(_world(width=5.0), WorldSource.MAP)
    prepare = s.next_task(timeout=0.0)
    s.release(prepare)                         # the worker met a bug while preparing
    task = s.next_task(timeout=0.0)
    assert task.kind is TaskKind.RUN and task.state is state and task.planner is None


def test_shutdown_cancels_every_running_plan():
    s = Scheduler()
    _prepared(s)
    jobs = [s.submit_call(k) for k in range(2)]
    for _ in jobs:
        s.next_task(timeout=0.0)
    s.stop()
    assert all(j.cancelled() and s.settle(j) is Verdict.SHUTDOWN for j in jobs)


def test_plans_on_two_threads_at_once_are_those_of_one_thread(paper_city):
    planner = Planner(paper_city)
    settings = Settings(ants=10, iterations=10)

    def plan(seed):
        return planner.plan(paper_city.start, paper_city.goal, settings=settings, seed=seed,
                            smooth=True, time_budget=0.0).path

    alone = [plan(seed) for seed in (1, 2)]
    together = [None, None]
    start = threading.Barrier(2)

    def run(k):
        start.wait()
        together[k] = plan(k + 1)
    threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60.0)
    for a, b in zip(alone, together):
        assert_array_equal(a, b)


def test_planner_threads_default_to_the_usable_cores(harness):
    h = harness(SMALL)
    assert h.node.config.planner_threads == usable_cores() >= 1


def test_two_calls_are_planned_at_the_same_time_with_two_threads(harness, paper_city):
    # Each plan runs its whole 1.5 s budget (the colony never completes its iterations).
    h = harness({'colony.ants': 10, 'colony.iterations': 1_000_000, 'colony.patience': 0,
                 'max_planning_time': 1.5,
                 'smooth': False, 'planner_threads': 2})
    h.peer.call(paper_city.start, paper_city.goal)       # warm: kernels, pools
    futures = [h.peer.call_async(paper_city.start, paper_city.goal) for _ in range(2)]
    for f in futures:
        path, _ = h.peer.result(f, 60.0)
        assert len(path.poses) >= 2
    stamps = [f.goal_stamp for f in futures]
    statuses = [h.peer.wait_for(lambda g=g: h.peer.status(': plan', goal_stamp=g), 10,
                                'the plan status') for g in stamps]

    def seconds(stamp):                                  # the node's 'sec.nanosec'
        sec, _, nsec = stamp.partition('.')
        return int(sec) + int(nsec) * 1e-9
    starts = [seconds(s['plan_started']) for s in statuses]
    spans = sorted((t, t + float(s['planning_time_s'])) for t, s in zip(starts, statuses))
    assert all(s['error_code'] == 'NONE' for s in statuses), statuses
    assert spans[1][0] < spans[0][1] - 0.5, f'the second plan waited for the first: {spans}'


def test_a_plan_cancelled_after_its_search_skips_the_smoothing(paper_city):
    # A preempted plan's answer is dropped: it must free its thread for the next goal
    # at once, not after ~3,000 fcl calls of smoothing.
    planner = Planner(paper_city)
    settings = Settings(ants=10, iterations=5)
    searched = threading.Event()

    def last_iteration(stats):
        if stats.iteration == settings.iterations:
            searched.set()
    r = planner.plan(paper_city.start, paper_city.goal, settings=settings, seed=1, smooth=True,
                     cancel=searched.is_set, callback=last_iteration)
    assert r.stopped_by == 'cancel'
    assert_array_equal(r.path, r.grid_path)
    smoothed = planner.plan(paper_city.start, paper_city.goal, settings=settings, seed=1,
                            smooth=True)
    assert smoothed.stopped_by is None and len(smoothed.path) < len(smoothed.grid_path)
