"""A job's endpoints, status values, verdicts, anytime rate limit, newer worlds; no DDS."""

import threading
import time

import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros.core.errors import (GoalOccupiedError, InvalidPoseError, PlanningTimeoutError,
                                   StartOccupiedError)
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.runner import (AnytimeGate, failure_text, format_point, job_values,
                                   plan_checked, resolve_endpoints, same_ends, verdict_error)
from pfaco_ros.core.scheduler import (Job, path_blocked, Scheduler, Source, TaskKind, Verdict,
                                      WorldSource)
from pfaco_ros.core.settings import Settings
from pfaco_ros.core.warmup import warm_up
from pfaco_ros.core.world import World
import pytest

# 10 x 4 cells of 1 m, a wall x in [4, 5) for y < 3 (a gap at the top).
WORLD = World.from_boxes(bounds_min=[0.0, 0.0], bounds_max=[10.0, 4.0], resolution=1.0,
                         boxes=[([4.0, 0.0], [4.9, 2.9])])
PLANNER = Planner(WORLD)


def test_endpoints_fill_the_status_values_even_when_the_goal_is_refused():
    values = {}
    with pytest.raises(GoalOccupiedError):
        resolve_endpoints(PLANNER, np.array([0.5, 0.5]), np.array([4.5, 1.5]), 0.0,
                          source=Source.TOPIC, values=values)
    assert values == {'start': '0.500 0.500', 'goal': '4.500 1.500'}
    ends = resolve_endpoints(PLANNER, np.array([0.5, 0.5]), np.array([4.5, 1.5]), 1.0,
                             source=Source.TOPIC)
    assert ends.leg is None and ends.values['goal_moved_m'] == '1.0000'
    assert ends.values['goal_used'] == format_point(ends.target)
    assert_allclose(ends.start, [0.5, 0.5])


def test_only_a_replan_starts_beside_a_grazed_cell_with_its_leg():
    # Cell (3, 1) is inflated by the wall at x = 3.8; the vehicle at x = 3.2 is clear.
    world = World.from_boxes(bounds_min=[0.0, 0.0], bounds_max=[10.0, 4.0], resolution=1.0,
                             boxes=[([3.8, 0.0], [4.9, 2.9])], robot_radius=0.35)
    planner = Planner(world)
    ends = resolve_endpoints(planner, np.array([3.2, 1.5]), np.array([8.5, 0.5]), 0.0,
                             source=Source.REPLAN)
    assert_allclose(ends.start, [2.5, 1.5])
    assert_allclose(ends.leg, [3.2, 1.5])
    assert ends.values['start'] == '3.200 1.500'   # where the vehicle is, not the snap
    with pytest.raises(StartOccupiedError):
        resolve_endpoints(planner, np.array([3.2, 1.5]), np.array([8.5, 0.5]), 0.0,
                          source=Source.TOPIC)


def test_only_the_ending_verdicts_bring_an_error():
    assert verdict_error(Verdict.FINISH) is None and verdict_error(Verdict.RERUN) is None
    for verdict, text in ((Verdict.PREEMPTED, 'newer goal'), (Verdict.SHUTDOWN, 'shutting'),
                          (Verdict.DEACTIVATED, 'deactivated')):
        error = verdict_error(verdict)
        assert error.code == 'CANCELLED' and text in str(error)


def test_job_values_name_the_request_and_its_flight_goal():
    job = Job(id=7, source=Source.REPLAN, request=None, goal=3)
    job.reruns = 1
    values = job_values(job, planner='pfaco', goal_stamp='1.000000002', received='2.0')
    assert values == {'plan_id': 7, 'source': Source.REPLAN, 'planner': 'pfaco',
                      'goal_stamp': '1.000000002', 'goal_received': '2.0', 'world_reruns': 1,
                      'flight_goal': 3}
    assert 'flight_goal' not in job_values(Job(id=1, source=Source.TOPIC, request=None),
                                           planner='aco', goal_stamp='', received='')
    text = failure_text(job, InvalidPoseError('bad'))
    assert text == 'plan 7 (replan) failed: INVALID_POSE: bad'


def test_anytime_gate_passes_the_first_then_one_per_period():
    now = [0.0]
    gate = AnytimeGate(0.5, leg=np.array([[0.0, 0.0]]), clock=lambda: now[0])
    path = np.array([[1.0, 1.0], [2.0, 2.0]])
    now[0] = 0.1
    out, kind, elapsed = gate.offer(path)
    assert kind == 'first' and elapsed == pytest.approx(0.1) and len(out) == 3
    now[0] = 0.4
    assert gate.offer(path) is None                   # 0.3 s after the first: too soon
    now[0] = 0.7
    assert gate.offer(path)[1] == 'improvement'


def test_anytime_gate_names_a_repaired_path_as_such():
    now = [0.0]
    gate = AnytimeGate(0.5, clock=lambda: now[0])
    path = np.array([[1.0, 1.0], [2.0, 2.0]])
    assert gate.offer(path, repaired=True)[1] == 'repaired'
    now[0] = 0.1
    assert gate.offer(path) is None, 'the repaired path counts against the period'
    now[0] = 0.6
    assert gate.offer(path)[1] == 'improvement'


# ------------------------------------------- a call's answer and the newest world
START, GOAL = np.array([0.5, 0.5]), np.array([9.5, 0.5])


def _wall(width=10.0, gap_top=True, extra=()):
    """Return the wall x in [4, 5) with its gap at the top (y > 3) or the bottom (y < 1)."""
    wall = ([4.0, 0.0], [4.9, 2.9]) if gap_top else ([4.0, 1.1], [4.9, 4.0])
    return World.from_boxes(bounds_min=[0.0, 0.0], bounds_max=[width, 4.0], resolution=1.0,
                            boxes=[wall, *extra])


class _Stream:
    """Plans a call with A*; during its first run, a new world arrives and is prepared.

    As the node's planner threads do: the scheduler hands out the run, ``attempt`` plans
    on the world it is given, and the world stream (another thread in the node) sets and
    prepares ``newest`` meanwhile.
    """

    def __init__(self, newest: World, **scheduler):
        self.s = Scheduler(**scheduler)
        self.s.set_world(WORLD, WorldSource.MAP)
        task = self.s.next_task(timeout=0.0)
        self.s.set_prepared(task.state, PLANNER)
        self.call = self.s.submit_call('call')
        self.waiting = self.s.submit_call('waiting')
        self.task = self.s.next_task(timeout=0.0)
        assert self.task.job is self.call
        self.newest = newest
        self.runs = []              # (world state, time budget [s]) of each run

    def attempt(self, state, planner, budget, values=None):
        self.runs.append((state, budget))
        if values is not None:              # as the node's: the run's plan id and world
            values.update(plan_id=self.call.id, world=state.key)
        result = planner.plan(START, GOAL, planner='astar', time_budget=budget)
        if len(self.runs) == 1:             # the stream: a newer world, prepared
            new = self.s.set_world(self.newest, WorldSource.MAP)
            self.s.set_prepared(new, Planner(self.newest))
        return result

    def answer(self, budget=10.0, attempt=None):
        return plan_checked(self.s, self.call, self.task.state, self.task.planner,
                            attempt or self.attempt, budget=budget)


@pytest.mark.parametrize('newest', [_wall(width=12.0),                  # other cells
                                    _wall(extra=[([8.0, 3.0], [9.0, 4.0])])],  # off the path
                         ids=['other cells', 'a box off the path'])
def test_a_call_planned_on_a_replaced_world_is_answered_for_the_newest_if_free_there(newest):
    t = _Stream(newest)
    done = t.answer()
    assert not t.call.cancelled(), 'a new world never cancels a call'
    assert len(t.runs) == 1 and t.call.reruns == 0, 'no rerun'
    assert done.planned is t.task.state and done.reported is t.s.prepared
    assert done.reported.world is newest
    assert not path_blocked(Planner(newest), done.result.path), 'free where reported'
    assert t.s.settle(t.call) is Verdict.FINISH


def test_a_call_whose_path_the_newest_world_blocks_is_planned_again_on_it_at_once():
    t = _Stream(_wall(gap_top=False))                   # the gap moves to the bottom
    first_id = t.call.id
    done = t.answer()
    assert [state.world for state, _ in t.runs] == [WORLD, t.newest]
    assert t.call.reruns == 1 and t.call.id != first_id, 'a rerun has its own plan id'
    assert done.values == {'plan_id': t.call.id, 'world': done.reported.key}, "the rerun's"
    assert t.s.running_jobs == (t.call,), 'on the same thread, ahead of the waiting call'
    assert done.planned is done.reported and done.reported.world is t.newest
    assert not path_blocked(Planner(t.newest), done.result.path)
    assert path_blocked(PLANNER, done.result.path), 'the new gap, not the old one'
    assert t.s.settle(t.call) is Verdict.FINISH
    assert t.s.next_task(timeout=0.0).job is t.waiting


def test_past_the_rerun_limit_a_blocked_call_is_answered_on_the_world_it_was_planned_on():
    t = _Stream(_wall(gap_top=False), max_world_reruns=0)
    done = t.answer()
    assert len(t.runs) == 1 and t.call.reruns == 0
    assert done.reported is done.planned is t.task.state, 'reported for its own world'
    assert not path_blocked(PLANNER, done.result.path)


def test_the_check_and_the_reruns_share_the_calls_budget():
    t = _Stream(_wall(gap_top=False))

    def slow(state, planner, budget, values):   # each run takes 0.2 s of the budget
        result = t.attempt(state, planner, budget, values)
        end = time.perf_counter() + 0.2
        while time.perf_counter() < end:
            pass
        return result
    t.answer(budget=1.0, attempt=slow)
    (_, first), (_, second) = t.runs
    assert first == pytest.approx(1.0, abs=0.05) and second <= 1.0 - 0.2, 'what is left'
    # A budget spent before the check: the newest world blocks the path, but the call
    # is answered on its own world, without checking or running again.
    t = _Stream(_wall(gap_top=False))
    done = t.answer(budget=0.1, attempt=slow)
    assert len(t.runs) == 1 and done.reported is done.planned is t.task.state


def _running_call():
    """Return a scheduler on WORLD (prepared), its state and a call that runs on it."""
    s = Scheduler()
    old = s.set_world(WORLD, WorldSource.MAP)
    s.set_prepared(s.next_task(timeout=0.0).state, PLANNER)
    job = s.submit_call('call')
    s.next_task(timeout=0.0)
    return s, old, job


def test_a_check_past_its_deadline_stops_undecided():
    path = np.array([[0.5, 3.5], [9.5, 3.5]])
    with pytest.raises(PlanningTimeoutError):
        path_blocked(PLANNER, path, deadline=time.perf_counter() - 1.0)
    assert not path_blocked(PLANNER, path, deadline=time.perf_counter() + 10.0)
    s, old, job = _running_call()
    blocking = _wall(gap_top=False)
    s.set_prepared(s.set_world(blocking, WorldSource.MAP), Planner(blocking))
    answer = s.check_answer(job, old, PLANNER, path, deadline=time.perf_counter() - 1.0)
    assert answer.verdict is Verdict.FINISH and answer.state is old
    answer = s.check_answer(job, old, PLANNER, path, deadline=time.perf_counter() + 10.0)
    assert answer.verdict is Verdict.RERUN and answer.state.world is blocking


def test_a_call_keeps_its_budget_whatever_the_world_stream_does(paper_city):
    """max_planning_time bounds the call: runs, smoothing, checks and reruns (issue 12)."""
    warm_up()                                     # no kernel loading inside the budget
    endless = Settings(iterations=1_000_000, patience=0)
    planner = Planner(paper_city)
    first = planner.plan(paper_city.start, paper_city.goal, planner='astar').path
    # A small box on that path's middle waypoint blocks it; the goal stays reachable.
    mid = first[len(first) // 2]
    blocking = World.from_boxes(bounds_min=paper_city.origin, bounds_max=paper_city.upper,
                                resolution=paper_city.resolution,
                                robot_radius=paper_city.robot_radius,
                                boxes=[*paper_city.boxes, (mid - 0.3, mid + 0.3)])
    for kind in ('astar', 'pfaco'):                # the first run quick, or to the budget
        s = Scheduler()
        s.set_world(paper_city, WorldSource.MAP)
        s.set_prepared(s.next_task(timeout=0.0).state, planner)
        job = s.submit_call('call')
        task = s.next_task(timeout=0.0)
        runs = []                                 # (world, budget [s], started [s])

        def attempt(state, planner, budget, values):
            quick = kind == 'astar' and not runs       # else it runs to its budget
            runs.append((state.world, budget, time.perf_counter()))
            result = planner.plan(paper_city.start, paper_city.goal,
                                  planner='astar' if quick else 'pfaco', settings=endless,
                                  seed=0, smooth=not quick, time_budget=budget)
            # The stream: the other world is newest, prepared, whenever a run ends.
            other = paper_city if state.world is blocking else blocking
            s.set_prepared(s.set_world(other, WorldSource.MAP), Planner(other))
            return result
        t0 = time.perf_counter()
        done = plan_checked(s, job, task.state, task.planner, attempt, budget=0.5)
        if kind == 'astar':
            assert len(runs) > 1 and runs[1][0] is blocking, \
                'the quick path is blocked there: planned again'
        for _, left, started in runs:             # every run: what is left of the call's
            assert left <= 0.5 - (started - t0) + 1e-3, 'with what is left of the budget'
        # The answered run ended by the budget (in its search or its smoothing); if any
        # time was left, it was checked on the newest world, else it is on its own.
        assert done.result.stopped_by == 'timeout'
        assert Planner(done.reported.world).checker.path_free(done.result.path)


def test_a_rerun_without_a_path_in_what_is_left_leaves_the_run_before_as_the_answer():
    t = _Stream(_wall(gap_top=False))

    def late(state, planner, budget, values):
        result = t.attempt(state, planner, budget, values)
        if len(t.runs) > 1:                      # the rerun finds nothing in time
            raise PlanningTimeoutError('no ant reached the goal within 0.001 s')
        return result
    first_id = t.call.id
    done = t.answer(attempt=late)
    assert len(t.runs) == 2 and done.error is None
    assert done.reported is done.planned is t.task.state, 'the first run, on its world'
    assert not path_blocked(PLANNER, done.result.path)
    # Its status values are the first run's (its plan id and world), not the rerun's,
    # and it names the newest world, which blocks the path.
    assert done.values == {'plan_id': first_id, 'world': t.task.state.key}
    assert t.call.id != first_id and done.blocked_in is t.s.prepared
    assert done.blocked_in.world is t.newest


def test_a_check_waits_for_the_world_being_prepared_then_reruns_on_it():
    """One thread prepares a new world; a call's rerun starts on it, not on a stale one."""
    def pending():                       # the call runs; a blocking world is being prepared
        s, old, job = _running_call()
        blocking = _wall(gap_top=False)
        s.set_world(blocking, WorldSource.MAP)
        prepare = s.next_task(timeout=0.0)       # another thread takes the PREPARE task
        assert prepare.kind is TaskKind.PREPARE
        return s, old, job, prepare, blocking
    path = np.array([[0.5, 3.5], [9.5, 3.5]])   # through the old gap
    s, old, job, prepare, blocking = pending()
    timer = threading.Timer(0.2, s.set_prepared, (prepare.state, Planner(blocking)))
    timer.start()
    answer = s.check_answer(job, old, PLANNER, path, deadline=time.perf_counter() + 10.0)
    timer.join()
    assert answer.verdict is Verdict.RERUN and answer.state is prepare.state
    # Within its deadline only: past it, the call is answered on its own world.
    s, old, job, prepare, blocking = pending()
    t0 = time.perf_counter()
    answer = s.check_answer(job, old, PLANNER, path, deadline=t0 + 0.1)
    assert answer.verdict is Verdict.FINISH and answer.state is old and job.reruns == 0


def test_a_newest_world_that_moves_the_calls_ends_counts_as_blocking_it():
    """A default start or a goal moved within tolerance that differs there: plan again."""
    t = _Stream(_wall(extra=[([8.0, 3.0], [9.0, 4.0])]))     # a box off the path
    done = plan_checked(t.s, t.call, t.task.state, t.task.planner, t.attempt, budget=10.0,
                        same_ends=lambda newest, deadline: newest.world is not t.newest)
    assert [state.world for state, _ in t.runs] == [WORLD, t.newest] and t.call.reruns == 1
    assert done.reported is done.planned and done.reported.world is t.newest
    t = _Stream(_wall(extra=[([8.0, 3.0], [9.0, 4.0])]))     # the same ends there
    done = plan_checked(t.s, t.call, t.task.state, t.task.planner, t.attempt, budget=10.0,
                        same_ends=lambda newest, deadline: True)
    assert len(t.runs) == 1 and done.reported.world is t.newest


def test_the_ends_check_on_a_newer_world_stops_at_the_calls_deadline():
    """No search for a free goal goes on past the call's deadline: the check is undecided."""
    inside = np.array([4.5, 1.5])                  # in the wall: moved within tolerance
    t = _Stream(_wall(extra=[([8.0, 3.0], [9.0, 4.0])]))     # the same wall, a box aside
    used = []
    budget = 1.0
    late = []                                        # fcl checks begun past the deadline
    t0 = time.perf_counter()

    def slow(point):                 # the newest world's first candidate outlasts the budget
        if np.allclose(point, START):
            return True                            # the start's own check
        late.append(time.perf_counter() >= t0 + budget + 0.05)
        while not late[0] and time.perf_counter() < t0 + budget + 0.05:
            pass
        return False

    def attempt(state, planner, left, values):
        ends = resolve_endpoints(planner, START, inside, 3.0, source=Source.SERVICE)
        used[:] = [ends.start, ends.target]
        result = planner.plan(ends.start, ends.target, planner='astar', time_budget=left)
        new = t.s.set_world(t.newest, WorldSource.MAP)
        newest = Planner(t.newest)
        newest.checker.point_free = slow
        t.s.set_prepared(new, newest)
        return result

    done = plan_checked(t.s, t.call, t.task.state, t.task.planner, attempt, budget=budget,
                        same_ends=lambda newest, deadline: same_ends(
                            newest, START, inside, 3.0, used, source=Source.SERVICE,
                            deadline=deadline))
    assert late and not any(late), 'an fcl check of the goal search began past the deadline'
    assert t.call.reruns == 0 and done.reported is done.planned is t.task.state
    assert done.error is None and not path_blocked(PLANNER, done.result.path)
    # The first run's own search is bounded the same way.
    with pytest.raises(PlanningTimeoutError):
        resolve_endpoints(PLANNER, START, inside, 3.0, source=Source.SERVICE,
                          deadline=time.perf_counter() - 1.0)
    ends = resolve_endpoints(PLANNER, START, GOAL, 3.0, source=Source.SERVICE,
                             deadline=time.perf_counter() - 1.0)
    assert_allclose(ends.target, GOAL), 'a free goal needs no search'


def test_a_newer_world_that_moves_a_goal_within_tolerance_changes_the_ends():
    inside = np.array([4.5, 1.5])
    ends = resolve_endpoints(PLANNER, START, inside, 3.0, source=Source.SERVICE)
    used = [ends.start, ends.target]
    assert same_ends(PLANNER, START, inside, 3.0, used, source=Source.SERVICE, deadline=None)
    assert same_ends(PLANNER, START, inside, 3.0, [], source=Source.SERVICE, deadline=None)
    wider = _wall(extra=[([3.0, 1.0], [3.9, 2.0])])      # the cell the goal moved to, filled
    assert not same_ends(Planner(wider), START, inside, 3.0, used, source=Source.SERVICE,
                         deadline=None)
    assert not same_ends(Planner(wider), START, inside, 0.0, used, source=Source.SERVICE,
                         deadline=None), 'refused there: another answer'
