"""A job's endpoints, status values, verdicts and anytime rate limit, without DDS."""

import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros.core.errors import GoalOccupiedError, InvalidPoseError, StartOccupiedError
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.runner import (AnytimeGate, failure_text, format_point, job_values,
                                   resolve_endpoints, verdict_error)
from pfaco_ros.core.scheduler import Job, Source, Verdict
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
