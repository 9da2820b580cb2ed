"""The ROS 2 planner node: ``ros2 run pfaco_ros planner_node``.

Wiring only: parameters, topics, services and callbacks that convert and hand over.
Messages are converted by :mod:`pfaco_ros.conversions`, what runs when is decided by
:class:`pfaco_ros.core.scheduler.Scheduler` (ROS-free, with its own unit tests), plans run
in the thread of :mod:`pfaco_ros.worker`, results go out through
:mod:`pfaco_ros.outputs`, QoS profiles are in :mod:`pfaco_ros.qos`. See
docs/ros_interface.md for the interface and the scheduler's docstring for the policy
(queues, preemption, world versions and reruns).

Concurrency, in short: ``planner_node`` spins one thread (rclpy's ``EventsExecutor``,
:func:`pfaco_ros.spinner.node_executor`), and no callback holds it for long: poses and
goals are converted and handed to the scheduler at once; world messages are converted by
the inbox's thread, in arrival order (:class:`pfaco_ros.offload.Inbox`); a ``plan_path``
call queues a job (or joins the one of an identical call still waiting) and returns, and
a thread of :class:`pfaco_ros.offload.DeferredService` waits on the job's own
``threading.Event`` (completed by the worker) and sends the answer. They never plan.
The callback groups keep the same rules on a multi-threaded executor. A bug met by a
callback is reported (code ``UNKNOWN``) instead of raised: rclpy would re-raise it from
``spin()`` and end the node.
"""

from __future__ import annotations

import functools
import os
import threading
from typing import Any, Callable, Dict, Optional, Union

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from nav_msgs.srv import GetPlan
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.qos import qos_profile_sensor_data, QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from . import conversions as conv
from .core.errors import PlanningError
from .core.scheduler import CancelReason, FlightEvent, Scheduler, WorldSource
from .core.world import World
from .lifecycle import ManagedPlanner
from .offload import Deferred, DeferredService, Inbox
from .outputs import Outputs
from .parameters import all_specs, change_text, check_change, NodeConfig
from .qos import (latched, publisher, reliable, subscribe, UNHEARD_CHECK_PERIOD,
                  UnheardPublishers)
from .worker import PlanWorker, replan_request, Request

#: Threads that wait for the plans of ``plan_path`` calls and send the answers (each
#: blocked on its job's event, using no CPU; started as calls come). Calls beyond this many
#: at once are planned all the same; their answers wait for a free thread. Topics never
#: wait for calls.
ANSWER_THREADS = 64


def _default_world() -> str:
    try:
        from .resources import default_world_path
        return default_world_path()
    except OSError:  # not installed, or no ament index at all (AMENT_PREFIX_PATH unset)
        return ''


def _guarded(what: str) -> Callable:
    """Decorate a subscription callback so that neither a refusal nor a bug stops the node.

    A domain error the callback raises (the message is refused, or the node is not
    active) is reported as a refused input of ``what`` with its code. rclpy's executor
    re-raises any other exception from ``spin()``, which would end the process; instead
    it is reported the same way (code ``UNKNOWN``) and the node keeps serving with its
    previous world, start and plan.
    """
    def decorate(method: Callable) -> Callable:
        @functools.wraps(method)
        def callback(self: 'PlannerNode', msg: Any) -> None:
            try:
                try:
                    refusal = self._refusal(what)
                    if refusal is not None:
                        raise refusal
                    method(self, msg)
                except PlanningError as exc:  # refused: the node goes on
                    self._out.input_error(what, exc)
            except Exception as exc:  # the node must survive any message
                self._out.callback_error(what, exc)
        return callback
    return decorate


class PlannerNode(ManagedPlanner):
    """PFACO path planner: maps and goals in, collision-free paths out."""

    def __init__(self, node_name: str = 'planner_node', **kwargs: Any) -> None:
        self._init_node(node_name, **kwargs)
        self._lock = threading.Lock()
        #: Held by a world message from its last state check to its world being set, and
        #: by cleanup while it drops the world (and the marker set): a conversion that
        #: ends during cleanup cannot set its world after it.
        self._world_lock = threading.Lock()
        self._marker_obstacles = conv.MarkerObstacles()
        # World messages are converted here, off the executor's thread (offload.py).
        self._inbox = Inbox()

        specs = all_specs(_default_world())
        self._param_names = [s.name for s in specs]
        self.declare_parameters('', [(s.name, s.default, s.descriptor()) for s in specs])
        self._config = NodeConfig.from_values(self._parameter_values())
        self.add_on_set_parameters_callback(
            lambda params: check_change(self._parameter_values(), params))
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._scheduler = Scheduler(replan_request=self._replan_request,
                                    flight=self._config.flight)
        self._init_lifecycle(managed=self._config.lifecycle)

        self._topics = MutuallyExclusiveCallbackGroup()
        # Poses apart from worlds: a goal is taken while a map or cloud is converted
        # (tens of ms to seconds), in order with the start poses.
        self._poses = MutuallyExclusiveCallbackGroup()
        self._calls = ReentrantCallbackGroup()
        self._out = Outputs(
            self, plan=publisher(self, Path, 'plan', latched()),
            convergence=publisher(self, Float64MultiArray, '~/convergence', reliable(100)),
            # A listener that matches late still gets the standing input warnings.
            diagnostics=publisher(self, DiagnosticArray, '/diagnostics', reliable(10),
                                  matched=self._on_diagnostics_matched),
            markers=publisher(self, MarkerArray, '~/markers', latched()),
            plan_markers=publisher(self, MarkerArray, '~/plan_markers', latched()))
        # Publishers an input cannot hear, from the graph too, not from the one-shot event
        # alone (pfaco_ros.qos). The first check runs once the node spins.
        self._unheard = UnheardPublishers(self, self._out.input_warning)
        self._map_sub = self._world_input(OccupancyGrid, 'map', self._on_map, latched())
        # A cloud is a map too (OctoMap's occupied cells): reliable, so a multi-MB cloud
        # is repaired fragment by fragment instead of lost whole (README, QoS).
        self._obstacles_sub = self._world_input(PointCloud2, 'obstacles', self._on_obstacles,
                                                reliable(1))
        self._markers_sub = self._world_input(MarkerArray, 'obstacle_markers',
                                              self._on_obstacle_markers, reliable(10))
        self._start_sub = self._input(PoseStamped, 'start_pose', self._on_start,
                                      reliable(10), self._poses)
        self._goal_sub = self._input(PoseStamped, 'goal_pose', self._on_goal, reliable(10),
                                     self._poses)
        # Best effort matches every publisher (PX4 / MAVROS odometry is best effort).
        self._odom_sub = self._input(Odometry, 'odom', self._on_odom, qos_profile_sensor_data,
                                     self._poses)
        self._service = self.create_service(GetPlan, 'plan_path', self._on_plan_path,
                                            qos_profile=reliable(100),
                                            callback_group=self._calls)
        self._answers = DeferredService(
            self._service, ANSWER_THREADS,
            failed=lambda exc: self._out.callback_error('plan_path', exc))
        self._cancel_service = self.create_service(Trigger, '~/cancel', self._on_cancel,
                                                   callback_group=self._topics)

        self._unheard_timer = self.create_timer(UNHEARD_CHECK_PERIOD, self._unheard.check,
                                                callback_group=self._topics)
        self._start_lifecycle(autostart=self._config.autostart)
        self._worker = PlanWorker(self, self._scheduler, self._out, self._refusal,
                                  threads=self._config.planner_threads)
        self._worker.start()
        self.get_logger().info(
            f'planning with {self._config.planner} in frame {self._config.map_frame!r}; '
            f"service '{self._service.srv_name}', goals on '{self._goal_sub.topic_name}'")

    # ------------------------------------------------------------------ QoS
    def _on_diagnostics_matched(self, info) -> None:
        if info.current_count_change > 0 and getattr(self, '_unheard', None) is not None:
            self._unheard.repeat()

    def _input(self, msg_type, topic: str, callback: Callable, qos: QoSProfile,
               group: Optional[MutuallyExclusiveCallbackGroup] = None):
        """Subscribe to an input; a publisher it cannot hear, or lost data, is reported."""
        return subscribe(self, msg_type, topic, callback, qos, group=group or self._topics,
                         warn=self._out.input_warning, unheard=self._unheard)

    def _world_input(self, msg_type, topic: str, handler: Callable, qos: QoSProfile):
        """Subscribe to a world input whose messages ``handler`` converts on the inbox's thread."""
        sub = self._input(msg_type, topic, self._inbox.callback(topic, handler), qos)
        self._inbox.keep_as(topic, sub)
        return sub

    # ------------------------------------------------------------ parameters
    def _parameter_values(self) -> Dict[str, Any]:
        return {name: self.get_parameter(name).value for name in self._param_names}

    def _apply_parameters(self, params) -> None:
        ours = [p for p in params if p.name in self._param_names]
        if not ours:
            return
        config = NodeConfig.from_values(self._parameter_values())
        with self._lock:
            self._config = config
        self._scheduler.configure_flight(config.flight)
        self.get_logger().info(change_text(ours))

    @property
    def config(self) -> NodeConfig:
        """Return the validated parameters in use."""
        return self._config

    @property
    def scheduler(self) -> Scheduler:
        """Return the scheduler: which world is prepared, the last start, waiting goals."""
        return self._scheduler

    @property
    def warmed_up(self) -> bool:
        """Return True once the planner's kernels are warm (compiled, or their warm-up failed)."""
        return self._worker.warmed_up.is_set()

    @property
    def worker_alive(self) -> bool:
        """Return True while the planner thread runs (it ends with :meth:`stop`)."""
        return self._worker.alive

    # ---------------------------------------------------------------- worlds
    def _load_world_file(self) -> None:
        cfg = self._config
        if not cfg.world_file:
            self.get_logger().info('no world_file: waiting for map, obstacles or '
                                   'obstacle_markers')
            return
        try:
            world = conv.file_to_world(cfg.world_file, map_frame=cfg.map_frame,
                                       max_cells=cfg.max_cells, robot_radius=cfg.robot_radius,
                                       occupied_threshold=cfg.occupied_threshold,
                                       allow_unknown=cfg.allow_unknown,
                                       allow_unknown_3d=cfg.allow_unknown_3d,
                                       resolution=cfg.resolution)
        except PlanningError as exc:  # whatever a file holds, the node starts (NO_MAP)
            self._out.input_error('world_file', exc)
            return
        self._set_world(world, WorldSource.WORLD_FILE,
                        'world_file ' + os.path.basename(cfg.world_file))

    def _drop_world(self) -> None:
        """Forget the world, its planner, the start, the active goal and the marker set."""
        with self._world_lock:
            self._scheduler.drop_world()
            self._worker.drop_markers()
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

    def _take_world(self, world: World, source: WorldSource, summary: str = '',
                    markers: Optional[conv.MarkerObstacles] = None) -> None:
        """Set a world converted from a message, unless its input is refused by now.

        A conversion takes milliseconds to seconds on the inbox's thread, and the node
        may have been cleaned up meanwhile (lifecycle): the state is checked again under
        the lock cleanup drops the world with, so the world (and ``markers``, the marker
        set it was built from) is either set before the drop or refused after it.
        """
        with self._world_lock:
            if (refusal := self._refusal(source)) is not None:
                raise refusal
            if markers is not None:
                self._marker_obstacles = markers
            self._set_world(world, source, summary=summary)

    @_guarded(WorldSource.MAP)
    def _on_map(self, msg: OccupancyGrid) -> None:
        cfg = self._config
        world = conv.grid_to_world(msg, map_frame=cfg.map_frame,
                                   occupied_threshold=cfg.occupied_threshold,
                                   allow_unknown=cfg.allow_unknown,
                                   robot_radius=cfg.robot_radius, max_cells=cfg.max_cells)
        self._take_world(world, WorldSource.MAP)

    @_guarded(WorldSource.OBSTACLES)
    def _on_obstacles(self, msg: PointCloud2) -> None:
        cfg = self._config
        world, summary = conv.cloud_to_world(
            msg, map_frame=cfg.map_frame, bounds_min=cfg.bounds_min, bounds_max=cfg.bounds_max,
            resolution=cfg.resolution, robot_radius=cfg.robot_radius, max_cells=cfg.max_cells)
        if summary.outside or summary.non_finite:
            self.get_logger().warn(f'obstacles: {summary}', throttle_duration_sec=10.0)
        self._take_world(world, WorldSource.OBSTACLES, summary=str(summary))

    @_guarded(WorldSource.OBSTACLE_MARKERS)
    def _on_obstacle_markers(self, msg: MarkerArray) -> None:
        cfg = self._config
        with self._world_lock:
            current = self._marker_obstacles
        obstacles, ignored = current.apply(msg, map_frame=cfg.map_frame)
        world = conv.markers_to_world(obstacles, map_frame=cfg.map_frame,
                                      bounds_min=cfg.bounds_min, bounds_max=cfg.bounds_max,
                                      resolution=cfg.resolution, robot_radius=cfg.robot_radius,
                                      max_cells=cfg.max_cells)
        summary = f'{len(world.boxes)} boxes'
        if ignored:
            summary += f', {ignored} markers of other types ignored'
        self._take_world(world, WorldSource.OBSTACLE_MARKERS, summary, markers=obstacles)

    # ------------------------------------------------------------ requests
    @_guarded('start_pose')
    def _on_start(self, msg: PoseStamped) -> None:
        self._vehicle_at(msg, 'start_pose')

    @_guarded('odom')
    def _on_odom(self, msg: Odometry) -> None:
        self._vehicle_at(PoseStamped(header=msg.header, pose=msg.pose.pose), 'odom')

    def _vehicle_at(self, msg: PoseStamped, topic: str) -> None:
        """Take the vehicle's position: the next start, and the flight loop's position."""
        point = conv.pose_to_point(msg, map_frame=self._config.map_frame, ndim=3, what=topic)
        self._scheduler.set_start(msg)
        reached = self._scheduler.set_position(point)
        if reached is not None:
            self._out.flight(FlightEvent.REACHED, reached.number)

    def _on_cancel(self, request: Trigger.Request,
                   response: Trigger.Response) -> Trigger.Response:
        cleared = self._scheduler.clear()
        response.success = cleared is not None
        response.message = (f'goal {cleared.number} cleared' if cleared is not None
                            else 'no active goal')
        if cleared is not None:
            self._out.flight(FlightEvent.CLEARED, cleared.number)
        return response

    @_guarded('goal_pose')
    def _on_goal(self, msg: PoseStamped) -> None:
        cfg = self._config
        point = conv.pose_to_point(msg, map_frame=cfg.map_frame, ndim=3, what='goal_pose')
        job = self._scheduler.submit_goal(
            Request(msg, self._scheduler.start, cfg.goal_tolerance,
                    conv.format_stamp(self._out.now())),
            point=point, reach=self._scheduler.reach(cfg.goal_tolerance))
        if job is not None:
            self._out.flight(FlightEvent.ACTIVE, job.goal, plan_id=job.id)

    def _on_plan_path(self, request: GetPlan.Request,
                      response: GetPlan.Response) -> Union[Deferred, GetPlan.Response]:
        """Queue the call's job; its answer is sent by a thread of ``_answers`` when planned."""
        try:
            return self._serve_plan_path(request, response)
        except Exception as exc:  # an exception here would end the node: answer instead
            self._out.callback_error('plan_path', exc)
            response.plan = Path()
            return response

    def _serve_plan_path(self, request: GetPlan.Request,
                         response: GetPlan.Response) -> Deferred:
        started = []

        def start() -> Callable[[], Path]:
            goal = request.goal.pose.position
            track = self._config.flight.track_service_goals
            job = self._scheduler.submit_call(
                Request(request.goal, request.start, float(request.tolerance),
                        conv.format_stamp(self._out.now())),
                point=[goal.x, goal.y, goal.z] if track else None,
                reach=self._scheduler.reach(self._config.goal_tolerance))
            started.append(job)
            return functools.partial(self._worker.answer, job)

        # A copy of a request still being planned (a client's re-send after 2 s without
        # an answer, pfaco_ros.service_client) is answered from the same plan.
        wait, joined = self._answers.join(serialize_message(request), start)
        if joined:
            self.get_logger().info('plan_path: an identical request is still being '
                                   'planned: this one gets the same answer')
        elif started[0].goal:
            self._out.flight(FlightEvent.ACTIVE, started[0].goal, plan_id=started[0].id)

        def answer() -> GetPlan.Response:
            response.plan = wait()
            return response
        return Deferred(answer)

    def _replan_request(self, request: Request, position) -> Request:
        """Return the request of a replan: from the vehicle to the active goal."""
        return replan_request(request, position, map_frame=self._config.map_frame,
                              stamp=self._out.now())

    # -------------------------------------------------------------- shutdown
    def stop(self, timeout: float = 5.0,
             on_planner_stopped: Optional[Callable[[], None]] = None) -> None:
        """Cancel the running plan, answer waiting calls with an empty path, join the worker.

        World messages still waiting are dropped; one being converted is given at most
        ``timeout`` [s] too (a conversion cannot be cut short). ``on_planner_stopped`` is
        called once the worker has ended and before that wait: the process's forced exit
        is 0 from then on, so a long conversion cannot turn a clean stop into exit 1.
        """
        self._scheduler.stop()
        if not self._worker.join(timeout) and self.context.ok():
            self.get_logger().warn(f'the planner thread did not stop within {timeout} s')
        if on_planner_stopped is not None and self.planning_stopped():
            on_planner_stopped()
        self._inbox.close(timeout)

    def planning_stopped(self) -> bool:
        """Return True if no plan runs: the worker has ended, or it only warms up/prepares."""
        # No lock: the forced exit asks this, and must not wait on a thread that is stuck.
        return not self._worker.alive or self._scheduler.running is None

    def destroy_node(self) -> None:
        """Stop and join the worker, then destroy the node; no more calls are answered."""
        self.stop()
        self._answers.close()
        super().destroy_node()
