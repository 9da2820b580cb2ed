"""The scheduling policy without DDS: queues, preemption, world versions, reruns."""

import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.scheduler import (CancelReason, FlightEvent, FlightSettings, Job,
                                      path_blocked, remaining_path, Scheduler, Source,
                                      TaskKind, Verdict, WorldSource)
from pfaco_ros.core.world import World
import pytest


def _world(width=4.0, boxes=()):
    return World.from_boxes(bounds_min=[0.0, 0.0], bounds_max=[width, 4.0], resolution=1.0,
                            boxes=list(boxes))


def _prepared(s, world=None):
    """Give ``s`` a world and prepare it, as the node's worker does."""
    s.set_world(world or _world(), WorldSource.MAP)
    task = s.next_task(timeout=1.0)
    assert task.kind is TaskKind.PREPARE
    s.set_prepared(task.state, Planner(task.state.world))
    return task.state


def _run(s):
    task = s.next_task(timeout=1.0)
    assert task is not None and task.kind is TaskKind.RUN
    return task


def test_service_calls_run_first_in_order_then_the_newest_topic_goal():
    s = Scheduler()
    _prepared(s)
    s.submit_goal('goal 1')
    calls = [s.submit_call(f'call {k}') for k in range(3)]
    s.submit_goal('goal 2')                       # replaces the waiting goal 1
    order = []
    while (task := s.next_task(timeout=0.0)) is not None:
        order.append(task.job.request)
        assert s.settle(task.job) is Verdict.FINISH
    assert order == ['call 0', 'call 1', 'call 2', 'goal 2']
    assert [c.source for c in calls] == [Source.SERVICE] * 3
    assert s.waiting_goal is None


def test_a_newer_goal_preempts_a_running_goal_but_not_a_call():
    s = Scheduler()
    _prepared(s)
    s.submit_call('call')
    call = _run(s).job
    s.submit_goal('goal 1')
    assert not s.cancelled(), 'a topic goal never cancels a service call'
    assert s.settle(call) is Verdict.FINISH
    goal = _run(s).job
    assert goal.request == 'goal 1'
    s.submit_goal('goal 2')
    assert s.cancelled()
    assert s.settle(goal) is Verdict.PREEMPTED
    assert _run(s).job.request == 'goal 2'


def test_a_new_world_is_prepared_before_the_next_plan_and_an_unchanged_one_reused():
    s = Scheduler()
    first = _prepared(s)
    s.submit_goal('goal')
    goal = _run(s)
    planner = goal.planner
    again = s.set_world(_world(), WorldSource.MAP)
    assert again.version == first.version + 1 and not s.cancelled()
    assert s.settle(goal.job) is Verdict.FINISH
    task = s.next_task(timeout=0.0)
    assert task.kind is TaskKind.PREPARE and task.planner is planner, 'same obstacles'
    s.set_prepared(task.state, task.planner)
    first = again
    s.submit_call('call')
    new = s.set_world(_world(boxes=[([1.0, 1.0], [2.0, 2.0])]), WorldSource.OBSTACLES,
                      'obstacles', '1 box')
    assert new.version == first.version + 1 and new.key == 'obstacles (version 3)'
    task = s.next_task(timeout=0.0)
    assert task.kind is TaskKind.PREPARE and task.state is new
    s.set_prepared(new, None)
    task = _run(s)
    assert task.state is new and task.planner is None and task.job.request == 'call'


def test_a_world_with_other_cells_reruns_the_running_goal_up_to_the_limit():
    s = Scheduler(max_world_reruns=2)
    _prepared(s)
    job = s.submit_goal('goal')
    ids = [_run(s).job.id]
    for width in (5.0, 6.0):
        s.set_world(_world(width), WorldSource.MAP)
        assert s.cancelled()
        assert s.settle(job) is Verdict.RERUN
        assert s.next_task(timeout=0.0).kind is TaskKind.PREPARE
        s.set_prepared(s.world, None)
        task = _run(s)
        assert task.job is job and task.state.world.shape[0] == int(width)
        ids.append(job.id)
    assert job.reruns == 2 and len(set(ids)) == 3, 'each run has its own plan id'
    s.set_world(_world(7.0), WorldSource.MAP)
    assert not s.cancelled(), 'past the limit the request finishes on its world'
    assert s.settle(job) is Verdict.FINISH


def test_no_world_cancels_a_running_call():
    s = Scheduler()
    _prepared(s)
    call = s.submit_call('call')
    _run(s)
    s.set_world(_world(5.0), WorldSource.MAP)           # other cells
    s.set_world(_world(boxes=[([1.0, 1.0], [2.0, 2.0])]), WorldSource.MAP)
    assert not call.cancelled(), 'it finishes and is checked on the newest world'
    assert s.settle(call) is Verdict.FINISH and call.reruns == 0


def test_a_world_with_the_same_cells_does_not_cancel_the_running_plan():
    s = Scheduler()
    _prepared(s)
    s.submit_call('call')
    job = _run(s).job
    state = s.set_world(_world(boxes=[([1.0, 1.0], [2.0, 2.0])]), WorldSource.MAP)
    assert state is not None and not s.cancelled()
    assert s.settle(job) is Verdict.FINISH and job.reruns == 0


def test_a_goal_cancelled_by_a_world_while_a_newer_goal_waits_is_superseded():
    s = Scheduler()
    _prepared(s)
    s.submit_goal('old')
    old = _run(s).job
    s.set_world(_world(5.0), WorldSource.MAP)
    s.submit_goal('new')
    assert s.settle(old) is Verdict.PREEMPTED
    s.set_prepared(s.next_task(timeout=0.0).state, None)
    assert _run(s).job.request == 'new'


def test_stop_releases_every_waiting_call_and_cancels_the_running_one():
    s = Scheduler()
    _prepared(s)
    s.submit_goal('goal')
    running = _run(s).job
    waiting = [s.submit_call('a'), s.submit_call('b')]
    s.stop()
    assert s.cancelled() and all(j.done.is_set() for j in waiting)
    assert s.settle(running) is Verdict.SHUTDOWN
    assert s.next_task(timeout=0.0) is None
    assert s.submit_goal('late') is None and s.submit_call('late').done.is_set()


@pytest.mark.parametrize('reason, verdict', [(CancelReason.GOAL, Verdict.PREEMPTED),
                                             (CancelReason.DEACTIVATE, Verdict.DEACTIVATED)])
def test_cancel_running_names_its_reason(reason, verdict):
    s = Scheduler()
    _prepared(s)
    s.submit_goal('goal')
    job = _run(s).job
    s.cancel_running(reason)
    s.submit_goal('a later goal')                 # the first reason stands
    assert s.cancelled() and s.settle(job) is verdict


def test_drop_world_forgets_the_world_the_start_and_the_active_goal():
    s, _ = _flying()
    s.set_start('start')
    s.drop_world()
    assert s.world is None and s.prepared is None and s.start is None and s.active is None
    assert s.next_task(timeout=0.0) is None, 'nothing to prepare'
    state = _prepared(s)
    assert state.world is not None


def test_next_task_times_out_without_work():
    s = Scheduler()
    assert s.next_task(timeout=0.01) is None and not s.stopped


@pytest.mark.parametrize('position, expected', [
    ([0.0, 0.0], [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]),
    ([1.0, 0.5], [[1.0, 0.0], [2.0, 0.0], [2.0, 2.0]]),
    ([2.5, 1.5], [[2.0, 1.5], [2.0, 2.0]]),
    ([3.0, 3.0], [[2.0, 2.0]]),
])
def test_remaining_path_starts_at_the_point_nearest_the_vehicle(position, expected):
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    assert_allclose(remaining_path(path, np.array(position)), expected)


# ------------------------------------------------------------------ flight loop
class Clock:
    """A clock the test steps by hand [s]."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _flying(clock=None, **flight):
    """Return a scheduler with a prepared world, an active goal and its first plan."""
    s = Scheduler(clock=clock or Clock(), flight=FlightSettings(**flight))
    state = _prepared(s)
    s.set_position([0.5, 0.5])
    job = s.submit_goal('goal', point=[3.5, 0.5, 0.0], reach=0.5)
    task = _run(s)
    assert task.job is job and job.goal == s.active.number
    path = np.array([[0.5, 0.5], [3.5, 0.5]])
    assert s.settle(job) is Verdict.FINISH
    assert s.take_plan(job, path, state.version) is FlightEvent.SWITCHED
    s.finished(job)                          # answered: the next flight job may start
    return s, path


def test_a_goal_is_active_until_reached_cleared_or_replaced():
    s, _ = _flying()
    goal = s.active
    assert s.set_position([2.0, 0.5]) is None and s.active is goal
    assert s.set_position([3.2, 0.6]) is goal and s.active is None, 'within reach'
    s2, _ = _flying()
    first = s2.active
    s2.submit_goal('other', point=[0.5, 3.5, 0.0], reach=0.5)
    assert s2.active is not first and s2.active.request == 'other'
    assert s2.clear() is s2.active or s2.active is None
    assert s2.clear() is None


def test_clearing_cancels_the_goals_running_plan_but_not_a_service_call():
    s = Scheduler()
    _prepared(s)
    s.submit_goal('goal', point=[3.5, 0.5, 0.0], reach=0.5)
    job = _run(s).job
    s.clear()
    assert s.cancelled() and s.settle(job) is Verdict.PREEMPTED
    s.submit_call('call', point=[3.5, 0.5, 0.0], reach=0.5)
    call = _run(s).job
    assert call.goal == s.active.number
    s.submit_goal('goal 2', point=[0.5, 3.5, 0.0], reach=0.5)
    assert not s.cancelled(), 'a new goal never cancels a service call'


def test_a_new_world_that_blocks_the_plan_queues_a_replan_ahead_of_service_calls():
    s, path = _flying()
    s.submit_call('call')
    s.set_position([1.0, 0.5])
    wall = s.set_world(_world(boxes=[([2.0, 0.0], [2.9, 4.0])]), WorldSource.MAP)
    task = s.next_task(timeout=0.0)
    assert task.kind is TaskKind.PREPARE
    s.set_prepared(wall, Planner(wall.world))
    task = s.next_task(timeout=0.0)
    assert task.kind is TaskKind.MONITOR
    assert_allclose(task.path, [[1.0, 0.5], [3.5, 0.5]]), 'the rest of the plan'
    assert s.monitor(task) is FlightEvent.BLOCKED
    replan = _run(s).job
    assert replan.source is Source.REPLAN and replan.goal == s.active.number
    assert replan.request[0] == 'goal' and list(replan.request[1]) == [1.0, 0.5]
    assert s.settle(replan) is Verdict.FINISH
    assert _run(s).job.request == 'call'


def _blocked_while_flying(s, clock):
    """Block the flown plan twice: return the first replan (cancelled, running) and the world."""
    s.set_position([1.0, 0.5])
    low = [([2.0, 0.0], [2.9, 1.9])]
    for boxes in (low, low + [([2.0, 2.0], [2.9, 2.9])]):
        clock.now += 1.0                           # past the checks' rate limit
        state = s.set_world(_world(boxes=boxes), WorldSource.MAP)
        task = s.side_task() or s.next_task(timeout=0.0)
        assert task.kind is TaskKind.PREPARE
        s.set_prepared(state, Planner(state.world))
        task = s.side_task() or s.next_task(timeout=0.0)
        assert task.kind is TaskKind.MONITOR and s.monitor(task) is FlightEvent.BLOCKED
        if boxes is low:
            running = _run(s).job                  # the first replan flies a way round
            assert s.take_plan(running, np.array([[1.0, 0.5], [1.0, 2.5], [3.5, 2.5],
                                                  [3.5, 0.5]]), state.version)
    assert running.cancelled() and running.reason is CancelReason.GOAL
    return running, state


def test_a_blocked_plans_replan_does_not_wait_for_the_cancelled_flight_job_to_unwind():
    clock = Clock()
    s, _ = _flying(clock)
    s.active.warm = 'warm'                 # what the flown plan's run learned
    old, wall = _blocked_while_flying(s, clock)
    # The cancelled job is still in its iteration, join or answer: not settled.
    task = s.next_task(timeout=0.0)
    assert task is not None and task.kind is TaskKind.RUN, 'waits for the cancelled job'
    replan = task.job
    assert replan.source is Source.REPLAN and replan.goal == s.active.number
    new_path = np.array([[1.0, 0.5], [1.0, 3.5], [3.5, 3.5]])
    # Whatever the cancelled job still offers is not flown, before or after its
    # replacement's plan.
    assert s.take_plan(old, np.array([[1.0, 0.5], [3.5, 0.5]]), 1) is FlightEvent.KEPT
    assert s.take_plan(replan, new_path, wall.version) is FlightEvent.SWITCHED
    assert s.take_plan(old, np.array([[1.0, 0.5], [3.5, 0.5]]), 1) is FlightEvent.KEPT
    assert_allclose(s.active.plan, new_path)
    assert s.settle(old) is Verdict.PREEMPTED
    s.keep_warm(old, 'old warm', wall.world)
    assert s.active.warm != 'old warm', 'the running replan supersedes what old learned'
    s.finished(old)
    assert s.next_task(timeout=0.0) is None or s.running_jobs == (replan,)
    assert s.settle(replan) is Verdict.FINISH


def test_a_cancelled_flight_job_that_settles_after_its_replacement_keeps_no_warm_start():
    clock = Clock()
    s, _ = _flying(clock)
    s.active.warm = 'warm'
    old, wall = _blocked_while_flying(s, clock)
    replan = s.next_task(timeout=0.0).job          # starts beside the unwinding job
    assert s.take_plan(replan, np.array([[1.0, 0.5], [1.0, 3.5], [3.5, 3.5]]), wall.version,
                       warm='replan warm', world=wall.world) is FlightEvent.SWITCHED
    assert s.settle(replan) is Verdict.FINISH
    s.finished(replan)
    # Only now does the cancelled job end: what it learned is older than the flown plan's.
    assert s.settle(old) is Verdict.PREEMPTED
    s.keep_warm(old, 'old warm', wall.world)
    s.finished(old)
    assert s.active.warm == 'replan warm', "a stale run replaced the flown plan's warm start"


@pytest.mark.parametrize('warm, reason', [(None, CancelReason.GOAL),
                                          ('warm', CancelReason.WORLD)])
def test_a_cancelled_flight_job_is_waited_for_without_a_warm_start_or_for_other_cells(
        warm, reason):
    clock = Clock()
    s, _ = _flying(clock)
    s.active.warm = warm
    old, wall = _blocked_while_flying(s, clock)
    old.reason = reason
    assert s.next_task(timeout=0.0) is None, 'the replan waits'
    s.settle(old)
    s.keep_warm(old, 'learned', wall.world)
    s.finished(old)
    task = s.next_task(timeout=0.0)
    assert task.kind is TaskKind.RUN and task.job.source is Source.REPLAN
    if warm is None:
        assert s.warm_start(task.job, wall.world) == 'learned', 'what the cancelled run learned'


def test_a_new_world_off_the_route_keeps_the_plan_and_checks_are_rate_limited():
    clock = Clock()
    s, _ = _flying(clock, monitor_period=0.5)
    off = s.set_world(_world(boxes=[([1.0, 2.0], [2.0, 3.0])]), WorldSource.MAP)
    s.set_prepared(s.next_task(timeout=0.0).state, Planner(off.world))
    task = s.next_task(timeout=0.0)
    assert task.kind is TaskKind.MONITOR and s.monitor(task) is FlightEvent.KEPT
    assert s.active.plan_version == off.version
    again = s.set_world(_world(boxes=[([1.0, 2.0], [2.0, 2.5])]), WorldSource.MAP)
    s.set_prepared(s.next_task(timeout=0.0).state, Planner(again.world))
    assert s.next_task(timeout=0.0) is None, 'checked 0 s ago: the next check waits'
    clock.now = 0.5
    assert s.next_task(timeout=0.0).kind is TaskKind.MONITOR


def test_periodic_replans_are_taken_only_when_shorter_by_the_threshold():
    clock = Clock()
    s, path = _flying(clock, replan_period=1.0, switch_threshold=0.1)
    assert s.next_task(timeout=0.0) is None
    clock.now = 1.0
    job = _run(s).job
    assert job.source is Source.REPLAN and job.periodic
    assert s.settle(job) is Verdict.FINISH
    # 3.0 m left; 2.8 m is not 10 % shorter, 2.6 m is.
    slightly = np.array([[0.5, 0.5], [3.3, 0.5]])
    assert s.take_plan(job, slightly, 1) is FlightEvent.KEPT
    assert s.active.plan is not slightly
    shorter = np.array([[0.5, 0.5], [3.1, 0.5]])
    assert s.take_plan(job, shorter, 1) is FlightEvent.SWITCHED
    assert s.active.plan is not None and len(s.active.plan) == 2
    assert s.take_plan(Job(99, Source.SERVICE, 'x'), shorter, 1) is None, 'not a goal job'


def test_warm_start_only_for_replans_on_the_same_cells():
    s, path = _flying()
    world = s.prepared.world
    job = s.submit_goal('again', point=[3.5, 0.5, 0.0], reach=0.5)
    assert s.warm_start(job, world) is None, 'a new goal starts cold'
    replan = Job(50, Source.REPLAN, 'r', goal=s.active.number)
    assert s.warm_start(replan, world) is None, 'its goal has no plan yet'
    s.take_plan(replan, path, 1, warm='pheromone', world=world)
    assert s.warm_start(replan, _world(boxes=[([1.0, 2.0], [2.0, 3.0])])) == 'pheromone'
    assert s.warm_start(replan, _world(width=5.0)) is None, 'other cells'
    s.take_plan(replan, path, 1)                          # an anytime path: no warm start
    assert s.warm_start(replan, world) == 'pheromone', 'the last warm start stays'
    s.keep_warm(replan, 'cancelled run', world)           # a preempted run of this goal
    assert s.warm_start(replan, world) == 'cancelled run'
    s.keep_warm(Job(51, Source.TOPIC, 'other', goal=0), 'not flown', world)
    assert s.warm_start(replan, world) == 'cancelled run', 'only the active goal keeps it'


def test_path_blocked_by_obstacles_bounds_and_dimensions():
    planner = Planner(_world(boxes=[([2.0, 0.0], [2.9, 1.9])]))
    assert path_blocked(planner, np.array([[0.5, 0.5], [3.5, 0.5]]))
    assert not path_blocked(planner, np.array([[0.5, 3.5], [3.5, 3.5]]))
    assert path_blocked(planner, np.array([[0.5, 3.5], [9.5, 3.5]])), 'leaves the bounds'
    assert path_blocked(planner, np.array([[0.5, 3.5, 1.0], [1.5, 3.5, 1.0]])), '3D in 2D'


def test_while_a_plan_runs_a_new_world_is_prepared_and_checked_between_iterations():
    s, path = _flying()
    s.submit_call('a long call')
    call = _run(s).job
    assert s.side_task() is None, 'nothing new'
    wall = s.set_world(_world(boxes=[([2.0, 0.0], [2.9, 4.0])]), WorldSource.MAP)
    assert not s.cancelled(), 'same cells: the call runs on'
    task = s.side_task()
    assert task.kind is TaskKind.PREPARE and task.state is wall
    s.set_prepared(wall, Planner(wall.world))
    task = s.side_task()
    assert task.kind is TaskKind.MONITOR and s.monitor(task) is FlightEvent.BLOCKED
    assert s.side_task() is None
    assert s.settle(call) is Verdict.FINISH
    assert _run(s).job.source is Source.REPLAN, 'the replan comes first'


def test_no_side_work_without_a_flown_plan():
    s = Scheduler()
    _prepared(s)
    s.submit_call('call')
    _run(s)
    s.set_world(_world(boxes=[([2.0, 0.0], [2.9, 4.0])]), WorldSource.MAP)
    assert s.side_task() is None, 'no active goal: the world waits for the end of the run'


def test_a_goal_is_reached_within_its_tolerance_but_at_least_half_a_cell():
    s = Scheduler()
    assert s.reach(0.0) == 0.0                   # no world prepared yet
    _prepared(s, World.from_boxes(bounds_min=[0.0, 0.0], bounds_max=[4.0, 4.0],
                                  resolution=0.5))
    assert s.reach(0.0) == 0.25 and s.reach(0.1) == 0.25 and s.reach(0.6) == 0.6
    s.submit_goal('goal', point=[3.0, 3.0], reach=s.reach(0.0))
    assert s.set_position([3.3, 3.0]) is None     # outside half a cell
    assert s.set_position([3.2, 3.0]).number == 1


def test_the_flight_watch_takes_side_work_only_while_a_plan_runs_and_one_prepare_at_a_time():
    import threading
    s, path = _flying()
    got = []
    watch = threading.Thread(target=lambda: got.append(s.next_side_task()), daemon=True)
    watch.start()
    off = s.set_world(_world(boxes=[([1.0, 2.0], [1.9, 3.0])]), WorldSource.MAP)
    watch.join(0.2)
    assert watch.is_alive(), 'no plan runs: the planner thread itself takes the work'
    assert s.next_side_task(timeout=0.0) is None, 'none within the timeout'
    task = s.next_task(timeout=1.0)
    assert task.kind is TaskKind.PREPARE and task.state is off
    s.set_prepared(off, Planner(off.world))
    task = s.next_task(timeout=1.0)
    assert task.kind is TaskKind.MONITOR and s.monitor(task) is FlightEvent.KEPT
    s.submit_call('a long call')
    call = _run(s).job
    wall = s.set_world(_world(boxes=[([2.0, 0.0], [2.9, 4.0])]), WorldSource.MAP)
    watch.join(1.0)                          # a plan runs: the watch prepares the world
    assert not watch.is_alive() and got[0].kind is TaskKind.PREPARE and got[0].state is wall
    assert s.next_task(timeout=0.0) is None, 'and nobody else prepares it meanwhile'
    assert s.side_task() is None, 'the check waits for the newest world to be prepared'
    s.set_prepared(wall, Planner(wall.world))
    s.clock.now += 1.0                       # past monitor_period since the last check
    task = s.next_side_task()
    assert task.kind is TaskKind.MONITOR and s.monitor(task) is FlightEvent.BLOCKED
    assert s.settle(call) is Verdict.FINISH
    s.stop()
    assert s.next_side_task() is None, 'stopped'
