"""Which plan runs next: the node's scheduling policy, free of ROS.

The node feeds a :class:`Scheduler` with requests (topic goals, service calls), worlds
and the vehicle's position, and one worker thread asks it for :class:`Task` after
:class:`Task`. Everything that decides *what* runs lives here and is tested without DDS
(test/test_scheduler.py); the node only converts messages and publishes results.

The rules:

* Service calls first, in order of arrival; then the newest topic goal (a newer topic
  goal replaces a waiting one and cancels a running one: preemption). A topic goal
  never cancels a service call.
* A new world is prepared (move graph, components, fcl) before the next plan starts.
  A world that plans exactly like the current one (a map republished unchanged) gets a
  version of its own but reuses the prepared planner and cancels nothing. A world
  with other cells (another shape, origin or resolution) cancels the running plan,
  which runs again on the new world, at most ``max_world_reruns`` times per request;
  after that it finishes on the world it runs on. A world with the same cells but
  other obstacles does not cancel the running plan: it finishes on its world (and
  says which), and the flight loop checks the active plan against the new world. A
  plan therefore never mixes two worlds, and reruns of queued requests do not pile
  up behind each other while a map streams.
* The flight loop (:class:`FlightLoop`): the active goal, its plan, plan monitoring on
  new worlds and periodic replans; see that class.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from enum import Enum, StrEnum
import itertools
import threading
import time
from typing import Any, Callable, Deque, Optional

import numpy as np

from .planner import Planner
from .world import World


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


class Scheduler:
    """Queues, preemption, world versions and reruns; thread-safe.

    Parameters
    ----------
    max_world_reruns : int
        A world with other cells reruns a running request at most this many times.
    clock : callable
        Monotonic time [s] (a parameter so that tests can step it).
    """

    def __init__(self, *, max_world_reruns: int = 2,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.max_world_reruns = max_world_reruns
        self.clock = clock
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._cancel = threading.Event()
        self._reason: Optional[CancelReason] = None
        self._current: Optional[Job] = None
        self._topic_job: Optional[Job] = None
        self._service_jobs: Deque[Job] = deque()
        self._ids = itertools.count(1)
        self._versions = itertools.count(1)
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

    def submit_goal(self, request: Any, source: Source = Source.TOPIC) -> Optional[Job]:
        """Queue a topic goal; it replaces a waiting one and preempts a running one.

        Returns the job, or None once the scheduler is stopped.
        """
        with self._wake:
            if self._stop.is_set():
                return None
            job = Job(next(self._ids), source, request)
            self._topic_job = job
            if self._current is not None and self._current.source is not Source.SERVICE:
                self._cancel_locked(CancelReason.GOAL)
            self._wake.notify_all()
            return job

    def submit_call(self, request: Any) -> Job:
        """Queue a service call behind the others; its ``done`` is set when answered."""
        job = Job(next(self._ids), Source.SERVICE, request)
        with self._wake:
            if self._stop.is_set():
                job.done.set()
            else:
                self._service_jobs.append(job)
                self._wake.notify_all()
        return job

    def set_world(self, world: World, source: WorldSource, label: str = '',
                  summary: str = '') -> WorldState:
        """Make ``world`` the world of the next plans; return its state.

        A world with other cells cancels the running plan for a rerun (within the
        request's rerun limit); any other world cancels nothing.
        """
        with self._wake:
            old = self._world
            state = WorldState(next(self._versions), world, source, label or str(source),
                               summary)
            self._world = state
            running = self._current
            if (running is not None and running.reruns < self.max_world_reruns
                    and (old is None or not old.world.same_geometry(world))):
                self._cancel_locked(CancelReason.WORLD)
            self._wake.notify_all()
            return state

    def stop(self) -> None:
        """Cancel the running plan and release every waiting request (empty answers)."""
        with self._wake:
            self._stop.set()
            self._cancel_locked(CancelReason.SHUTDOWN)
            pending = list(self._service_jobs)
            self._service_jobs.clear()
            self._topic_job = None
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
    def waiting_goal(self) -> Optional[Job]:
        """Return the topic goal waiting to run, if any."""
        return self._topic_job

    def cancelled(self) -> bool:
        """Return True if the running plan should stop (polled by the colony)."""
        return self._cancel.is_set()

    # ------------------------------------------------------------ worker
    def _has_work_locked(self) -> bool:
        unprepared = self._world is not None and self._world is not self._prepared
        return bool(self._service_jobs or self._topic_job or unprepared)

    def next_task(self, timeout: Optional[float] = None) -> Optional[Task]:
        """Block until there is work; return it, or None when stopped (or timed out).

        A newer world is always prepared before the next request runs.
        """
        with self._wake:
            deadline = None if timeout is None else self.clock() + timeout
            while not self._stop.is_set() and not self._has_work_locked():
                left = None if deadline is None else deadline - self.clock()
                if left is not None and left <= 0:
                    return None
                self._wake.wait(left)
            if self._stop.is_set():
                return None
            state = self._world
            if state is not None and state is not self._prepared:
                # Unchanged obstacles: the prepared planner serves the new version too.
                reuse = (self._planner if self._prepared is not None
                         and self._prepared.world.same_obstacles(state.world) else None)
                return Task(TaskKind.PREPARE, state, planner=reuse)
            if self._service_jobs:
                job = self._service_jobs.popleft()
            else:
                job, self._topic_job = self._topic_job, None
            self._current = job
            self._cancel.clear()
            self._reason = None
            return Task(TaskKind.RUN, self._prepared, job, self._planner)

    def set_prepared(self, state: WorldState, planner: Optional[Planner]) -> None:
        """Record that ``state`` is prepared (``planner`` None: it could not be)."""
        with self._lock:
            self._prepared, self._planner = state, planner

    def settle(self, job: Job) -> Verdict:
        """Decide what a returned run means: answer it, or queue it again.

        A run cancelled by a world with other cells is queued again (a service call
        at the front, a topic goal unless a newer one waits) under a new plan id, so
        that its convergence samples do not mix with the cancelled run's.
        """
        with self._lock:
            reason = self._reason if self._cancel.is_set() else None
            self._current = None
            if reason is CancelReason.WORLD and not self._stop.is_set():
                if job.source is Source.SERVICE or self._topic_job is None:
                    job.id = next(self._ids)
                    job.reruns += 1
                    if job.source is Source.SERVICE:
                        self._service_jobs.appendleft(job)
                    else:
                        self._topic_job = job
                    return Verdict.RERUN
                reason = CancelReason.GOAL  # a newer topic goal waits: superseded
        if reason is CancelReason.GOAL:
            return Verdict.PREEMPTED
        if reason is CancelReason.SHUTDOWN:
            return Verdict.SHUTDOWN
        return Verdict.FINISH

    def release(self) -> None:
        """Forget the running job after a failure that skipped :meth:`settle`."""
        with self._lock:
            self._current = None

    def cancel_running(self, reason: CancelReason) -> None:
        """Cancel the running plan (if any) for ``reason``."""
        with self._lock:
            if self._current is not None:
                self._cancel_locked(reason)

    def _cancel_locked(self, reason: CancelReason) -> None:
        if self._reason is None or reason is CancelReason.SHUTDOWN:
            self._reason = reason
        self._cancel.set()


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
