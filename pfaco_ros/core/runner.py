"""What one planning job does between the scheduler and the planner (ROS-free).

The node converts a request's messages to core points and hands them here; this module
resolves the start, the goal within its tolerance and the replan leg
(:func:`resolve_endpoints`), says whether a newer world would move them
(:func:`same_ends`), runs a job until its answer holds in the newest world it
was checked on (:func:`plan_checked`), names the key-values that tie a status to its
request (:func:`job_values`), turns the scheduler's verdict on a returned run into the
answer's error (:func:`verdict_error`), rate-limits anytime paths (:class:`AnytimeGate`)
and words the log lines of a plan. The node only publishes what it is given.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import time
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from .errors import PlanningCancelledError, PlanningError, PlanningTimeoutError
from .goal_tolerance import resolve_goal, resolve_start
from .planner import Planner
from .result import PlanResult
from .scheduler import Job, Scheduler, Source, Verdict, WorldState
from .stopping import budget_left, deadline_in

#: The answer's error for each verdict that ends a run without its own result.
_VERDICT_ERRORS = {
    Verdict.PREEMPTED: 'preempted by a newer goal',
    Verdict.SHUTDOWN: 'the node is shutting down',
    Verdict.DEACTIVATED: 'the node was deactivated (lifecycle)',
}


@dataclass
class Endpoints:
    """Where a job plans from and to, and what a status says about it."""

    start: np.ndarray
    """The start the colony uses [m] (the snapped vehicle position for a replan)."""
    target: np.ndarray
    """The goal the colony uses [m] (moved to a free cell within tolerance)."""
    leg: Optional[np.ndarray]
    """Points from the vehicle to ``start`` to put before the path (replans), or None."""
    values: Dict[str, object] = field(default_factory=dict)
    """Status key-values: ``start``, ``goal`` and, if the goal moved, ``goal_moved_m``
    and ``goal_used``."""


def format_point(point: Sequence[float]) -> str:
    """Format a point [m] the way diagnostics report it: '1.000 2.000 3.000'."""
    return ' '.join(f'{float(v):.3f}' for v in point)


def resolve_endpoints(planner: Planner, start: np.ndarray, goal: np.ndarray,
                      tolerance: float, *, source: Source,
                      values: Optional[Dict[str, object]] = None,
                      deadline: Optional[float] = None) -> Endpoints:
    """Return the start and goal a job plans between; raise the core's domain errors.

    A replan starts from the vehicle, which may graze an inflated cell: the nearest free
    cell within two cells is used and the leg to it is kept. The goal moves to the
    nearest usable free cell within ``tolerance`` [m] (finite, >= 0: checked by
    :func:`resolve_goal`). ``values`` (the status key-values, also returned as
    ``Endpoints.values``) is filled as the checks pass, so that a failure's status still
    says where the job planned from and to. ``deadline`` (``time.perf_counter`` [s],
    None: none) is the plan's: a search for a free start or goal still under way then
    stops with ``PlanningTimeoutError``.
    """
    values = {} if values is None else values
    values['start'], values['goal'] = format_point(start), format_point(goal)
    leg = None
    if source is Source.REPLAN:      # a vehicle mid-flight: maybe in a grazed cell
        start, leg = resolve_start(planner, start, 2.0 * planner.world.resolution,
                                   deadline=deadline)
    target, moved = resolve_goal(planner, start, goal, tolerance, deadline=deadline)
    if moved > 0.0:
        values['goal_moved_m'] = f'{moved:.4f}'
        values['goal_used'] = format_point(target)
    return Endpoints(start=start, target=target, leg=leg, values=values)


def same_ends(planner: Planner, start: np.ndarray, goal: np.ndarray, tolerance: float,
              used: Sequence[np.ndarray], *, source: Source,
              deadline: Optional[float]) -> bool:
    """Return True if a job would plan between the ends it ``used`` on ``planner``'s world.

    ``start``, ``goal`` [m] and ``tolerance`` [m] are the request's (the start the world's
    default one if the request has none), ``used`` the start and goal [m] its last run
    planned between (empty: no run yet, True). A start or goal that the newer world
    moves (the goal moved within tolerance elsewhere) or refuses gives False: the path
    answers another question there. ``deadline`` (``time.perf_counter`` [s], None: no
    limit; required, as the call's budget bounds this check like any other step): the
    search for a free goal is still under way then -> ``PlanningTimeoutError``
    (undecided).
    """
    if not used:
        return True
    try:
        ends = resolve_endpoints(planner, start, goal, tolerance, source=source,
                                 deadline=deadline)
    except PlanningTimeoutError:
        raise
    except PlanningError:            # e.g. the goal is occupied there
        return False
    return (len(ends.start) == len(used[0]) and np.allclose(ends.start, used[0])
            and np.allclose(ends.target, used[1]))


@dataclass(frozen=True)
class Answered:
    """What the runs of one job came to (see :func:`plan_checked`)."""

    result: Optional[PlanResult]
    """The last run's result, or None if it failed."""
    error: Optional[PlanningError]
    """Why the last run failed, or None."""
    planned: Optional[WorldState]
    """The world the last run planned on."""
    reported: Optional[WorldState]
    """The world the answer is reported for: ``result.path`` is free there (fcl)."""
    values: Dict[str, object] = field(default_factory=dict)
    """The status key-values the answered run filled (its plan id, world, start, ...)."""
    blocked_in: Optional[WorldState] = None
    """The newest world, which blocks ``result.path``, when a rerun on it found no path
    in what was left of the budget and the run before is the answer (else None)."""


def plan_checked(scheduler: Scheduler, job: Job, state: Optional[WorldState],
                 planner: Optional[Planner],
                 attempt: Callable[[Optional[WorldState], Optional[Planner], float,
                                    Dict[str, object]], PlanResult],
                 *, budget: float,
                 rerun: Optional[Callable[[int, WorldState], None]] = None,
                 same_ends: Optional[Callable[[Planner, Optional[float]], bool]] = None
                 ) -> Answered:
    """Run ``job``; plan a service answer again on the newest world if it blocks it.

    ``attempt(state, planner, time_budget, values)`` runs the job once on ``state``
    within ``time_budget`` [s] (0: no limit) and returns its result or raises the core's
    :class:`PlanningError`; it fills ``values``, a fresh dict for each run, with that
    run's status key-values, which the answer keeps (``Answered.values``), so that a
    status never mixes one run's path with another run's plan id or world. ``budget``
    [s] (``max_planning_time``, 0: no limit) bounds the whole job from now: every run
    (its smoothing included), every check against a newer world
    (:meth:`Scheduler.check_answer`) and every rerun get what is left of it, so a world
    stream cannot make a call outlive its budget. A rerun runs at once on this thread,
    never behind other requests; ``rerun(old_plan_id, world)`` is told before each one;
    ``same_ends(newest planner, deadline)`` goes to :meth:`Scheduler.check_answer` (a
    newest world that would give the last run another start or goal blocks its answer;
    see :func:`same_ends`). A rerun that finds no path in
    what is left of the budget (``PlanningTimeoutError``) leaves the run before it as the
    answer, on its world and with its values, and names the world that blocks it
    (``Answered.blocked_in``).
    """
    deadline = deadline_in(budget)
    before: Optional[Answered] = None          # the run a rerun replaces
    while True:
        left = budget_left(deadline)
        values: Dict[str, object] = {}
        try:
            result = attempt(state, planner, left, values)
        except PlanningTimeoutError as exc:
            if before is not None:              # its path, blocked in the rerun's world
                return replace(before, blocked_in=state)
            return Answered(None, exc, state, state, values)
        except PlanningError as exc:
            return Answered(None, exc, state, state, values)
        plan_id = job.id                      # a rerun gets a new one
        answer = scheduler.check_answer(job, state, planner, result.path, deadline=deadline,
                                        same_ends=same_ends)
        if answer.verdict is not Verdict.RERUN:
            return Answered(result, None, state, answer.state, values)
        before = Answered(result, None, state, state, values)
        if rerun is not None:
            rerun(plan_id, answer.state)
        state, planner = answer.state, answer.planner


def job_values(job: Job, *, planner: str, goal_stamp: str,
               received: str) -> Dict[str, object]:
    """Return the key-values that tie a plan status to its request."""
    values: Dict[str, object] = {'plan_id': job.id, 'source': job.source, 'planner': planner,
                                 'goal_stamp': goal_stamp, 'goal_received': received,
                                 'world_reruns': job.reruns}
    if job.goal:
        values['flight_goal'] = job.goal
    return values


def verdict_error(verdict: Verdict) -> Optional[PlanningCancelledError]:
    """Return the error that answers a run the scheduler ended, or None to keep its own."""
    text = _VERDICT_ERRORS.get(verdict)
    return PlanningCancelledError(text) if text is not None else None


class AnytimeGate:
    """Rate-limit the anytime paths of one run: the first, then at most one per period.

    A path that passes is what the vehicle flies (the node publishes it on ``plan``);
    a replan's leg from the vehicle is put in front of it.
    """

    def __init__(self, period: float, leg: Optional[np.ndarray] = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._period = period
        self._leg = leg
        self._clock = clock
        self._t0 = clock()
        self._sent: List[float] = []

    def offer(self, path: np.ndarray, repaired: bool = False):
        """Return ``(path, kind, elapsed [s])`` to publish, or None if it comes too soon.

        ``kind`` is 'repaired' (a warm replan's repaired previous path, always first),
        'first' or 'improvement'.
        """
        if self._leg is not None:
            path = np.vstack([self._leg, path])
        now = self._clock()
        if self._sent and now - self._sent[-1] < self._period:
            return None
        kind = 'repaired' if repaired else 'improvement' if self._sent else 'first'
        self._sent.append(now)
        return path, kind, now - self._t0


def plan_text(job: Job, result: PlanResult) -> str:
    """Return the log line of a finished plan."""
    return (f'plan {job.id} ({job.source}): {result.length:.3f} m, {len(result.path)} '
            f'poses, {result.iterations} iterations, convergence iteration '
            f'{result.convergence_iteration()}, {result.planning_time:.3f} s'
            + (f' (stopped by {result.stopped_by})' if result.stopped_by else ''))


def failure_text(job: Job, error: PlanningError) -> str:
    """Return the log line of a plan that failed."""
    return f'plan {job.id} ({job.source}) failed: {error.code}: {error}'
