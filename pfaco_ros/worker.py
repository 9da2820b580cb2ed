"""The planner threads: run what the scheduler hands out and publish the answers.

``planner_threads`` threads per node (``pfaco-planner``, ``pfaco-planner-2``, ...), all
alike: each asks the scheduler for the next task, so several plans (service calls, a
topic goal beside them) run at once, one per thread. The colony's kernels release the
interpreter, so two plans really use two cores. A thread prepares new worlds (move
graph, components, fcl), warms the kernels up (the first one, once), runs jobs, checks
the flown plan against new worlds and, when idle, publishes the world's markers. While
plans run, the flight loop's watch thread (``pfaco-flight``) prepares new worlds and
checks the flown plan, so that a blocked plan is found while an iteration or the
smoother runs. What a job does apart from messages is in :mod:`pfaco_ros.core.runner`;
what runs when is decided by :class:`pfaco_ros.core.scheduler.Scheduler`. A bug met here
is reported on the job (code ``UNKNOWN``) and the thread goes on.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import threading
import time
from typing import Callable, Dict, Optional, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.logging import LoggingSeverity
from rclpy.node import Node

from . import conversions as conv
from .core.errors import NoMapError, PlanningError
from .core.goal_tolerance import with_leg
from .core.planner import Planner
from .core.polyline import path_length
from .core.result import IterationStats, PlanResult
from .core.runner import (AnytimeGate, failure_text, job_values, plan_checked, plan_text,
                          resolve_endpoints, same_ends, verdict_error)
from .core.scheduler import (FlightEvent, Job, Scheduler, Source, Task, TaskKind, Verdict,
                             WorldState)
from .core.stopping import budget_left, deadline_in
from .core.warmup import warm_up
from .outputs import HARDWARE_ID, Outputs
from .parameters import NodeConfig

#: How often a thread with the world's markers due looks again whether the flight loop
#: is quiet enough to build them [s].
MARKERS_POLL = 0.05
#: The world's markers wait for a quiet flight loop at most this long after their world
#: was prepared [s]; then they are built and published even while flight jobs run (the
#: flight loop's watch thread does it, between its checks). Back-to-back flight jobs (a
#: goal stream, replans) keep the loop busy for as long as they come, and RViz must not
#: show an old world meanwhile; once a second costs a plan 20-60 ms of the interpreter.
MARKERS_MAX_DELAY = 1.0


@dataclass(frozen=True)
class Request:
    """What a job plans: the messages of a goal_pose or plan_path request."""

    goal: PoseStamped
    start: Optional[PoseStamped]
    tolerance: float
    received: str = ''
    """When the node's callback took the request (``sec.nanosec``, the node's clock)."""


def replan_request(request: Request, position: Sequence[float], *, map_frame: str,
                   stamp: Time) -> Request:
    """Return the request of a replan: from the vehicle's ``position`` [m] to the same goal."""
    return replace(request, start=conv.point_to_pose(position, map_frame, stamp))


class PlanWorker:
    """The node's planner threads.

    ``node.config`` is read at the start of each job (parameters apply from the next
    plan); ``refusal('plan')`` says whether the node takes plans now (lifecycle).
    ``threads`` planner threads run jobs at once.
    """

    def __init__(self, node: Node, scheduler: Scheduler, outputs: Outputs,
                 refusal: Callable[[str], Optional[PlanningError]], threads: int = 1) -> None:
        self._node = node
        self._scheduler = scheduler
        self._out = outputs
        self._refusal = refusal
        self._lock = threading.Lock()
        self._marker_order = threading.Lock()
        #: Held from a flight plan's take_plan to its publication: a cancelled job
        #: unwinding beside its replacement cannot publish after it.
        self._plan_order = threading.Lock()
        #: The prepared world whose markers are not built yet: they wait until a thread
        #: is idle and the flight loop quiet, or a service call's plan was published (a
        #: blocked plan's replan must not wait for them nor share the interpreter with
        #: them: 20-60 ms of Python on depot).
        self._markers_due: Optional[WorldState] = None
        #: Since when markers are due (``time.monotonic`` [s]): the first world whose
        #: markers are not published yet (newer ones replace it in ``_markers_due``).
        self._markers_since = 0.0
        self._warm = threading.Lock()     # the first thread to prepare a world warms up
        self._warmed = False
        #: Set once the warm-up has ended (compiled or failed): the process's start-up
        #: objects are all made (node_process freezes them out of the collector).
        self.warmed_up = threading.Event()
        self._threads = [threading.Thread(target=self._work, daemon=True,
                                          name='pfaco-planner' + (f'-{k + 1}' if k else ''))
                         for k in range(max(int(threads), 1))]
        # The flight loop's watch: new worlds prepared and checked while plans run.
        self._watch = threading.Thread(target=self._watch_flight, name='pfaco-flight',
                                       daemon=True)

    def start(self) -> None:
        """Start the threads."""
        for thread in self._threads + [self._watch]:
            thread.start()

    @property
    def alive(self) -> bool:
        """Return True while a thread runs (they end when the scheduler stops)."""
        return any(thread.is_alive() for thread in self._threads)

    def join(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for the threads to end; False if one still runs.

        Called from a planner thread it does not wait for that thread (it cannot wait
        for itself).
        """
        deadline = time.monotonic() + timeout
        me = threading.current_thread()
        threads = self._threads + [self._watch]
        for thread in threads:
            if thread.is_alive() and thread is not me:
                thread.join(max(deadline - time.monotonic(), 0.0))
        return not any(t.is_alive() for t in threads if t is not me)

    def answer(self, job: Job) -> Path:
        """Wait for the answer of a service job; an empty path if the thread stops first.

        Blocks on the job's own event (set here, never by the executor), so the
        executor's other threads keep serving topics and other calls meanwhile.
        """
        while not job.done.wait(0.5):
            if self._scheduler.stopped or not self.alive:
                break
        return job.response or self._out.empty_path(self._node.config.map_frame)

    def drop_markers(self) -> None:
        """Forget the world's markers (the world was dropped)."""
        with self._marker_order:
            with self._lock:
                self._markers_due = None
            for topic in (self._out.markers, self._out.plan_markers):   # nothing drawn
                self._out.publish(topic, conv.marker_array([], []))

    def _publish_due_markers(self) -> None:
        """Build and publish the prepared world's markers on ``~/markers`` if they are due."""
        # One at a time from taking to publishing: a thread still building an older
        # world's markers cannot publish them after a newer world's (or a drop).
        with self._marker_order:
            with self._lock:
                state, self._markers_due = self._markers_due, None
            if state is None:
                return
            markers = conv.world_markers(state.world, stamp=self._out.now())
            self._out.publish(self._out.markers, conv.marker_array(markers, []))

    def _work(self) -> None:
        """Run the scheduler's tasks until it stops; publish due world markers when idle."""
        while True:
            task = self._scheduler.next_task(timeout=self._markers_wait())
            if task is None:
                if self._scheduler.stopped:
                    return
                if not self._scheduler.flight_busy or self._markers_overdue_in() == 0.0:
                    self._publish_markers_guarded()
                continue
            if task.kind is not TaskKind.RUN:
                self._side(task)
                if task.kind is TaskKind.PREPARE:
                    with self._warm:
                        warm, self._warmed = not self._warmed, True
                    if warm:
                        self._warm_up()
                continue
            try:
                self._run(task.job, task.state, task.planner)
                self._scheduler.finished(task.job)
            except Exception as exc:  # the worker must survive any bug
                self._internal_error(task, exc)

    def _publish_markers_guarded(self) -> None:
        """Publish the due world markers; log a failure instead of raising.

        Both kinds of thread call this: neither a planner thread nor the flight loop's
        watch may die of a marker set it cannot build (e.g. out of memory on a huge map).
        """
        try:
            self._publish_due_markers()
        except Exception as exc:  # no thread may die of it
            if self._out.ok():
                self._out.log.error(f'building the world markers failed: {exc!r}')

    def _markers_wait(self) -> Optional[float]:
        """Return how long to wait for a task before looking at due markers [s] (None: ever)."""
        if self._markers_due is None:
            return None
        return MARKERS_POLL if self._scheduler.flight_busy else 0.0

    def _markers_overdue_in(self) -> float:
        """Return how long the due markers may still wait for a quiet flight loop [s].

        :data:`MARKERS_MAX_DELAY` when none are due (the watch thread looks that often).
        """
        if self._markers_due is None:
            return MARKERS_MAX_DELAY
        return max(self._markers_since + MARKERS_MAX_DELAY - time.monotonic(), 0.0)

    def _watch_flight(self) -> None:
        """Prepare and check new worlds while a plan runs, until the scheduler stops.

        Between them, and after each of them (worlds may come as fast as they are
        prepared, keeping a side task always due), markers that waited
        :data:`MARKERS_MAX_DELAY` for a quiet flight loop are published here.
        """
        while True:
            task = self._scheduler.next_side_task(timeout=self._markers_overdue_in())
            if task is not None:
                self._side(task)
            elif self._scheduler.stopped:
                return
            if self._markers_overdue_in() == 0.0:
                self._publish_markers_guarded()

    def _side(self, task: Task) -> None:
        """Run a PREPARE or MONITOR task; report a bug instead of raising."""
        try:
            if task.kind is TaskKind.PREPARE:
                self._prepare(task.state, task.planner)
            else:
                self._monitor(task)
        except Exception as exc:  # no thread may die of it, nor a running plan
            self._scheduler.release(task)     # a half-done preparation holds no thread
            if self._out.ok():
                self._out.log.error(f'{task.kind.value} of world {task.state.key} failed: '
                                    f'{exc!r}')

    def _monitor(self, task: Task) -> None:
        """Check the rest of the active plan against the new world (fcl)."""
        if self._scheduler.monitor(task) is FlightEvent.BLOCKED:
            self._out.flight(FlightEvent.BLOCKED, task.goal, world=task.state.key)
            if self._out.ok():
                self._out.log.info(f'goal {task.goal}: the plan is blocked in world '
                                   f'{task.state.key}: replanning from the vehicle')

    def _internal_error(self, task: Task, exc: Exception) -> None:
        """Report a bug met by the worker and answer the job; never raise."""
        job, state = task.job, task.state
        self._scheduler.release(task)
        try:
            if self._out.ok():
                self._out.log.error(f'internal error in the planner thread: {exc!r}')
            if job is not None:
                self._finish(job, state, error=PlanningError(f'internal error: {exc!r}'),
                             values=self._job_values(job, self._node.config))
        except Exception:  # reporting failed too: at least release a waiting call
            pass
        finally:
            if job is not None:
                job.done.set()

    def _prepare(self, state: WorldState, planner: Optional[Planner]) -> None:
        """Build the planner (move graph, components, fcl) of a new world; its markers wait.

        ``planner`` is the prepared one when the world's obstacles did not change.
        """
        t0 = time.perf_counter()
        built = planner is None
        if built:
            try:
                planner = Planner(state.world)
            except Exception as exc:  # e.g. out of memory: NO_MAP until a new world
                if self._scheduler.set_prepared(state, None):   # not dropped meanwhile
                    self.drop_markers()
                    self._out.input_error(state.source,
                                          NoMapError(f'cannot prepare the world: {exc!r}'))
                return
        # Under the markers' lock: a drop (cleanup) comes either before set_prepared,
        # which then ignores the dropped world, or after the markers are due, and
        # drop_markers forgets them.
        with self._lock:
            if not self._scheduler.set_prepared(state, planner):
                return                        # dropped while it was built: forgotten
            if built:                         # drawn when idle or with the next plan
                if self._markers_due is None:     # a world stream does not defer them
                    self._markers_since = time.monotonic()
                self._markers_due = state
        self._out.report('world', DiagnosticStatus.OK,
                         f'{state.world.ndim}D world from {state.label}',
                         conv.world_values(state, time.perf_counter() - t0))

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels before the first real plan."""
        cfg = self._node.config
        t0 = time.perf_counter()
        try:
            warm_up((cfg.planner,), settings=cfg.settings, smooth=cfg.smooth,
                    cancel=lambda: self._scheduler.stopped)
        except (PlanningError, TypeError, ValueError) as exc:
            self._out.log.debug(f'warm-up plan failed: {exc}')
        finally:
            self.warmed_up.set()
        self._out.log.debug(f'warm-up took {time.perf_counter() - t0:.2f} s')

    def _run(self, job: Job, state: Optional[WorldState],
             planner: Optional[Planner]) -> None:
        """Run one job on the prepared world; answer it unless the scheduler reruns it.

        A service call planned on a world since replaced is checked against the newest
        one and, if blocked there, planned again on it at once (``plan_checked``).
        """
        orientation: list = []               # the goal's orientation, once checked
        first_started: list = []             # when the job's first run started
        used: list = []                      # the last run's start and goal [m]

        def attempt(state: Optional[WorldState], planner: Optional[Planner],
                    budget: float, values: Dict[str, object]) -> PlanResult:
            cfg = self._node.config          # a rerun plans with the parameters of its time
            job.config = cfg                 # a copy of the call joins it only under them
            values.update(self._job_values(job, cfg))   # this run's own status values
            # With goal_stamp and goal_received: where a request's time goes
            # (bench/storm_timeline, bench/service_load). A rerun's queue wait ends when
            # the job's first run started, not the rerun.
            values['plan_started'] = conv.format_stamp(self._out.now())
            first_started[:] = first_started or [values['plan_started']]
            values['first_plan_started'] = first_started[0]
            orientation.clear()
            if (refusal := self._refusal('plan')) is not None:  # lifecycle: not active
                raise refusal
            if planner is None or state is None:
                raise NoMapError('no world yet: publish map, obstacles or obstacle_markers, or '
                                 'set world_file')
            values['world'] = state.key
            return self._plan(job, state, planner, cfg, values, budget, used, orientation)

        def ends_hold(newest: Planner, deadline: Optional[float]) -> bool:
            # The last run's start (the world's default one if the request has none) and
            # goal (moved within tolerance) are the ones it would use on the newest world;
            # the search for them there is bounded by the call's deadline.
            try:
                start, goal, _ = self._request_points(job, newest, self._node.config)
            except PlanningError:            # e.g. the newest world has another dimension
                return False
            return same_ends(newest, start, goal, job.request.tolerance, used,
                             source=job.source, deadline=deadline)

        def rerun(plan_id: int, newest: WorldState) -> None:
            if self._out.ok():
                self._out.log.info(f'plan {plan_id}: its path is blocked in world {newest.key}: '
                                   f'planning again on it as plan {job.id}')

        done = plan_checked(self._scheduler, job, state, planner, attempt,
                            budget=self._node.config.max_planning_time, rerun=rerun,
                            same_ends=ends_hold)
        result, error, state, values = done.result, done.error, done.planned, done.values
        goal_q = orientation[0] if orientation else None
        if done.reported is not done.planned:     # free in a newer world: reported for it
            values['planned_world'], values['world'] = state.key, done.reported.key
        if done.blocked_in is not None:           # the run before, blocked in the newest
            values['blocked_in'] = done.blocked_in.key
        verdict = self._scheduler.settle(job)
        if verdict is Verdict.RERUN:
            if self._out.ok():
                self._out.log.info(f"plan {values['plan_id']}: the world changed, "
                                   f'planning again on the new one as plan {job.id}')
            return
        if (ended := verdict_error(verdict)) is not None:
            if result is not None and state is not None:
                self._scheduler.keep_warm(job, result.warm, state.world)
            result, error = None, ended
        self._finish(job, state, result=result, error=error, values=values, goal_q=goal_q,
                     checked=done.reported)

    def _request_points(self, job: Job, planner: Planner, cfg: NodeConfig) -> tuple:
        """Return the request's start and goal [m] on ``planner``'s world, the goal's quaternion.

        The start is the world's default one if the request has none.
        """
        return conv.request_points(job.request.goal, job.request.start,
                                   map_frame=cfg.map_frame, ndim=planner.world.ndim,
                                   default_start=planner.world.start)

    def _plan(self, job: Job, state: WorldState, planner: Planner, cfg: NodeConfig,
              values: Dict[str, object], budget: float, used: Optional[list] = None,
              orientation: Optional[list] = None) -> PlanResult:
        """Convert the request to core points and plan; raise the core's domain errors.

        ``budget`` [s] (0: no limit) bounds the search for a free start or goal and the
        colony together. ``used``, if given, receives the start and goal [m] the colony
        plans between; ``orientation``, the goal's unit quaternion.
        """
        deadline = deadline_in(budget)
        start, goal, goal_q = self._request_points(job, planner, cfg)
        if orientation is not None:
            orientation[:] = [goal_q]
        ends = resolve_endpoints(planner, start, goal, job.request.tolerance,
                                 source=job.source, values=values, deadline=deadline)
        if used is not None:
            used[:] = [ends.start, ends.target]
        plan_id = job.id
        warm = self._scheduler.warm_start(job, planner.world)
        values['warm_start'] = str(warm is not None).lower()
        anytime = (self._anytime(job, state, cfg, goal_q, ends.leg)
                   if cfg.anytime and not job.periodic else None)
        result = planner.plan(
            ends.start, ends.target, planner=cfg.planner, settings=cfg.settings,
            seed=cfg.seed if cfg.seed >= 0 else None, smooth=cfg.smooth,
            cancel=job.cancelled, time_budget=budget_left(deadline),
            callback=lambda stats: self._on_iteration(plan_id, stats), warm=warm,
            improved=anytime)
        return result if ends.leg is None else with_leg(result, ends.leg)

    def _anytime(self, job: Job, state: WorldState, cfg: NodeConfig, goal_q,
                 leg) -> Callable:
        """Return the sink of anytime paths: publish them on plan, rate-limited.

        A published path is what the vehicle flies: it becomes the active plan (and is
        monitored) until a better one comes.
        """
        gate = AnytimeGate(cfg.anytime_period, leg)
        job_part = self._job_values(job, cfg)      # the same for every path of the run

        def improved(path, repaired: bool) -> None:
            if (passed := gate.offer(path, repaired)) is None:
                return
            path, kind, elapsed = passed
            msg = self._path_msg(path, cfg, self._out.now(), goal_q)
            if self._fly(job, path, msg, state.version) is FlightEvent.KEPT:
                return                    # cancelled: its replacement may already fly
            length = f'{path_length(path):.4f}'
            # The plan's own status (``anytime`` = 'final') follows the last of these.
            self._out.report('anytime', DiagnosticStatus.OK,
                             f'{kind} path of {length} m (anytime)',
                             {**job_part, 'length_m': length, 'elapsed_s': f'{elapsed:.4f}',
                              'anytime': kind})
        return improved

    @staticmethod
    def _path_msg(path, cfg: NodeConfig, stamp: Time, goal_q) -> Path:
        """Return ``path`` [m] as the ``plan`` message of the parameters ``cfg``."""
        return conv.path_to_msg(path, frame_id=cfg.map_frame, stamp=stamp,
                                goal_orientation=goal_q,
                                pitch=cfg.path_orientation == 'yaw_pitch')

    def _fly(self, job: Job, path, msg: Path, *take: object) -> Optional[FlightEvent]:
        """Offer ``path`` to the flight loop (``take_plan(job, path, *take)``); publish ``msg``.

        ``msg`` goes on ``plan`` unless the flight loop keeps its plan (KEPT), under
        ``_plan_order``: a cancelled job unwinding beside its replacement cannot publish
        after it. Returns what ``take_plan`` returned.
        """
        with self._plan_order:
            event = self._scheduler.take_plan(job, path, *take)
            if event is not FlightEvent.KEPT:
                self._out.publish(self._out.plan, msg)
        return event

    def _job_values(self, job: Job, cfg: NodeConfig) -> Dict[str, object]:
        """Return the key-values that tie a plan status to its request."""
        return job_values(job, planner=cfg.planner, received=job.request.received,
                          goal_stamp=conv.format_stamp(job.request.goal.header.stamp))

    def _finish(self, job: Job, state: Optional[WorldState], *, values: Dict[str, object],
                result: Optional[PlanResult] = None, error: Optional[PlanningError] = None,
                goal_q=None, checked: Optional[WorldState] = None) -> None:
        """Answer a job: response or plan topic, markers, diagnostics and the log.

        ``state`` is the world the result was planned on, ``checked`` (default: the
        same) the newest one its path was found free in.
        """
        cfg = self._node.config
        stamp = self._out.now()
        path_msg = None
        # After SIGINT the context is gone and /rosout with it: stay quiet then.
        quiet = not self._out.ok()
        event = None
        if result is not None:
            path_msg = self._path_msg(result.path, cfg, stamp, goal_q)
            event = self._fly(job, result.path, path_msg, (checked or state).version,
                              result.warm, state.world)
            if event is not None:
                values['flight'] = event
            if cfg.anytime:
                values['anytime'] = 'final'
        if event is FlightEvent.KEPT:
            pass                      # a periodic replan not shorter enough: not flown
        elif result is not None:
            if job.source is Source.SERVICE:     # a flight job's wait for the idle thread
                self._publish_markers_guarded()
            self._out.publish(self._out.plan_markers, conv.marker_array(
                [], conv.plan_markers(result.path, frame_id=cfg.map_frame, stamp=stamp,
                                      resolution=state.world.resolution)))
            if not quiet and result.stopped_by:
                # Cut short (the time budget, a cancel): the best path so far, not the
                # plan the colony would have converged to. Two call sites: rclpy refuses
                # one call site with two severities.
                self._out.log.warn(plan_text(job, result))
            elif not quiet:
                self._out.log.info(plan_text(job, result))
        elif not quiet:
            assert error is not None
            text = failure_text(job, error)
            # Two call sites: rclpy refuses one call site with two severities.
            if error.code == 'CANCELLED':
                # Throttled: a goal stream (RViz, a 50 Hz storm) would flood /rosout;
                # every preemption still has its /diagnostics status.
                self._out.log.warn(text, throttle_duration_sec=1.0)
            else:
                self._out.log.error(text)
        if job.source is Source.SERVICE:
            job.response = path_msg or self._out.empty_path(cfg.map_frame)
            job.done.set()
        self._out.status(conv.plan_status(name=self._out.name('plan'), hardware_id=HARDWARE_ID,
                                          values=values, result=result, error=error))

    def _on_iteration(self, plan_id: int, stats: IterationStats) -> None:
        self._out.convergence_sample(plan_id, stats)
        # The line is built only when DEBUG is on: thousands of iterations a second.
        if self._out.ok() and self._out.log.is_enabled_for(LoggingSeverity.DEBUG):
            self._out.log.debug(f'plan {plan_id}: iteration {stats.iteration}, best '
                                f'{stats.best_length:.3f} m, {stats.arrived} ants arrived',
                                throttle_duration_sec=1.0)
