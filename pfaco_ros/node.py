"""The ROS 2 planner node: ``ros2 run pfaco_ros planner_node``.

A thin adapter around the core: messages are converted by :mod:`pfaco_ros.conversions`,
plans run in one worker thread, results go back out as messages. See
docs/ros_interface.md for the interface.

Concurrency, in short:

* Subscriptions run in one mutually exclusive callback group and only convert and
  enqueue; they never plan. ``plan_path`` runs in a reentrant group: each call enqueues
  a job and waits on its own ``threading.Event`` (completed by the worker, never by the
  executor), so the other callbacks keep being served.
* The worker runs one job at a time: service calls first (in order of arrival), then
  the newest topic goal. A new topic goal cancels a running topic goal (preemption);
  it does not cancel a service call.
* A new world (map, obstacles, obstacle_markers) cancels the running plan, whatever its
  source, and the same request is run again on the new world, at most
  ``MAX_WORLD_RERUNS`` times per request; after that the request finishes on the world
  it runs on. A plan therefore never mixes two worlds: each run holds one immutable
  ``World`` and the ``Planner`` prepared for it.
* A bug met by a callback is reported (code ``UNKNOWN``) instead of raised: rclpy
  would re-raise it from ``spin()`` and end the node.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import functools
import itertools
import math
import os
import threading
import time
from typing import Any, Callable, Deque, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from nav_msgs.srv import GetPlan
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_policy_name_from_kind, QoSProfile,
                       ReliabilityPolicy)
from rclpy.qos_overriding_options import QoSOverridingOptions, QoSPolicyKind
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from . import conversions as conv
from .core.errors import (InvalidPoseError, PlanningCancelledError, PlanningError,
                          SettingsError)
from .core.planner import Planner
from .core.result import IterationStats, PlanResult
from .core.warmup import warm_up
from .core.world import load_world_file, World
from .goal_tolerance import resolve_goal
from .parameters import all_specs, NodeConfig

#: Threads of the executor in ``main()``. Each ``plan_path`` call waiting for its plan
#: holds one (blocked on an event, using no CPU), so this many minus one calls can wait
#: while topics are still served; further calls, and then topic callbacks, queue until a
#: call is answered.
EXECUTOR_THREADS = 16
#: A new world cancels a running plan and reruns it on the new world at most this many
#: times per request; after that the request finishes on the (immutable) world it runs
#: on, so a stream of worlds faster than a plan cannot starve a request.
MAX_WORLD_RERUNS = 2


class NoMapError(PlanningError):
    """There is no world to plan in yet."""

    code = 'NO_MAP'


@dataclass(eq=False)
class _Job:
    """One planning request, from the goal_pose topic or the plan_path service."""

    id: int
    source: str
    goal: PoseStamped
    start: Optional[PoseStamped]
    tolerance: float
    done: threading.Event = field(default_factory=threading.Event)
    response: Optional[Path] = None
    reruns: int = 0
    #: When the node's callback took the request (``sec.nanosec``, the node's clock).
    received: str = ''


@dataclass(frozen=True)
class _WorldState:
    """An immutable world and where it came from."""

    version: int
    world: World
    source: str
    summary: str = ''


def _latched() -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _reliable(depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _describe(qos: QoSProfile) -> str:
    """Return a QoS as a user would set it: 'reliable, transient_local, depth 1'."""
    return (f'{qos.reliability.name.lower()}, {qos.durability.name.lower()}, '
            f'depth {qos.depth}')


def _overrides() -> QoSOverridingOptions:
    return QoSOverridingOptions(policy_kinds=(QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH,
                                              QoSPolicyKind.RELIABILITY,
                                              QoSPolicyKind.DURABILITY))


def _default_world() -> str:
    try:
        from .resources import default_world_path
        return default_world_path()
    except OSError:  # not installed, or no ament index at all (AMENT_PREFIX_PATH unset)
        return ''


def _guarded(what: str) -> Callable:
    """Decorate a subscription callback so that a bug it meets cannot stop the node.

    rclpy's executor re-raises a callback's exception from ``spin()``, which would end
    the process; instead the error is reported like a refused input (code ``UNKNOWN``)
    and the node keeps serving with its previous world, start and plan.
    """
    def decorate(method: Callable) -> Callable:
        @functools.wraps(method)
        def callback(self: 'PlannerNode', msg: Any) -> None:
            try:
                method(self, msg)
            except Exception as exc:  # the node must survive any message
                self._callback_error(what, exc)
        return callback
    return decorate


class PlannerNode(Node):
    """PFACO path planner: maps and goals in, collision-free paths out."""

    def __init__(self, node_name: str = 'planner_node', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._cancel = threading.Event()
        self._cancel_reason: Optional[str] = None
        self._current: Optional[_Job] = None
        self._topic_job: Optional[_Job] = None
        self._service_jobs: Deque[_Job] = deque()
        self._ids = itertools.count(1)
        self._versions = itertools.count(1)
        self._world: Optional[_WorldState] = None
        self._prepared: Optional[_WorldState] = None
        self._planner: Optional[Planner] = None
        self._world_markers: List[Marker] = []
        self._start: Optional[PoseStamped] = None
        self._marker_obstacles = conv.MarkerObstacles()

        specs = all_specs(_default_world())
        self._param_names = [s.name for s in specs]
        self.declare_parameters('', [(s.name, s.default, s.descriptor()) for s in specs])
        self._config = NodeConfig.from_values(self._parameter_values())
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._topics = MutuallyExclusiveCallbackGroup()
        # Poses apart from worlds: a goal is taken while a map or cloud is converted
        # (tens of ms to seconds), in order with the start poses.
        self._poses = MutuallyExclusiveCallbackGroup()
        self._calls = ReentrantCallbackGroup()
        self._map_sub = self._input(OccupancyGrid, 'map', self._on_map, _latched())
        # A cloud is a map too (OctoMap's occupied cells): reliable, so a multi-MB cloud
        # is repaired fragment by fragment instead of lost whole (README, QoS).
        self._obstacles_sub = self._input(PointCloud2, 'obstacles', self._on_obstacles,
                                          _reliable(1))
        self._markers_sub = self._input(MarkerArray, 'obstacle_markers',
                                        self._on_obstacle_markers, _reliable(10))
        self._start_sub = self._input(PoseStamped, 'start_pose', self._on_start, _reliable(10),
                                      self._poses)
        self._goal_sub = self._input(PoseStamped, 'goal_pose', self._on_goal, _reliable(10),
                                     self._poses)
        self._plan_pub = self.create_publisher(Path, 'plan', _latched(),
                                               qos_overriding_options=_overrides())
        self._convergence_pub = self.create_publisher(Float64MultiArray, '~/convergence',
                                                      _reliable(100),
                                                      qos_overriding_options=_overrides())
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      _reliable(10),
                                                      qos_overriding_options=_overrides())
        self._markers_pub = self.create_publisher(MarkerArray, '~/markers', _latched(),
                                                  qos_overriding_options=_overrides())
        self._service = self.create_service(GetPlan, 'plan_path', self._on_plan_path,
                                            qos_profile=_reliable(100),
                                            callback_group=self._calls)

        self._load_world_file()
        self._worker = threading.Thread(target=self._work, name='pfaco-planner', daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'planning with {self._config.planner} in frame {self._config.map_frame!r}; '
            f"service '{self._service.srv_name}', goals on '{self._goal_sub.topic_name}'")

    # ------------------------------------------------------------------ QoS
    def _input(self, msg_type, topic: str, callback: Callable, qos: QoSProfile,
               group: Optional[MutuallyExclusiveCallbackGroup] = None):
        """Subscribe to an input; a publisher it cannot hear, or lost data, is reported."""
        events = SubscriptionEventCallbacks(
            incompatible_qos=lambda info: self._on_incompatible_qos(topic, qos, info),
            message_lost=lambda info: self._on_message_lost(topic, qos, info))
        kwargs = dict(callback_group=group or self._topics, qos_overriding_options=_overrides())
        try:
            return self.create_subscription(msg_type, topic, callback, qos,
                                            event_callbacks=events, **kwargs)
        except UnsupportedEventTypeError:  # an RMW without message_lost: keep the rest
            events.message_lost = None
            return self.create_subscription(msg_type, topic, callback, qos,
                                            event_callbacks=events, **kwargs)

    def _on_incompatible_qos(self, topic: str, qos: QoSProfile, info) -> None:
        policy = qos_policy_name_from_kind(info.last_policy_kind)
        self._input_warning(topic, f'a publisher offers QoS incompatible with this '
                            f'subscription ({policy}): nothing it sends arrives; publish with '
                            f'{_describe(qos)}, or override qos_overrides.'
                            f'{self.resolve_topic_name(topic)}.subscription.*', policy=policy)

    def _on_message_lost(self, topic: str, qos: QoSProfile, info) -> None:
        self._input_warning(topic, f'{info.total_count_change} message(s) lost '
                            f'({info.total_count} in all): publish with {_describe(qos)}',
                            policy='message_lost')

    def _input_warning(self, topic: str, text: str, **values: str) -> None:
        """Report an input that cannot arrive: a WARN log and a WARN status naming it."""
        self.get_logger().warn(f'{topic}: {text}', throttle_duration_sec=1.0)
        status = DiagnosticStatus(level=DiagnosticStatus.WARN,
                                  name=f'{self.get_name()}: input',
                                  message=f'{topic}: {text}', hardware_id='pfaco_ros')
        status.values = [KeyValue(key='topic', value=self.resolve_topic_name(topic))] + [
            KeyValue(key=k, value=v) for k, v in values.items()]
        self._publish_status(status)

    # ------------------------------------------------------------ parameters
    def _parameter_values(self) -> Dict[str, Any]:
        return {name: self.get_parameter(name).value for name in self._param_names}

    def _validate_parameters(self, params) -> SetParametersResult:
        values = self._parameter_values()
        for p in params:
            if p.name in values:
                values[p.name] = p.value
        try:
            NodeConfig.from_values(values)
        except SettingsError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        except (TypeError, ValueError, KeyError) as exc:  # never raise into rclpy
            return SetParametersResult(successful=False, reason=f'invalid value: {exc!r}')
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        ours = [p for p in params if p.name in self._param_names]
        if not ours:
            return
        config = NodeConfig.from_values(self._parameter_values())
        with self._lock:
            self._config = config
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{p.name}={p.value}' for p in ours) + ' (used from the next plan or message)')

    @property
    def config(self) -> NodeConfig:
        """Return the validated parameters in use."""
        return self._config

    # ---------------------------------------------------------------- worlds
    def _load_world_file(self) -> None:
        cfg = self._config
        if not cfg.world_file:
            self.get_logger().info('no world_file: waiting for map, obstacles or '
                                   'obstacle_markers')
            return
        try:
            world = load_world_file(cfg.world_file, max_cells=cfg.max_cells,
                                    robot_radius=cfg.robot_radius,
                                    occupied_threshold=cfg.occupied_threshold,
                                    allow_unknown=cfg.allow_unknown,
                                    allow_unknown_3d=cfg.allow_unknown_3d,
                                    resolution=cfg.resolution, frame_id=cfg.map_frame)
            conv.check_frame(world.frame_id, cfg.map_frame, f'world file {cfg.world_file}')
        except PlanningError as exc:
            self._input_error('world_file', exc)
            return
        except Exception as exc:  # noqa: B902 - whatever a file holds, the node starts
            # The loaders turn every known failure into a WorldError; anything else
            # (out of memory, a library's own exception) still gives one line and NO_MAP.
            from .core.errors import WorldError
            self._input_error('world_file', WorldError(
                f'{cfg.world_file}: cannot load world file: {type(exc).__name__}: {exc}'))
            return
        self._set_world(world, 'world_file ' + os.path.basename(cfg.world_file))

    def _set_world(self, world: World, source: str, summary: str = '') -> None:
        with self._wake:
            self._world = _WorldState(next(self._versions), world, source, summary)
            if self._current is not None and self._current.reruns < MAX_WORLD_RERUNS:
                self._cancel_locked('map')
            self._wake.notify_all()
        self.get_logger().info(f'new world from {source}: {world.ndim}D, '
                               f'{"x".join(map(str, world.shape))} cells'
                               + (f'; {summary}' if summary else ''))

    @_guarded('map')
    def _on_map(self, msg: OccupancyGrid) -> None:
        cfg = self._config
        try:
            world = conv.grid_to_world(msg, map_frame=cfg.map_frame,
                                       occupied_threshold=cfg.occupied_threshold,
                                       allow_unknown=cfg.allow_unknown,
                                       robot_radius=cfg.robot_radius, max_cells=cfg.max_cells)
        except PlanningError as exc:
            self._input_error('map', exc)
            return
        self._set_world(world, 'map')

    @_guarded('obstacles')
    def _on_obstacles(self, msg: PointCloud2) -> None:
        cfg = self._config
        try:
            world, summary = conv.cloud_to_world(
                msg, map_frame=cfg.map_frame, bounds_min=cfg.bounds_min,
                bounds_max=cfg.bounds_max, resolution=cfg.resolution,
                robot_radius=cfg.robot_radius, max_cells=cfg.max_cells)
        except PlanningError as exc:
            self._input_error('obstacles', exc)
            return
        if summary.outside or summary.non_finite:
            self.get_logger().warn(f'obstacles: {summary}', throttle_duration_sec=10.0)
        self._set_world(world, 'obstacles', str(summary))

    @_guarded('obstacle_markers')
    def _on_obstacle_markers(self, msg: MarkerArray) -> None:
        cfg = self._config
        try:
            obstacles, ignored = self._marker_obstacles.apply(msg, map_frame=cfg.map_frame)
            world = conv.markers_to_world(obstacles, map_frame=cfg.map_frame,
                                          bounds_min=cfg.bounds_min, bounds_max=cfg.bounds_max,
                                          resolution=cfg.resolution,
                                          robot_radius=cfg.robot_radius,
                                          max_cells=cfg.max_cells)
        except PlanningError as exc:
            self._input_error('obstacle_markers', exc)
            return
        self._marker_obstacles = obstacles
        summary = f'{len(world.boxes)} boxes'
        if ignored:
            summary += f', {ignored} markers of other types ignored'
        self._set_world(world, 'obstacle_markers', summary)

    # ------------------------------------------------------------ requests
    @_guarded('start_pose')
    def _on_start(self, msg: PoseStamped) -> None:
        try:
            conv.check_pose(msg, map_frame=self._config.map_frame, what='start_pose')
        except PlanningError as exc:
            self._input_error('start_pose', exc)
            return
        with self._lock:
            self._start = msg

    @_guarded('goal_pose')
    def _on_goal(self, msg: PoseStamped) -> None:
        cfg = self._config
        try:
            conv.check_pose(msg, map_frame=cfg.map_frame, what='goal_pose')
        except PlanningError as exc:
            self._input_error('goal_pose', exc)
            return
        with self._wake:
            if self._stop.is_set():
                return
            job = _Job(next(self._ids), 'topic', msg, self._start, cfg.goal_tolerance,
                       received=conv.format_stamp(self._now()))
            self._topic_job = job
            if self._current is not None and self._current.source == 'topic':
                self._cancel_locked('goal')
            self._wake.notify_all()

    def _on_plan_path(self, request: GetPlan.Request,
                      response: GetPlan.Response) -> GetPlan.Response:
        try:
            return self._serve_plan_path(request, response)
        except Exception as exc:  # an exception here would end the node: answer instead
            self._callback_error('plan_path', exc)
            response.plan = Path()
            return response

    def _serve_plan_path(self, request: GetPlan.Request,
                         response: GetPlan.Response) -> GetPlan.Response:
        job = _Job(next(self._ids), 'service', request.goal, request.start,
                   float(request.tolerance))
        with self._wake:
            if not self._stop.is_set():
                self._service_jobs.append(job)
                self._wake.notify_all()
            else:
                job.done.set()
        # Wait on this call's own event (set by the worker); the executor's other
        # threads keep serving topics and other calls meanwhile.
        while not job.done.wait(0.5):
            if self._stop.is_set() or not self._worker.is_alive():
                break
        response.plan = job.response or self._empty_path()
        return response

    def _cancel_locked(self, reason: str) -> None:
        """Cancel the running plan (caller holds the lock)."""
        if self._cancel_reason is None or reason == 'shutdown':
            self._cancel_reason = reason
        self._cancel.set()

    # ---------------------------------------------------------------- worker
    def _has_work_locked(self) -> bool:
        unprepared = self._world is not None and self._world is not self._prepared
        return bool(self._service_jobs or self._topic_job or unprepared)

    def _work(self) -> None:
        warmed = False
        while True:
            with self._wake:
                while not self._stop.is_set() and not self._has_work_locked():
                    self._wake.wait()
                if self._stop.is_set():
                    return
                state = self._world
                job, planner = None, None
                if state is None or state is self._prepared:
                    if self._service_jobs:
                        job = self._service_jobs.popleft()
                    else:
                        job, self._topic_job = self._topic_job, None
                    self._current = job
                    self._cancel.clear()
                    self._cancel_reason = None
                    planner = self._planner
            try:
                if job is None:
                    self._prepare(state)
                    if not warmed:
                        self._warm_up()
                        warmed = True
                else:
                    self._run(job, state, planner)
            except Exception as exc:  # the worker must survive any bug
                self._internal_error(job, state, exc)
            finally:
                with self._lock:
                    self._current = None

    def _internal_error(self, job: Optional[_Job], state: Optional[_WorldState],
                        exc: Exception) -> None:
        """Report a bug met by the worker and answer the job; never raise."""
        try:
            if self.context.ok():
                self.get_logger().error(f'internal error in the planner thread: {exc!r}')
            if job is not None:
                self._finish(job, state, error=PlanningError(f'internal error: {exc!r}'),
                             values=self._job_values(job))
        except Exception:  # reporting failed too: at least release a waiting call
            pass
        finally:
            if job is not None:
                job.done.set()

    def _prepare(self, state: _WorldState) -> None:
        """Build the planner (move graph, components, fcl) and markers of a new world."""
        t0 = time.perf_counter()
        try:
            planner = Planner(state.world)
        except Exception as exc:  # e.g. out of memory: plans answer NO_MAP until a new world
            with self._lock:
                self._prepared, self._planner, self._world_markers = state, None, []
            self._input_error(state.source, NoMapError(f'cannot prepare the world: {exc!r}'))
            return
        markers = conv.world_markers(state.world, stamp=self._now())
        with self._lock:
            self._prepared, self._planner, self._world_markers = state, planner, markers
        world = state.world
        self._publish(self._markers_pub, conv.marker_array(markers, []))
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK, name=f'{self.get_name()}: world',
            message=f'{world.ndim}D world from {state.source}', hardware_id='pfaco_ros')
        status.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ('source', state.source), ('version', state.version), ('frame_id', world.frame_id),
            ('cells', 'x'.join(map(str, world.shape))), ('free_cells', world.free_count),
            ('resolution_m', world.resolution), ('robot_radius_m', world.robot_radius),
            ('summary', state.summary), ('setup_time_s', f'{time.perf_counter() - t0:.4f}'))]
        self._publish_status(status)

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels before the first real plan."""
        cfg = self._config
        t0 = time.perf_counter()
        try:
            warm_up((cfg.planner,), settings=cfg.settings, smooth=cfg.smooth,
                    cancel=self._stop.is_set)
        except (PlanningError, TypeError, ValueError) as exc:
            self.get_logger().debug(f'warm-up plan failed: {exc}')
        self.get_logger().debug(f'warm-up took {time.perf_counter() - t0:.2f} s')

    def _run(self, job: _Job, state: Optional[_WorldState],
             planner: Optional[Planner]) -> None:
        cfg = self._config
        values = self._job_values(job, cfg)
        # With goal_stamp and goal_received: where a goal's time goes (bench/storm_timeline).
        values['plan_started'] = conv.format_stamp(self._now())
        result: Optional[PlanResult] = None
        error: Optional[PlanningError] = None
        goal_q = None
        try:
            if planner is None or state is None:
                raise NoMapError('no world yet: publish map, obstacles or obstacle_markers, or '
                                 'set world_file')
            values['world'] = f'{state.source} (version {state.version})'
            ndim = planner.world.ndim
            goal = conv.pose_to_point(job.goal, map_frame=cfg.map_frame, ndim=ndim,
                                      what='goal')
            goal_q = conv.check_pose(job.goal, map_frame=cfg.map_frame, what='goal')
            if job.start is not None:
                start = conv.pose_to_point(job.start, map_frame=cfg.map_frame, ndim=ndim,
                                           what='start')
            elif planner.world.start is not None:
                start = planner.world.start
            else:
                raise InvalidPoseError('no start: publish start_pose first (this world has '
                                       'no default start)')
            values['start'], values['goal'] = conv.format_point(start), conv.format_point(goal)
            if not math.isfinite(job.tolerance) or job.tolerance < 0.0:
                raise InvalidPoseError(f'tolerance must be a finite number >= 0, got '
                                       f'{job.tolerance}')
            target, moved = resolve_goal(planner, start, goal, job.tolerance)
            if moved > 0.0:
                values['goal_moved_m'] = f'{moved:.4f}'
                values['goal_used'] = conv.format_point(target)
            result = planner.plan(
                start, target, planner=cfg.planner, settings=cfg.settings,
                seed=cfg.seed if cfg.seed >= 0 else None, smooth=cfg.smooth,
                cancel=self._cancel.is_set, time_budget=cfg.max_planning_time,
                callback=lambda stats: self._on_iteration(job.id, stats))
        except PlanningError as exc:
            error = exc
        with self._lock:
            reason = self._cancel_reason if self._cancel.is_set() else None
            if reason == 'map' and not self._stop.is_set():
                if job.source == 'service' or self._topic_job is None:
                    # Run the same request again on the new world, under a new plan id so
                    # its convergence samples are not mixed with the cancelled run's.
                    old_id, job.id = job.id, next(self._ids)
                    job.reruns += 1
                    if job.source == 'service':
                        self._service_jobs.appendleft(job)
                    else:
                        self._topic_job = job
                    if self.context.ok():
                        self.get_logger().info(f'plan {old_id}: the world changed, planning '
                                               f'again on the new one as plan {job.id}')
                    return
                reason = 'goal'  # a newer topic goal is waiting: this one is superseded
        if reason == 'goal':
            error = PlanningCancelledError('preempted by a newer goal')
            result = None
        elif reason == 'shutdown':
            error = PlanningCancelledError('the node is shutting down')
            result = None
        self._finish(job, state, result=result, error=error, values=values, goal_q=goal_q)

    def _job_values(self, job: _Job, cfg: Optional[NodeConfig] = None) -> Dict[str, object]:
        """Return the key-values that tie a plan status to its request."""
        cfg = cfg or self._config
        return {'plan_id': job.id, 'source': job.source, 'planner': cfg.planner,
                'goal_stamp': conv.format_stamp(job.goal.header.stamp),
                'goal_received': job.received,
                'world_reruns': job.reruns}

    def _finish(self, job: _Job, state: Optional[_WorldState], *,
                result: Optional[PlanResult] = None, error: Optional[PlanningError] = None,
                values: Optional[Dict[str, object]] = None, goal_q=None) -> None:
        """Answer a job: response or plan topic, markers, diagnostics and the log."""
        cfg = self._config
        values = values or {'plan_id': job.id, 'source': job.source}
        stamp = self._now()
        path_msg = self._empty_path()
        # After SIGINT the context is gone and /rosout with it: stay quiet then.
        quiet = not self.context.ok()
        if result is not None:
            path_msg = conv.path_to_msg(result.path, frame_id=cfg.map_frame, stamp=stamp,
                                        goal_orientation=goal_q,
                                        pitch=cfg.path_orientation == 'yaw_pitch')
            self._publish(self._plan_pub, path_msg)
            res = state.world.resolution if state is not None else 0.5
            self._publish(self._markers_pub, conv.marker_array(
                self._world_markers, conv.plan_markers(result.path, frame_id=cfg.map_frame,
                                                       stamp=stamp, resolution=res)))
            if not quiet:
                self.get_logger().info(
                    f'plan {job.id} ({job.source}): {result.length:.3f} m, {len(result.path)} '
                    f'poses, {result.iterations} iterations, convergence iteration '
                    f'{result.convergence_iteration()}, {result.planning_time:.3f} s'
                    + (f' (stopped by {result.stopped_by})' if result.stopped_by else ''))
        elif not quiet:
            assert error is not None
            text = f'plan {job.id} ({job.source}) failed: {error.code}: {error}'
            # Two call sites: rclpy refuses one call site with two severities.
            if error.code == 'CANCELLED':
                # Throttled: a goal stream (RViz, a 50 Hz storm) would flood /rosout;
                # every preemption still has its /diagnostics status.
                self.get_logger().warn(text, throttle_duration_sec=1.0)
            else:
                self.get_logger().error(text)
        if job.source == 'service':
            job.response = path_msg
            job.done.set()
        self._publish_status(conv.plan_status(name=f'{self.get_name()}: plan',
                                              hardware_id='pfaco_ros', values=values,
                                              result=result, error=error))

    def _on_iteration(self, plan_id: int, stats: IterationStats) -> None:
        self._publish(self._convergence_pub, conv.convergence_msg(plan_id, stats))
        if self.context.ok():
            self.get_logger().debug(f'plan {plan_id}: iteration {stats.iteration}, best '
                                    f'{stats.best_length:.3f} m, {stats.arrived} ants arrived',
                                    throttle_duration_sec=1.0)

    # --------------------------------------------------------------- helpers
    def _now(self):
        return self.get_clock().now().to_msg()

    def _empty_path(self) -> Path:
        msg = Path()
        msg.header.frame_id = self._config.map_frame
        msg.header.stamp = self._now()
        return msg

    def _publish(self, publisher, msg) -> None:
        """Publish, unless the node is going down (then a closed context is expected)."""
        if not self.context.ok():
            return
        try:
            publisher.publish(msg)
        except Exception as exc:  # rclpy raises several types when shut down
            if self.context.ok():
                self.get_logger().error(f'cannot publish on {publisher.topic_name}: {exc!r}')

    def _publish_status(self, status: DiagnosticStatus) -> None:
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._now()
        self._publish(self._diagnostics_pub, msg)

    def _callback_error(self, what: str, exc: Exception) -> None:
        """Report a bug met by a callback as a refused input; never raise."""
        try:
            self._input_error(what, PlanningError(f'internal error: {exc!r}'))
        except Exception:  # reporting failed too (e.g. shutting down): stay up
            pass

    def _input_error(self, topic: str, exc: PlanningError) -> None:
        """Report a refused input: log (throttled) and an ERROR status; the node goes on."""
        self.get_logger().error(f'{topic} refused: {exc.code}: {exc}', throttle_duration_sec=1.0)
        status = DiagnosticStatus(level=DiagnosticStatus.ERROR,
                                  name=f'{self.get_name()}: input',
                                  message=f'{topic} refused: {exc.code}: {exc}',
                                  hardware_id='pfaco_ros')
        status.values = [KeyValue(key='topic', value=topic),
                         KeyValue(key='error_code', value=exc.code)]
        self._publish_status(status)

    # -------------------------------------------------------------- shutdown
    def stop(self, timeout: float = 5.0) -> None:
        """Cancel the running plan, answer waiting calls with an empty path, join the worker."""
        with self._wake:
            self._stop.set()
            self._cancel_locked('shutdown')
            pending = list(self._service_jobs)
            self._service_jobs.clear()
            self._topic_job = None
            self._wake.notify_all()
        for job in pending:
            job.done.set()
        if self._worker.is_alive() and self._worker is not threading.current_thread():
            self._worker.join(timeout)
            if self._worker.is_alive() and self.context.ok():
                self.get_logger().warn(f'the planner thread did not stop within {timeout} s')

    def planning_stopped(self) -> bool:
        """Return True if no plan runs: the worker has ended, or it only warms up/prepares."""
        # No lock: the forced exit asks this, and must not wait on a thread that is stuck.
        return not self._worker.is_alive() or self._current is None

    def destroy_node(self) -> None:
        """Stop and join the worker, then destroy the node."""
        self.stop()
        super().destroy_node()
