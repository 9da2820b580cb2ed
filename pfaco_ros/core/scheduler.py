"""Which plan runs next: the node's scheduling policy, free of ROS.

The node feeds a :class:`Scheduler` with requests (topic goals, service calls), worlds
and the vehicle's position, and its planner threads (one or more) ask it for
:class:`Task` after :class:`Task`. Everything that decides *what* runs lives here and
is tested without DDS (test/test_scheduler.py); the node only converts messages and
publishes results.

The rules:

* Service calls first, in order of arrival; then the newest topic goal (a newer topic
  goal replaces a waiting one and cancels a running one: preemption). A topic goal
  never cancels a service call.
* Several planner threads run several jobs at once, each on the world prepared when it
  started; every running job has its own cancel flag (:meth:`Job.cancelled`), and
  every rule below that cancels "the running plan" applies to each running job. Flight
  jobs (topic goals and replans) run one at a time, service calls beside them: the
  next flight job starts once the one before is answered (:meth:`finished`), so plans
  are published in the order of their goals and the flight loop sees one plan at a
  time. A preempted plan stops within milliseconds, so the next goal hardly waits.
* A new world is prepared (move graph, components, fcl) before the next plan starts;
  one thread prepares it, the others start no plan meanwhile (nor a service call's
  rerun: :meth:`check_answer` waits for the world being prepared).
  A world that plans exactly like the current one (a map republished unchanged) gets a
  version of its own but reuses the prepared planner and cancels nothing.
* A service call is never cancelled by a new world: its run finishes on the world it
  started on, and its path is then checked (fcl, :func:`path_blocked`, the flight
  loop's check) against the newest prepared world (:meth:`check_answer`). Free there,
  it is the answer, reported for that world; blocked, the call is planned again at
  once on that world by the same thread (never queued behind other calls), with what
  is left of its time budget, at most ``max_world_reruns`` times; past the limit, out
  of time, or when the check does not end within the budget, it is answered on the
  world it was planned on (and says so). A world being prepared when the run ends is
  waited for (within the budget) before the check; one nobody prepares yet is not.
* A flight job (topic goal, replan) is cancelled by a world with other cells (another
  shape, origin or resolution) and runs again on the new world, at most
  ``max_world_reruns`` times per request; after that it finishes on the world it runs
  on. A world with the same cells but other obstacles does not cancel it: it finishes
  on its world (and says which), and the flight loop checks the active plan against
  the new world. A plan therefore never mixes two worlds, and reruns do not pile up
  behind each other while a map streams.
* The flight loop: a topic goal (and, with ``track_service_goals``, a service goal)
  becomes the *active goal*; the vehicle's position comes from :meth:`set_position`.
  The goal is cleared by :meth:`clear`, by a position within its reach tolerance, or by
  a newer goal. While a goal is active, every new world (at most every
  ``monitor_period`` s) is checked against the rest of the active plan from the point
  nearest the vehicle (a MONITOR task, fcl): blocked -> a replan from the vehicle's
  position runs at once, ahead of waiting service calls, and (when it has a warm start)
  without waiting for the flight job it cancelled to unwind: nothing of a cancelled job
  is flown (:meth:`take_plan` refuses its paths); not blocked -> the plan is kept.
  Every ``replan_period`` s (0: never) a periodic replan runs, and its plan replaces
  the active one only if shorter than the rest of it by more than ``switch_threshold``
  (a fraction), so plans do not flicker between equal choices.
  While a plan runs, a second thread takes the PREPARE and MONITOR tasks
  (:meth:`next_side_task`); one world is prepared at a time, and a check waits for the
  newest world to be prepared.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from enum import Enum, StrEnum
import itertools
import os
import threading
import time
from typing import Any, Callable, Deque, NamedTuple, Optional

import numpy as np

from .errors import PlanningTimeoutError
from .planner import Planner
from .polyline import path_length
from .stopping import past, remaining
from .world import World


#: A request is planned again on a newer world at most this many times (a service call
#: whose path the newest world blocks; a flight job cancelled by a world with other
#: cells); after that it is answered on the (immutable) world it ran on, so a stream of
#: worlds faster than a plan cannot starve a request.
MAX_WORLD_RERUNS = 2


class Source(StrEnum):
    """Where a planning request came from (the ``source`` key of a plan status)."""

    TOPIC = 'topic'
    """A goal on the goal_pose topic."""
    SERVICE = 'service'
    """A plan_path call."""
    REPLAN = 'replan'
    """A replan of the active goal by the flight loop."""


class WorldSource(StrEnum):
    """Where a world came from."""

    WORLD_FILE = 'world_file'
    MAP = 'map'
    OBSTACLES = 'obstacles'
    OBSTACLE_MARKERS = 'obstacle_markers'


class CancelReason(StrEnum):
    """Why the running plan was cancelled."""

    WORLD = 'world'
    """A world with other cells arrived: run the request again on it."""
    GOAL = 'goal'
    """A newer topic goal (or a cleared active goal) supersedes it."""
    SHUTDOWN = 'shutdown'
    """The node is stopping."""
    DEACTIVATE = 'deactivate'
    """The node stops taking plans for a while (a managed node deactivated)."""


class Verdict(Enum):
    """What to do with a run that returned (see :meth:`Scheduler.settle`)."""

    FINISH = 'finish'
    """Answer the request with the run's result or error."""
    RERUN = 'rerun'
    """The request was queued again for the newest world: publish nothing."""
    PREEMPTED = 'preempted'
    """Answer with 'preempted by a newer goal'."""
    SHUTDOWN = 'shutdown'
    """Answer with 'the node is shutting down'."""
    DEACTIVATED = 'deactivated'
    """Answer with 'the node was deactivated'."""


class Answer(NamedTuple):
    """What a finished service run answers (see :meth:`Scheduler.check_answer`)."""

    verdict: 'Verdict'
    """FINISH (answer the run's path) or RERUN (plan again on ``state`` at once)."""
    state: 'WorldState'
    """FINISH: the world the answer is reported for (its path is free there); RERUN: the
    newest world, which blocks the path."""
    planner: Optional[Planner]
    """``state``'s prepared planner."""


class FlightEvent(StrEnum):
    """What happened to the active goal (the ``event`` key of a flight status)."""

    ACTIVE = 'active'
    REACHED = 'reached'
    CLEARED = 'cleared'
    REPLACED = 'replaced'
    BLOCKED = 'blocked'
    KEPT = 'kept'
    SWITCHED = 'switched'


class TaskKind(Enum):
    """What the worker is asked to do."""

    PREPARE = 'prepare'
    RUN = 'run'
    MONITOR = 'monitor'


@dataclass(eq=False)
class Job:
    """One planning request.

    ``request`` is the caller's payload (the node keeps its messages there); the
    scheduler never looks inside it.
    """

    id: int
    source: Source
    request: Any
    done: threading.Event = field(default_factory=threading.Event)
    response: Any = None
    reruns: int = 0
    goal: int = 0
    """The active goal's number this job plans for (0: not a flight goal)."""
    periodic: bool = False
    """A periodic replan: its plan must be shorter by ``switch_threshold`` to be taken."""
    stop: threading.Event = field(default_factory=threading.Event)
    """Set when this job's run should stop (see :meth:`cancelled`)."""
    reason: Optional['CancelReason'] = None
    """Why this job's run was cancelled (None while it is not)."""
    config: Any = None
    """What the caller's current run of it plans with (the node's parameters; None before
    its first run); the scheduler never looks inside it."""

    def cancelled(self) -> bool:
        """Return True if this job's run should stop (polled by the colony)."""
        return self.stop.is_set()


@dataclass(frozen=True)
class WorldState:
    """An immutable world, its version and where it came from."""

    version: int
    world: World
    source: WorldSource
    label: str
    """Source as reported, e.g. 'world_file paper_city.yaml' or 'map'."""
    summary: str = ''

    @property
    def key(self) -> str:
        """Name the world in a plan status: ``'<label> (version <n>)'``."""
        return f'{self.label} (version {self.version})'


@dataclass(frozen=True)
class Task:
    """The worker's next step: prepare ``state``, or run ``job`` on it, or monitor.

    For PREPARE, ``planner`` is the prepared planner when ``state`` has the same
    obstacles as the prepared world (nothing to build), else None.
    """

    kind: TaskKind
    state: Optional[WorldState]
    job: Optional[Job] = None
    planner: Optional[Planner] = None
    path: Optional[np.ndarray] = None
    """MONITOR: the rest of the active plan, from the point nearest the vehicle [m]."""
    goal: int = 0
    """MONITOR: the active goal's number."""


@dataclass(frozen=True)
class FlightSettings:
    """The flight loop's settings (node parameters of the same names)."""

    track_service_goals: bool = False
    """A plan_path call also becomes the active goal."""
    monitor_period: float = 0.05
    """New worlds are checked against the active plan at most this often [s]."""
    replan_period: float = 0.0
    """A periodic replan of the active goal runs this often [s]; 0: never."""
    switch_threshold: float = 0.05
    """A periodic replan is taken only if shorter by more than this fraction [-]."""


@dataclass
class ActiveGoal:
    """The goal the vehicle flies to, and the plan it flies."""

    number: int
    request: Any
    """The request that made it active (its payload is the node's)."""
    point: np.ndarray
    """The goal [m], shape (3,) (a 2D world uses x and y)."""
    reach: float
    """The goal counts as reached within this distance [m]."""
    plan: Optional[np.ndarray] = None
    """The active plan [m], shape (N, ndim), or None before the first."""
    plan_version: int = 0
    """Version of the world the active plan was last planned or checked on."""
    warm: Any = None
    """The :class:`~pfaco_ros.core.colony.WarmStart` of the active plan's run, or None."""
    warm_world: Optional[World] = None
    """The world that run planned on."""
    warm_job: int = -1
    """Id of the job whose run ``warm`` is from (-1: none yet); an older job's is refused."""


class Scheduler:
    """Queues, preemption, world versions and reruns; thread-safe.

    Parameters
    ----------
    max_world_reruns : int
        A world with other cells reruns a running request at most this many times.
    clock : callable
        Monotonic time [s] (a parameter so that tests can step it).
    """

    def __init__(self, *, max_world_reruns: int = MAX_WORLD_RERUNS,
                 clock: Callable[[], float] = time.monotonic,
                 replan_request: Callable[[Any, np.ndarray], Any] = lambda r, p: (r, p),
                 flight: FlightSettings = FlightSettings()) -> None:
        self.max_world_reruns = max_world_reruns
        self.clock = clock
        #: Builds the payload of a replan from the active goal's request and the
        #: vehicle's position.
        self.replan_request = replan_request
        self.flight = flight
        self._active: Optional[ActiveGoal] = None
        self._goals = itertools.count(1)
        self._position: Optional[np.ndarray] = None
        self._urgent: Optional[Job] = None
        self._monitor_due: Optional[float] = None
        self._last_check = -np.inf
        self._replan_due: Optional[float] = None
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = threading.Event()
        #: The jobs running now, in the order they started (one per busy thread).
        self._running: list = []
        #: The world a thread is preparing now (no other thread prepares it too).
        self._preparing: Optional[WorldState] = None
        #: The flight job (topic goal or replan) started and not yet answered.
        self._flight_job: Optional[Job] = None
        self._topic_job: Optional[Job] = None
        self._service_jobs: Deque[Job] = deque()
        self._ids = itertools.count(1)
        self._versions = itertools.count(1)
        #: The newest world version :meth:`drop_world` forgot: a preparation of a dropped
        #: world that ends after the drop is ignored.
        self._dropped = 0
        self._world: Optional[WorldState] = None
        self._prepared: Optional[WorldState] = None
        self._planner: Optional[Planner] = None
        self._start: Any = None

    # ------------------------------------------------------------ inputs
    @property
    def start(self) -> Any:
        """Return the last start given to :meth:`set_start` (None before the first)."""
        return self._start

    def set_start(self, start: Any) -> None:
        """Keep ``start`` for the next topic goals."""
        with self._lock:
            self._start = start

    def next_id(self) -> int:
        """Return a fresh plan id."""
        return next(self._ids)

    def submit_goal(self, request: Any, point: Optional[np.ndarray] = None,
                    reach: float = 0.0) -> Optional[Job]:
        """Queue a topic goal; it replaces a waiting one and preempts a running one.

        With ``point`` (the goal [m]) it also becomes the active goal, reached within
        ``reach`` [m]. Returns the job, or None once the scheduler is stopped.
        """
        with self._wake:
            if self._stop.is_set():
                return None
            job = Job(next(self._ids), Source.TOPIC, request)
            if point is not None:
                self._activate_locked(job, point, reach)
            self._topic_job = job
            for running in self._running:
                if running.source is not Source.SERVICE:
                    self._cancel_locked(running, CancelReason.GOAL)
            self._wake.notify_all()
            return job

    def submit_call(self, request: Any, point: Optional[np.ndarray] = None,
                    reach: float = 0.0) -> Job:
        """Queue a service call behind the others; its ``done`` is set when answered.

        With ``point`` it also becomes the active goal (``track_service_goals``).
        """
        job = Job(next(self._ids), Source.SERVICE, request)
        with self._wake:
            if self._stop.is_set():
                job.done.set()
            else:
                if point is not None:
                    self._activate_locked(job, point, reach)
                self._service_jobs.append(job)
                self._wake.notify_all()
        return job

    def set_world(self, world: World, source: WorldSource, label: str = '',
                  summary: str = '') -> WorldState:
        """Make ``world`` the world of the next plans; return its state.

        A world with other cells cancels the running flight job for a rerun (within
        its rerun limit); service calls are checked against it when they finish
        (:meth:`check_answer`); any other world cancels nothing.
        """
        with self._wake:
            old = self._world
            state = WorldState(next(self._versions), world, source, label or str(source),
                               summary)
            self._world = state
            if self._active is not None and self._active.plan is not None:
                self._schedule_monitor_locked()
            if old is None or not old.world.same_geometry(world):
                for running in self._running:
                    if (running.source is not Source.SERVICE
                            and running.reruns < self.max_world_reruns):
                        self._cancel_locked(running, CancelReason.WORLD)
            self._wake.notify_all()
            return state

    def stop(self) -> None:
        """Cancel the running plans and release every waiting request (empty answers)."""
        with self._wake:
            self._stop.set()
            for running in self._running:
                self._cancel_locked(running, CancelReason.SHUTDOWN)
            pending = list(self._service_jobs)
            self._service_jobs.clear()
            self._topic_job = self._urgent = None
            self._wake.notify_all()
        for job in pending:
            job.done.set()

    # ---------------------------------------------------------- accessors
    @property
    def stopped(self) -> bool:
        """Return True once :meth:`stop` was called."""
        return self._stop.is_set()

    @property
    def world(self) -> Optional[WorldState]:
        """Return the newest world (prepared or not)."""
        return self._world

    @property
    def prepared(self) -> Optional[WorldState]:
        """Return the world the next plans run on (None before the first is prepared)."""
        return self._prepared

    @property
    def running(self) -> Optional[Job]:
        """Return the job that runs now (the oldest if several), if any (a snapshot)."""
        running = tuple(self._running)     # a copy: a thread may settle meanwhile
        return running[0] if running else None

    @property
    def running_jobs(self) -> tuple:
        """Return the jobs running now, oldest first (read without the lock: a snapshot)."""
        return tuple(self._running)

    @property
    def waiting_goal(self) -> Optional[Job]:
        """Return the topic goal waiting to run, if any."""
        return self._topic_job

    @property
    def flight_busy(self) -> bool:
        """Return True while the flight loop has work under way or due.

        A flight job (topic goal or replan) started and not answered, a blocked plan's
        replan waiting, or, while a goal is active, a world not yet prepared or a check
        due: work whose latency the vehicle sees, which chores (the world's markers)
        must not share the interpreter and the cores with.
        """
        with self._lock:
            return (self._flight_job is not None or self._urgent is not None
                    or (self._active is not None
                        and (self._world is not self._prepared
                             or self._monitor_due is not None)))

    def cancelled(self, job: Optional[Job] = None) -> bool:
        """Return True if ``job``'s run (default: any running job) should stop."""
        if job is not None:
            return job.cancelled()
        return any(j.cancelled() for j in self._running)

    # ------------------------------------------------------------ worker
    def _has_work_locked(self) -> bool:
        if self._preparing is not None:   # another thread prepares: the next plan waits
            return False
        unprepared = self._world is not None and self._world is not self._prepared
        due = self._due_locked()
        flight = ((self._flight_job is None and self._topic_job is not None)
                  or (self._urgent is not None and self._urgent_may_start_locked()))
        return bool(self._service_jobs or flight or unprepared
                    or (due is not None and due <= self.clock()))

    def _due_locked(self) -> Optional[float]:
        """Return when the next flight-loop task (monitor or replan) is due, or None."""
        # A check waits for the newest world to be prepared (set_prepared wakes it).
        monitor = self._monitor_due if self._world is self._prepared else None
        dues = [t for t in (monitor, self._replan_due) if t is not None]
        return min(dues) if dues else None

    def next_task(self, timeout: Optional[float] = None) -> Optional[Task]:
        """Block until there is work; return it, or None when stopped (or timed out).

        Order: a newer world is prepared first; then a due plan check (MONITOR), an
        urgent replan (the active plan is blocked), service calls, the topic goal or
        periodic replan.
        """
        with self._wake:
            deadline = None if timeout is None else self.clock() + timeout
            while True:
                while not self._stop.is_set() and not self._has_work_locked():
                    now = self.clock()
                    if deadline is not None and deadline <= now:
                        return None
                    waits = [t - now for t in (deadline, self._due_locked()) if t is not None]
                    self._wake.wait(max(min(waits), 0.0) if waits else None)
                if self._stop.is_set():
                    return None
                task = self._take_task_locked()
                if task is not None:
                    return task

    def _take_task_locked(self) -> Optional[Task]:
        """Return the next task, or None if a due flight-loop step needed no work."""
        task = self._prepare_task_locked() or self._monitor_task_locked()
        if task is not None:
            return task
        now = self.clock()
        active = self._active
        if self._replan_due is not None and self._replan_due <= now:
            self._replan_due = None
            if active is not None and self._position is not None:
                if self._topic_job is None and self._urgent is None:
                    self._topic_job = self._replan_job_locked(active, periodic=True)
                else:                         # another plan of this goal comes first
                    self._replan_due = self._next_replan_locked()
        free = self._flight_job is None       # no other flight job unanswered
        if self._urgent is not None and self._urgent_may_start_locked():
            job, self._urgent = self._urgent, None
        elif self._service_jobs:
            job = self._service_jobs.popleft()
        elif self._topic_job is not None and free:
            job, self._topic_job = self._topic_job, None
        else:
            return None
        if job.source is not Source.SERVICE:
            self._flight_job = job
        self._running.append(job)
        job.stop.clear()
        job.reason = None
        self._wake.notify_all()               # the flight loop's watch: a plan runs
        return Task(TaskKind.RUN, self._prepared, job, self._planner)

    def _urgent_may_start_locked(self) -> bool:
        """Return True if a blocked plan's replan may start now.

        It does not wait for the flight job the block cancelled to unwind (the end of
        its iteration, its endpoint join, its answer: 5-90 ms on depot under load):
        nothing of that job is flown any more (:meth:`take_plan`), and the replan warm
        starts from the active plan's run. Without such a warm start (the goal's first
        run was cancelled) it waits for what the cancelled run learned
        (:meth:`keep_warm`): a cold replan's first path comes later than that wait. A
        job cancelled for any other reason (a world with other cells reruns it) is
        waited for.
        """
        job = self._flight_job
        return job is None or (job.stop.is_set() and job.reason is CancelReason.GOAL
                               and self._active is not None
                               and self._active.warm is not None)

    def _prepare_task_locked(self) -> Optional[Task]:
        state = self._world
        if state is None or state is self._prepared or self._preparing is not None:
            return None
        # Unchanged obstacles: the prepared planner serves the new version too.
        reuse = (self._planner if self._prepared is not None
                 and self._prepared.world.same_obstacles(state.world) else None)
        self._preparing = state
        return Task(TaskKind.PREPARE, state, planner=reuse)

    def _monitor_task_locked(self) -> Optional[Task]:
        now = self.clock()
        if (self._monitor_due is None or self._monitor_due > now
                or self._world is not self._prepared):     # check the newest world only
            return None
        self._monitor_due = None
        active = self._active
        if active is None or active.plan is None or self._planner is None:
            return None
        self._last_check = now
        ahead = (active.plan if self._position is None
                 else remaining_path(active.plan, self._position))
        return Task(TaskKind.MONITOR, self._prepared, planner=self._planner, path=ahead,
                    goal=active.number)

    def side_task(self) -> Optional[Task]:
        """Return a PREPARE or MONITOR task to run beside a running plan, or None.

        While a plan runs (any plan: a long service call too), a new world must still
        be checked against the active goal's plan at once (:meth:`next_side_task`
        waits for one). None when no goal is flown (then a new world waits for the end
        of the run, as before).
        """
        with self._lock:
            return self._side_task_locked()

    def _side_task_locked(self) -> Optional[Task]:
        active = self._active
        if self._stop.is_set() or active is None or active.plan is None:
            return None
        return self._prepare_task_locked() or self._monitor_task_locked()

    def next_side_task(self, timeout: Optional[float] = None) -> Optional[Task]:
        """Block until a plan runs and a side task is due; return it (None once stopped).

        The flight loop's watch thread calls this: a new world is prepared and checked
        against the flown plan while the planner thread is busy with any part of a run
        (an iteration, the smoother), not only between two iterations. When no plan runs,
        the planner thread takes these tasks from :meth:`next_task` itself. ``timeout``
        [s] (None: none): return None after it too.
        """
        with self._wake:
            end = None if timeout is None else self.clock() + timeout
            while not self._stop.is_set():
                task = self._side_task_locked() if self._running else None
                if task is not None:
                    return task
                now = self.clock()
                if end is not None and now >= end:
                    return None
                due = self._monitor_due if self._running else None
                waits = [t - now for t in (due, end) if t is not None]
                self._wake.wait(max(min(waits), 1e-3) if waits else None)
            return None

    def set_prepared(self, state: WorldState, planner: Optional[Planner]) -> bool:
        """Record that ``state`` is prepared (``planner`` None: it could not be).

        Returns
        -------
        bool
            False if ``state`` was dropped (:meth:`drop_world`) since it was set: its
            preparation ended after a cleanup, and it is ignored (the node must not plan
            on it, nor draw it, after reconfiguring).
        """
        with self._wake:
            if state.version <= self._dropped:
                return False
            self._prepared, self._planner = state, planner
            if self._preparing is state:
                self._preparing = None
            self._wake.notify_all()          # the other threads may start plans again
            return True

    def check_answer(self, job: Job, state: WorldState, planner: Optional[Planner],
                     path: np.ndarray, *, deadline: Optional[float] = None,
                     same_ends: Optional[Callable[[Planner, Optional[float]], bool]] = None
                     ) -> Answer:
        """Check a service run's path, planned on ``state``, against the newest world.

        ``planner`` is the one the run used, ``path`` [m] its answer, ``deadline``
        (``time.perf_counter`` [s], None: no limit) the end of the call's time budget,
        which bounds the check. A world another thread is preparing when the check
        starts is waited for first (within the deadline): one thread prepares a new
        world and the others start no plan meanwhile, so a rerun never starts on a world
        that is already stale (it would spend a second rerun). Returns FINISH on the
        newest prepared world if the path is free there; RERUN on it if it is blocked
        there (the job gets a new plan id and counts a rerun; it stays running, for the
        caller to plan again at once); FINISH on ``state`` when nothing newer is
        prepared, for any other job, past ``max_world_reruns``, out of time or when the
        check does not end by the deadline. A world that reuses ``planner`` (the same
        obstacles) needs no check. ``same_ends(newest planner, deadline)``, optional, says
        whether the run would plan between the same start and goal there (its default
        start, the goal moved within tolerance): if not, the path counts as blocked; it
        is bounded by the same deadline (past it: ``PlanningTimeoutError``, undecided).
        """
        if job.source is Source.SERVICE and not self._await_preparation(job, deadline):
            return Answer(Verdict.FINISH, state, planner)   # out of time while waiting
        with self._lock:
            newest, ready = self._prepared, self._planner
        if (job.source is not Source.SERVICE or newest is None or newest is state
                or ready is None or job.cancelled()):
            return Answer(Verdict.FINISH, state, planner)
        if ready is not planner:
            try:
                blocked = (path_blocked(ready, path, deadline)
                           or (same_ends is not None and not same_ends(ready, deadline)))
            except PlanningTimeoutError:          # undecided within the budget
                return Answer(Verdict.FINISH, state, planner)
            if blocked:
                with self._lock:
                    if (past(deadline) or job.reruns >= self.max_world_reruns
                            or job.cancelled() or self._stop.is_set()):
                        return Answer(Verdict.FINISH, state, planner)
                    self._count_rerun_locked(job)
                    return Answer(Verdict.RERUN, newest, ready)
        return Answer(Verdict.FINISH, newest, ready)

    def _await_preparation(self, job: Job, deadline: Optional[float]) -> bool:
        """Wait until the world being prepared now (if any) is; False if the deadline passed.

        Only the preparation under way when called is waited for, so a world stream that
        keeps a thread preparing cannot hold a call without a deadline forever.
        """
        with self._wake:
            pending = self._preparing
            while (pending is not None and self._preparing is pending
                   and not self._stop.is_set() and not job.cancelled()):
                if past(deadline):
                    return False
                # Short waits: a cancel (shutdown, deactivation) does not notify.
                self._wake.wait(0.05 if deadline is None else min(remaining(deadline), 0.05))
        return True

    def _count_rerun_locked(self, job: Job) -> None:
        """Give a job that runs again its new plan id and count the rerun."""
        job.id = next(self._ids)
        job.reruns += 1

    def settle(self, job: Job) -> Verdict:
        """Decide what a returned run means: answer it, or queue it again.

        A flight job cancelled by a world with other cells is queued again (unless a
        newer topic goal waits) under a new plan id, so that its convergence samples do
        not mix with the cancelled run's. A flight job that publishes no plan (any
        verdict but FINISH) lets the next flight job start at once; one that finishes
        does so at :meth:`finished`.
        """
        with self._wake:
            reason = job.reason if job.stop.is_set() else None
            self._forget_locked(job)
            if reason is not None and self._flight_job is job:
                self._flight_job = None        # nothing of it is published: next goal
                self._wake.notify_all()
            if reason is CancelReason.WORLD and not self._stop.is_set():
                # Only flight jobs are cancelled for a world (service calls never are).
                if self._topic_job is None:
                    self._count_rerun_locked(job)
                    if job.source is Source.REPLAN and not job.periodic:
                        self._urgent = job
                    else:
                        self._topic_job = job
                    return Verdict.RERUN
                reason = CancelReason.GOAL  # a newer topic goal waits: superseded
        if reason is CancelReason.GOAL:
            return Verdict.PREEMPTED
        if reason is CancelReason.SHUTDOWN:
            return Verdict.SHUTDOWN
        if reason is CancelReason.DEACTIVATE:
            return Verdict.DEACTIVATED
        return Verdict.FINISH

    def release(self, task: Task) -> None:
        """Forget ``task`` after a failure that skipped :meth:`settle` or :meth:`set_prepared`.

        A world whose preparation failed counts as prepared without a planner (plans
        answer NO_MAP until the next world), so that it is not prepared again forever.
        """
        with self._wake:
            if task.job is not None:
                self._forget_locked(task.job)
                if self._flight_job is task.job:
                    self._flight_job = None
            if task.kind is TaskKind.PREPARE and self._preparing is task.state:
                self._prepared, self._planner, self._preparing = task.state, None, None
            self._wake.notify_all()

    def finished(self, job: Job) -> None:
        """Record that ``job`` is answered (or queued again): the next flight job may start."""
        with self._wake:
            if self._flight_job is job:
                self._flight_job = None
                self._wake.notify_all()

    def _forget_locked(self, job: Job) -> None:
        if job in self._running:
            self._running.remove(job)

    def drop_world(self) -> None:
        """Forget the world, its planner, the last start and the active goal.

        The next :meth:`set_world` starts afresh (a managed node's cleanup).
        """
        with self._wake:
            self._clear_locked()
            if self._world is not None:       # the newest version given out
                self._dropped = self._world.version
            self._world = self._prepared = self._planner = self._start = None
            self._preparing = None

    def cancel_running(self, reason: CancelReason) -> None:
        """Cancel every running plan for ``reason``."""
        with self._lock:
            for running in self._running:
                self._cancel_locked(running, reason)

    @staticmethod
    def _cancel_locked(job: Job, reason: CancelReason) -> None:
        if job.reason is None or reason is CancelReason.SHUTDOWN:
            job.reason = reason
        job.stop.set()

    # ------------------------------------------------------- the flight loop
    @property
    def active(self) -> Optional[ActiveGoal]:
        """Return the active goal (None when there is none)."""
        return self._active

    @property
    def position(self) -> Optional[np.ndarray]:
        """Return the vehicle's last position [m], shape (3,), or None."""
        return self._position

    def configure_flight(self, flight: FlightSettings) -> None:
        """Use new flight-loop settings from the next decision on."""
        with self._wake:
            self.flight = flight
            if self._active is not None and self._active.plan is not None:
                self._replan_due = self._next_replan_locked()
            self._wake.notify_all()

    def _activate_locked(self, job: Job, point: np.ndarray, reach: float) -> None:
        """Make ``job``'s goal the active goal (replacing any other)."""
        self._active = ActiveGoal(next(self._goals), job.request,
                                  np.asarray(point, dtype=float), float(reach))
        job.goal = self._active.number
        self._monitor_due = self._replan_due = None
        self._urgent = None

    def clear(self) -> Optional[ActiveGoal]:
        """Clear the active goal and cancel its plans; return it (None if there was none)."""
        with self._wake:
            return self._clear_locked()

    def _clear_locked(self) -> Optional[ActiveGoal]:
        old, self._active = self._active, None
        if old is None:
            return None
        self._monitor_due = self._replan_due = None
        self._urgent = None
        if self._topic_job is not None and self._topic_job.goal == old.number:
            self._topic_job = None
        for running in self._running:
            if running.goal == old.number:
                self._cancel_locked(running, CancelReason.GOAL)
        return old

    def reach(self, tolerance: float) -> float:
        """Return the distance [m] within which a goal submitted now counts as reached.

        ``tolerance`` [m], but at least half a cell of the prepared world, so that a goal
        with tolerance 0 is reached by a position in its cell.
        """
        prepared = self._prepared
        half_cell = 0.5 * prepared.world.resolution if prepared is not None else 0.0
        return max(tolerance, half_cell)

    def set_position(self, position: np.ndarray) -> Optional[ActiveGoal]:
        """Record the vehicle's position [m]; return the active goal if this reached it."""
        p = np.asarray(position, dtype=float)
        with self._wake:
            self._position = p
            active = self._active
            if active is None:
                return None
            n = self._prepared.world.ndim if self._prepared is not None else len(p)
            # The half-cell floor of the world prepared now: a goal that came before the
            # world was prepared got none.
            if float(np.linalg.norm(p[:n] - active.point[:n])) <= self.reach(active.reach):
                return self._clear_locked()
            return None

    def warm_start(self, job: Job, world: World) -> Any:
        """Return the warm start for a replan of the active goal on ``world``, or None.

        Only replans get one, and only on a world with the same cells as the run that
        made the active plan (pheromone is per cell).
        """
        with self._lock:
            active = self._active
            if (job.source is not Source.REPLAN or active is None
                    or job.goal != active.number or active.warm_world is None
                    or not active.warm_world.same_geometry(world)):
                return None
            return active.warm

    def take_plan(self, job: Job, path: np.ndarray, version: int, warm: Any = None,
                  world: Optional[World] = None) -> Optional[FlightEvent]:
        """Offer a job's new plan to the flight loop; return what it did with it.

        Returns None if the job is not for the active goal (the plan is answered as
        usual), :attr:`FlightEvent.SWITCHED` (the plan is now the active plan: publish
        it) or :attr:`FlightEvent.KEPT` (do not publish it: a periodic replan not
        shorter by ``switch_threshold``, or a job already cancelled, whose replacement
        may be running).
        """
        with self._wake:
            active = self._active
            if active is None or job.goal != active.number:
                return None
            if job.stop.is_set():
                return FlightEvent.KEPT
            if job.periodic and active.plan is not None and self._position is not None:
                ahead = path_length(remaining_path(active.plan, self._position))
                if path_length(path) >= (1.0 - self.flight.switch_threshold) * ahead:
                    self._replan_due = self._next_replan_locked()
                    return FlightEvent.KEPT
            active.plan, active.plan_version = np.asarray(path, dtype=float), version
            if warm is not None:                      # an anytime path keeps the last one
                active.warm, active.warm_world, active.warm_job = warm, world, job.id
            self._replan_due = self._next_replan_locked()
            if self._world is not None and self._world.version != version:
                self._schedule_monitor_locked()       # planned on a world already replaced
            self._wake.notify_all()
            return FlightEvent.SWITCHED

    def keep_warm(self, job: Job, warm: Any, world: World) -> None:
        """Keep what a cancelled run of the active goal learned, for its next replan.

        A run preempted because its plan became blocked still found paths (its anytime
        paths may be flown): the replan that supersedes it starts from its pheromone
        and best path rather than from an older run's.
        """
        with self._lock:
            active = self._active
            # Not once a replan that superseded it runs, nor once it has finished (the
            # cancelled job may unwind after its replacement): the newer warm start wins.
            if (warm is not None and active is not None and job.goal == active.number
                    and self._flight_job in (None, job) and job.id >= active.warm_job):
                active.warm, active.warm_world, active.warm_job = warm, world, job.id

    def monitor(self, task: Task) -> FlightEvent:
        """Run a MONITOR task: check the rest of the plan; on a collision, queue a replan.

        Returns :attr:`FlightEvent.BLOCKED` (a replan from the vehicle's position is
        queued ahead of everything else) or :attr:`FlightEvent.KEPT`.
        """
        blocked = path_blocked(task.planner, task.path)
        with self._wake:
            active = self._active
            if active is None or active.number != task.goal:
                return FlightEvent.KEPT                # cleared meanwhile
            if not blocked:
                active.plan_version = task.state.version
                return FlightEvent.KEPT
            if self._position is not None:
                self._urgent = self._replan_job_locked(active, periodic=False)
                if self._topic_job is not None and self._topic_job.goal == active.number:
                    self._topic_job = None             # the urgent replan supersedes it
                for running in self._running:
                    if running.goal == active.number and running.source is not Source.SERVICE:
                        self._cancel_locked(running, CancelReason.GOAL)
            else:                                     # no position: plan from the start
                self._urgent = Job(next(self._ids), Source.REPLAN, active.request,
                                   goal=active.number)
            self._wake.notify_all()
            return FlightEvent.BLOCKED

    def _replan_job_locked(self, active: ActiveGoal, *, periodic: bool) -> Job:
        return Job(next(self._ids), Source.REPLAN,
                   self.replan_request(active.request, self._position), goal=active.number,
                   periodic=periodic)

    def _schedule_monitor_locked(self) -> None:
        due = max(self.clock(), self._last_check + self.flight.monitor_period)
        if self._monitor_due is None or due < self._monitor_due:
            self._monitor_due = due

    def _next_replan_locked(self) -> Optional[float]:
        period = self.flight.replan_period
        return self.clock() + period if period > 0 else None


def usable_cores() -> int:
    """Return the CPU cores this process may run on (its affinity mask), at least 1."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:          # no affinity masks on this platform
        return max(os.cpu_count() or 1, 1)


def path_blocked(planner: Planner, path: np.ndarray, deadline: Optional[float] = None) -> bool:
    """Return True if ``path`` [m] leaves the world or touches an obstacle (fcl).

    ``deadline`` (``time.perf_counter`` [s]), optional, bounds the check: past it the
    check stops with :class:`~pfaco_ros.core.errors.PlanningTimeoutError` (undecided).
    """
    path = np.asarray(path, dtype=float)
    return (path.ndim != 2 or path.shape[1] != planner.world.ndim
            or not planner.checker.path_free(path, deadline))


def remaining_path(path: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Return the part of ``path`` still ahead of a vehicle at ``position``.

    Parameters
    ----------
    path : ndarray, shape (N, ndim)
        The plan's waypoints [m].
    position : ndarray, shape (ndim,)
        The vehicle [m].

    Returns
    -------
    ndarray, shape (K, ndim)
        The point of ``path`` nearest to ``position`` (on any segment), then the
        waypoints after it (never a repeated point); ``path`` itself if it has fewer
        than two points.
    """
    path = np.asarray(path, dtype=float)
    if len(path) < 2:
        return path
    p = np.asarray(position, dtype=float)[:path.shape[1]]
    a, b = path[:-1], path[1:]
    d = b - a
    dd = np.einsum('ij,ij->i', d, d)
    t = np.where(dd > 0.0, np.einsum('ij,ij->i', p - a, d) / np.where(dd > 0.0, dd, 1.0),
                 0.0)
    t = np.clip(t, 0.0, 1.0)
    near = a + t[:, None] * d
    k = int(np.argmin(np.linalg.norm(near - p, axis=1)))
    if t[k] >= 1.0:                     # nearest to a waypoint: start there
        return path[k + 1:]
    return np.vstack([near[k], path[k + 1:]])
