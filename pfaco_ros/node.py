"""The ROS 2 planner node: ``ros2 run pfaco_ros planner_node``.

Wiring only: messages are converted by :mod:`pfaco_ros.conversions`, what runs when is
decided by :class:`pfaco_ros.core.scheduler.Scheduler` (ROS-free, with its own unit
tests), plans run in one worker thread, results go back out as messages. See
docs/ros_interface.md for the interface and the scheduler's docstring for the policy
(queues, preemption, world versions and reruns).

Concurrency, in short: subscriptions run in one mutually exclusive callback group and
only convert and hand over to the scheduler; they never plan. ``plan_path`` runs in a
reentrant group: each call queues a job and waits on its own ``threading.Event``
(completed by the worker, never by the executor), so the other callbacks keep being
served. A bug met by a callback is reported (code ``UNKNOWN``) instead of raised: rclpy
would re-raise it from ``spin()`` and end the node.
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
import os
import threading
import time
from typing import Any, Callable, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from nav_msgs.srv import GetPlan
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_policy_name_from_kind,
                       qos_profile_sensor_data, QoSProfile, ReliabilityPolicy)
from rclpy.qos_overriding_options import QoSOverridingOptions, QoSPolicyKind
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from . import conversions as conv
from .core.errors import PlanningCancelledError, PlanningError, SettingsError
from .core.goal_tolerance import resolve_goal, resolve_start, with_leg
from .core.planner import Planner
from .core.polyline import path_length
from .core.result import IterationStats, PlanResult
from .core.scheduler import (CancelReason, FlightEvent, Job, Scheduler, Source, Task, TaskKind,
                             Verdict, WorldSource, WorldState)
from .core.warmup import warm_up
from .core.world import load_world_file, World
from .lifecycle import ManagedPlanner
from .parameters import all_specs, NodeConfig

#: Threads of the executor in ``main()``. Each ``plan_path`` call waiting for its plan
#: holds one (blocked on an event, using no CPU), so this many minus one calls can wait
#: while topics are still served; further calls, and then topic callbacks, queue until a
#: call is answered.
EXECUTOR_THREADS = 16
#: A new world with other cells cancels a running plan and reruns it on the new world
#: at most this many times per request; after that the request finishes on the
#: (immutable) world it runs on, so a stream of worlds faster than a plan cannot starve
#: a request.
MAX_WORLD_RERUNS = 2


class NoMapError(PlanningError):
    """There is no world to plan in yet."""

    code = 'NO_MAP'


@dataclass(frozen=True)
class _Request:
    """What a job plans: the messages of a goal_pose or plan_path request."""

    goal: PoseStamped
    start: Optional[PoseStamped]
    tolerance: float
    received: str = ''
    """When the node's callback took the request (``sec.nanosec``, the node's clock)."""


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
                refusal = self._refusal(what)
                if refusal is not None:
                    self._input_error(what, refusal)
                    return
                method(self, msg)
            except Exception as exc:  # the node must survive any message
                self._callback_error(what, exc)
        return callback
    return decorate


class PlannerNode(ManagedPlanner):
    """PFACO path planner: maps and goals in, collision-free paths out."""

    def __init__(self, node_name: str = 'planner_node', **kwargs: Any) -> None:
        self._init_node(node_name, **kwargs)
        self._lock = threading.Lock()
        self._world_markers: List[Marker] = []
        self._marker_obstacles = conv.MarkerObstacles()

        specs = all_specs(_default_world())
        self._param_names = [s.name for s in specs]
        self.declare_parameters('', [(s.name, s.default, s.descriptor()) for s in specs])
        self._config = NodeConfig.from_values(self._parameter_values())
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._scheduler = Scheduler(max_world_reruns=MAX_WORLD_RERUNS,
                                    replan_request=self._replan_request,
                                    flight=self._config.flight)
        self._init_lifecycle(managed=self._config.lifecycle)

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
        # Best effort matches every publisher (PX4 / MAVROS odometry is best effort).
        self._odom_sub = self._input(Odometry, 'odom', self._on_odom, qos_profile_sensor_data,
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
        self._cancel_service = self.create_service(Trigger, '~/cancel', self._on_cancel,
                                                   callback_group=self._topics)

        self._start_lifecycle(autostart=self._config.autostart)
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
        self._publish_status(conv.input_warning_status(
            name=f'{self._status_name}: input', hardware_id='pfaco_ros',
            topic=self.resolve_topic_name(topic), text=f'{topic}: {text}', values=values))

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
        self._scheduler.configure_flight(config.flight)
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{p.name}={p.value}' for p in ours) + ' (used from the next plan or message)')

    @property
    def config(self) -> NodeConfig:
        """Return the validated parameters in use."""
        return self._config

    @property
    def scheduler(self) -> Scheduler:
        """Return the scheduler: which world is prepared, the last start, waiting goals."""
        return self._scheduler

    @property
    def worker_alive(self) -> bool:
        """Return True while the planner thread runs (it ends with :meth:`stop`)."""
        return self._worker.is_alive()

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
        self._set_world(world, WorldSource.WORLD_FILE,
                        'world_file ' + os.path.basename(cfg.world_file))

    def _drop_world(self) -> None:
        """Forget the world, its planner, the start, the active goal and the marker set."""
        self._scheduler.drop_world()
        with self._lock:
            self._world_markers = []
            self._marker_obstacles = conv.MarkerObstacles()

    def _cancel_plans(self, reason: str) -> None:
        """Cancel the running plan and clear the active goal (lifecycle deactivate)."""
        self._scheduler.cancel_running(CancelReason(reason))
        self._scheduler.clear()

    def _set_world(self, world: World, source: WorldSource, label: str = '',
                   summary: str = '') -> None:
        state = self._scheduler.set_world(world, source, label, summary)
        self.get_logger().info(f'new world from {state.label}: {world.ndim}D, '
                               f'{"x".join(map(str, world.shape))} cells'
                               + (f'; {summary}' if summary else ''))

    @_guarded(WorldSource.MAP)
    def _on_map(self, msg: OccupancyGrid) -> None:
        cfg = self._config
        try:
            world = conv.grid_to_world(msg, map_frame=cfg.map_frame,
                                       occupied_threshold=cfg.occupied_threshold,
                                       allow_unknown=cfg.allow_unknown,
                                       robot_radius=cfg.robot_radius, max_cells=cfg.max_cells)
        except PlanningError as exc:
            self._input_error(WorldSource.MAP, exc)
            return
        self._set_world(world, WorldSource.MAP)

    @_guarded(WorldSource.OBSTACLES)
    def _on_obstacles(self, msg: PointCloud2) -> None:
        cfg = self._config
        try:
            world, summary = conv.cloud_to_world(
                msg, map_frame=cfg.map_frame, bounds_min=cfg.bounds_min,
                bounds_max=cfg.bounds_max, resolution=cfg.resolution,
                robot_radius=cfg.robot_radius, max_cells=cfg.max_cells)
        except PlanningError as exc:
            self._input_error(WorldSource.OBSTACLES, exc)
            return
        if summary.outside or summary.non_finite:
            self.get_logger().warn(f'obstacles: {summary}', throttle_duration_sec=10.0)
        self._set_world(world, WorldSource.OBSTACLES, summary=str(summary))

    @_guarded(WorldSource.OBSTACLE_MARKERS)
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
            self._input_error(WorldSource.OBSTACLE_MARKERS, exc)
            return
        self._marker_obstacles = obstacles
        summary = f'{len(world.boxes)} boxes'
        if ignored:
            summary += f', {ignored} markers of other types ignored'
        self._set_world(world, WorldSource.OBSTACLE_MARKERS, summary=summary)

    # ------------------------------------------------------------ requests
    @_guarded('start_pose')
    def _on_start(self, msg: PoseStamped) -> None:
        self._vehicle_at(msg, 'start_pose')

    @_guarded('odom')
    def _on_odom(self, msg: Odometry) -> None:
        self._vehicle_at(PoseStamped(header=msg.header, pose=msg.pose.pose), 'odom')

    def _vehicle_at(self, msg: PoseStamped, topic: str) -> None:
        """Take the vehicle's position: the next start, and the flight loop's position."""
        try:
            conv.check_pose(msg, map_frame=self._config.map_frame, what=topic)
        except PlanningError as exc:
            self._input_error(topic, exc)
            return
        self._scheduler.set_start(msg)
        p = msg.pose.position
        reached = self._scheduler.set_position([p.x, p.y, p.z])
        if reached is not None:
            self._flight_status(FlightEvent.REACHED, reached.number)

    def _reach(self) -> float:
        """Return the distance within which the active goal counts as reached [m]."""
        prepared = self._scheduler.prepared
        half_cell = 0.5 * prepared.world.resolution if prepared is not None else 0.0
        return max(self._config.goal_tolerance, half_cell)

    def _on_cancel(self, request: Trigger.Request,
                   response: Trigger.Response) -> Trigger.Response:
        cleared = self._scheduler.clear()
        response.success = cleared is not None
        response.message = (f'goal {cleared.number} cleared' if cleared is not None
                            else 'no active goal')
        if cleared is not None:
            self._flight_status(FlightEvent.CLEARED, cleared.number)
        return response

    @_guarded('goal_pose')
    def _on_goal(self, msg: PoseStamped) -> None:
        cfg = self._config
        try:
            conv.check_pose(msg, map_frame=cfg.map_frame, what='goal_pose')
        except PlanningError as exc:
            self._input_error('goal_pose', exc)
            return
        p = msg.pose.position
        job = self._scheduler.submit_goal(_Request(msg, self._scheduler.start,
                                                   cfg.goal_tolerance,
                                                   conv.format_stamp(self._now())),
                                          point=[p.x, p.y, p.z], reach=self._reach())
        if job is not None:
            self._flight_status(FlightEvent.ACTIVE, job.goal, plan_id=job.id)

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
        goal = request.goal.pose.position
        track = self._config.flight.track_service_goals
        job = self._scheduler.submit_call(
            _Request(request.goal, request.start, float(request.tolerance)),
            point=[goal.x, goal.y, goal.z] if track else None, reach=self._reach())
        if job.goal:
            self._flight_status(FlightEvent.ACTIVE, job.goal, plan_id=job.id)
        # Wait on this call's own event (set by the worker); the executor's other
        # threads keep serving topics and other calls meanwhile.
        while not job.done.wait(0.5):
            if self._scheduler.stopped or not self._worker.is_alive():
                break
        response.plan = job.response or self._empty_path()
        return response

    # ---------------------------------------------------------------- worker
    def _work(self) -> None:
        warmed = False
        while (task := self._scheduler.next_task()) is not None:
            try:
                if task.kind is TaskKind.PREPARE:
                    self._prepare(task.state, task.planner)
                    if not warmed:
                        self._warm_up()
                        warmed = True
                elif task.kind is TaskKind.MONITOR:
                    self._monitor(task)
                else:
                    self._run(task.job, task.state, task.planner)
            except Exception as exc:  # the worker must survive any bug
                self._internal_error(task.job, task.state, exc)

    def _monitor(self, task: Task) -> None:
        """Check the rest of the active plan against the new world (fcl)."""
        if self._scheduler.monitor(task) is FlightEvent.BLOCKED:
            self._flight_status(FlightEvent.BLOCKED, task.goal, world=task.state.key)
            if self.context.ok():
                self.get_logger().info(f'goal {task.goal}: the plan is blocked in world '
                                       f'{task.state.key}: replanning from the vehicle')

    def _replan_request(self, request: _Request, position) -> _Request:
        """Return the request of a replan: from the vehicle to the active goal."""
        start = conv.point_to_pose(position, self._config.map_frame, self._now())
        return _Request(request.goal, start, request.tolerance, request.received)

    def _internal_error(self, job: Optional[Job], state: Optional[WorldState],
                        exc: Exception) -> None:
        """Report a bug met by the worker and answer the job; never raise."""
        self._scheduler.release()
        try:
            if self.context.ok():
                self.get_logger().error(f'internal error in the planner thread: {exc!r}')
            if job is not None:
                self._finish(job, state, error=PlanningError(f'internal error: {exc!r}'),
                             values=self._job_values(job, self._config))
        except Exception:  # reporting failed too: at least release a waiting call
            pass
        finally:
            if job is not None:
                job.done.set()

    def _prepare(self, state: WorldState, planner: Optional[Planner]) -> None:
        """Build the planner (move graph, components, fcl) and markers of a new world.

        ``planner`` is the prepared one when the world's obstacles did not change.
        """
        t0 = time.perf_counter()
        if planner is not None:
            self._scheduler.set_prepared(state, planner)
            self._publish_status(conv.world_status(
                name=f'{self._status_name}: world', hardware_id='pfaco_ros', state=state,
                setup_time=time.perf_counter() - t0))
            return
        try:
            planner = Planner(state.world)
        except Exception as exc:  # e.g. out of memory: plans answer NO_MAP until a new world
            with self._lock:
                self._world_markers = []
            self._scheduler.set_prepared(state, None)
            self._input_error(state.source, NoMapError(f'cannot prepare the world: {exc!r}'))
            return
        markers = conv.world_markers(state.world, stamp=self._now())
        with self._lock:
            self._world_markers = markers
        self._scheduler.set_prepared(state, planner)
        self._publish(self._markers_pub, conv.marker_array(markers, []))
        self._publish_status(conv.world_status(
            name=f'{self._status_name}: world', hardware_id='pfaco_ros', state=state,
            setup_time=time.perf_counter() - t0))

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels before the first real plan."""
        cfg = self._config
        t0 = time.perf_counter()
        try:
            warm_up((cfg.planner,), settings=cfg.settings, smooth=cfg.smooth,
                    cancel=lambda: self._scheduler.stopped)
        except (PlanningError, TypeError, ValueError) as exc:
            self.get_logger().debug(f'warm-up plan failed: {exc}')
        self.get_logger().debug(f'warm-up took {time.perf_counter() - t0:.2f} s')

    def _run(self, job: Job, state: Optional[WorldState],
             planner: Optional[Planner]) -> None:
        """Run one job on the prepared world; answer it unless the scheduler reruns it."""
        cfg = self._config
        values = self._job_values(job, cfg)
        # With goal_stamp and goal_received: where a goal's time goes (bench/storm_timeline).
        values['plan_started'] = conv.format_stamp(self._now())
        result: Optional[PlanResult] = None
        error: Optional[PlanningError] = None
        goal_q = None
        try:
            if (refusal := self._refusal('plan')) is not None:  # lifecycle: not active
                raise refusal
            if planner is None or state is None:
                raise NoMapError('no world yet: publish map, obstacles or obstacle_markers, or '
                                 'set world_file')
            values['world'] = state.key
            goal_q = conv.check_pose(job.request.goal, map_frame=cfg.map_frame, what='goal')
            result = self._plan(job, state, planner, cfg, values, goal_q)
        except PlanningError as exc:
            error = exc
        verdict = self._scheduler.settle(job)
        if verdict is Verdict.RERUN:
            if self.context.ok():
                self.get_logger().info(f"plan {values['plan_id']}: the world changed, "
                                       f'planning again on the new one as plan {job.id}')
            return
        if verdict is Verdict.PREEMPTED:
            result, error = None, PlanningCancelledError('preempted by a newer goal')
        elif verdict is Verdict.SHUTDOWN:
            result, error = None, PlanningCancelledError('the node is shutting down')
        elif verdict is Verdict.DEACTIVATED:
            result, error = None, PlanningCancelledError('the node was deactivated (lifecycle)')
        self._finish(job, state, result=result, error=error, values=values, goal_q=goal_q)

    def _plan(self, job: Job, state: WorldState, planner: Planner, cfg: NodeConfig,
              values: Dict[str, object], goal_q) -> PlanResult:
        """Convert the request to core points and plan; raise the core's domain errors."""
        start, goal = conv.request_points(job.request.goal, job.request.start,
                                          map_frame=cfg.map_frame, ndim=planner.world.ndim,
                                          default_start=planner.world.start)
        values['start'], values['goal'] = conv.format_point(start), conv.format_point(goal)
        leg = None
        if job.source is Source.REPLAN:      # a vehicle mid-flight: maybe in a grazed cell
            start, leg = resolve_start(planner, start, 2.0 * planner.world.resolution)
        target, moved = resolve_goal(planner, start, goal, job.request.tolerance)
        if moved > 0.0:
            values['goal_moved_m'] = f'{moved:.4f}'
            values['goal_used'] = conv.format_point(target)
        plan_id = job.id
        warm = self._scheduler.warm_start(job, planner.world)
        values['warm_start'] = str(warm is not None).lower()
        anytime = (self._anytime(job, state, cfg, goal_q, leg)
                   if cfg.anytime and not job.periodic else None)
        result = planner.plan(
            start, target, planner=cfg.planner, settings=cfg.settings,
            seed=cfg.seed if cfg.seed >= 0 else None, smooth=cfg.smooth,
            cancel=self._scheduler.cancelled, time_budget=cfg.max_planning_time,
            callback=lambda stats: self._on_iteration(plan_id, stats), warm=warm,
            improved=anytime)
        return result if leg is None else with_leg(result, leg)

    def _anytime(self, job: Job, state: WorldState, cfg: NodeConfig, goal_q,
                 leg) -> Callable:
        """Return the sink of anytime paths: publish them on plan, rate-limited.

        A published path is what the vehicle flies: it becomes the active plan (and is
        monitored) until a better one comes.
        """
        t0 = time.monotonic()
        sent: List[float] = []

        def improved(path) -> None:
            if leg is not None:
                path = np.vstack([leg, path])
            now = time.monotonic()
            if sent and now - sent[-1] < cfg.anytime_period:
                return
            kind = 'improvement' if sent else 'first'
            sent.append(now)
            self._scheduler.take_plan(job, path, state.version)
            self._publish(self._plan_pub, conv.path_to_msg(
                path, frame_id=cfg.map_frame, stamp=self._now(), goal_orientation=goal_q,
                pitch=cfg.path_orientation == 'yaw_pitch'))
            self._publish_status(conv.anytime_status(
                name=f'{self._status_name}: anytime', hardware_id='pfaco_ros', kind=kind,
                values={**self._job_values(job, cfg), 'length_m': f'{path_length(path):.4f}',
                        'elapsed_s': f'{now - t0:.4f}'}))
        return improved

    def _job_values(self, job: Job, cfg: NodeConfig) -> Dict[str, object]:
        """Return the key-values that tie a plan status to its request."""
        values = {'plan_id': job.id, 'source': job.source, 'planner': cfg.planner,
                  'goal_stamp': conv.format_stamp(job.request.goal.header.stamp),
                  'goal_received': job.request.received, 'world_reruns': job.reruns}
        if job.goal:
            values['flight_goal'] = job.goal
        return values

    def _finish(self, job: Job, state: Optional[WorldState], *, values: Dict[str, object],
                result: Optional[PlanResult] = None, error: Optional[PlanningError] = None,
                goal_q=None) -> None:
        """Answer a job: response or plan topic, markers, diagnostics and the log."""
        cfg = self._config
        stamp = self._now()
        path_msg = self._empty_path()
        # After SIGINT the context is gone and /rosout with it: stay quiet then.
        quiet = not self.context.ok()
        event = None
        if result is not None:
            event = self._scheduler.take_plan(job, result.path, state.version, result.warm,
                                              state.world)
            if event is not None:
                values['flight'] = event
            if cfg.anytime:
                values['anytime'] = 'final'
            path_msg = conv.path_to_msg(result.path, frame_id=cfg.map_frame, stamp=stamp,
                                        goal_orientation=goal_q,
                                        pitch=cfg.path_orientation == 'yaw_pitch')
        if event is FlightEvent.KEPT:
            pass                      # a periodic replan not shorter enough: not flown
        elif result is not None:
            self._publish(self._plan_pub, path_msg)
            self._publish(self._markers_pub, conv.marker_array(
                self._world_markers, conv.plan_markers(result.path, frame_id=cfg.map_frame,
                                                       stamp=stamp,
                                                       resolution=state.world.resolution)))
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
        if job.source is Source.SERVICE:
            job.response = path_msg
            job.done.set()
        self._publish_status(conv.plan_status(name=f'{self._status_name}: plan',
                                              hardware_id='pfaco_ros', values=values,
                                              result=result, error=error))

    def _on_iteration(self, plan_id: int, stats: IterationStats) -> None:
        self._publish(self._convergence_pub, conv.convergence_msg(plan_id, stats))
        # A new world is checked against the flown plan now, not after this run.
        try:
            while (task := self._scheduler.side_task()) is not None:
                if task.kind is TaskKind.PREPARE:
                    self._prepare(task.state, task.planner)
                else:
                    self._monitor(task)
        except Exception as exc:  # the running plan must not die of it
            if self.context.ok():
                self.get_logger().error(f'plan monitoring failed: {exc!r}')
        if self.context.ok():
            self.get_logger().debug(f'plan {plan_id}: iteration {stats.iteration}, best '
                                    f'{stats.best_length:.3f} m, {stats.arrived} ants arrived',
                                    throttle_duration_sec=1.0)

    # --------------------------------------------------------------- helpers
    @property
    def _status_name(self) -> str:
        """Return the node as /diagnostics names it: 'uav1/planner_node' in /uav1."""
        return self.get_fully_qualified_name().lstrip('/')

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

    def _flight_status(self, event: FlightEvent, goal: int, **values: object) -> None:
        self._publish_status(conv.flight_status(name=f'{self._status_name}: flight',
                                                hardware_id='pfaco_ros', event=event,
                                                values={'flight_goal': goal, **values}))

    def _input_error(self, topic: str, exc: PlanningError) -> None:
        """Report a refused input: log (throttled) and an ERROR status; the node goes on."""
        self.get_logger().error(f'{topic} refused: {exc.code}: {exc}', throttle_duration_sec=1.0)
        self._publish_status(conv.input_status(name=f'{self._status_name}: input',
                                               hardware_id='pfaco_ros', topic=str(topic),
                                               error=exc))

    # -------------------------------------------------------------- shutdown
    def stop(self, timeout: float = 5.0) -> None:
        """Cancel the running plan, answer waiting calls with an empty path, join the worker."""
        self._scheduler.stop()
        if self._worker.is_alive() and self._worker is not threading.current_thread():
            self._worker.join(timeout)
            if self._worker.is_alive() and self.context.ok():
                self.get_logger().warn(f'the planner thread did not stop within {timeout} s')

    def planning_stopped(self) -> bool:
        """Return True if no plan runs: the worker has ended, or it only warms up/prepares."""
        # No lock: the forced exit asks this, and must not wait on a thread that is stuck.
        return not self._worker.is_alive() or self._scheduler.running is None

    def destroy_node(self) -> None:
        """Stop and join the worker, then destroy the node."""
        self.stop()
        super().destroy_node()
