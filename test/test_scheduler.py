"""The scheduling policy without DDS: queues, preemption, world versions, reruns."""

import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.scheduler import (CancelReason, remaining_path, Scheduler, Source,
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


def test_a_world_with_other_cells_reruns_the_running_plan_up_to_the_limit():
    s = Scheduler(max_world_reruns=2)
    _prepared(s)
    job = s.submit_call('call')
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


def test_a_rerun_call_goes_back_to_the_front_of_the_queue():
    s = Scheduler()
    _prepared(s)
    first = s.submit_call('first')
    s.submit_call('second')
    _run(s)
    s.set_world(_world(5.0), WorldSource.MAP)
    assert s.settle(first) is Verdict.RERUN
    s.set_prepared(s.next_task(timeout=0.0).state, None)
    assert _run(s).job is first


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


def test_cancel_running_names_its_reason():
    s = Scheduler()
    _prepared(s)
    s.submit_goal('goal')
    job = _run(s).job
    s.cancel_running(CancelReason.GOAL)
    assert s.cancelled() and s.settle(job) is Verdict.PREEMPTED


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
