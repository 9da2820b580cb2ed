"""Bad input over DDS: every malformed request, message and parameter gets a clear answer.

A running node is fed the bad inputs of docs/robustness.md one after the other, over its
topics, its service and its parameters. Each answer is checked (a refusal with its code
on ``/diagnostics``, or the domain error of the plan), and after each one a valid
request must be answered correctly, on the world that should then be in force.
"""

import math

from diagnostic_msgs.msg import DiagnosticStatus
from messages import cloud, cube, DEFAULT_MAP, grid, pose, wall_grid, wall_points
from nav_msgs.srv import GetPlan
import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros import conversions as conv
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.world import load_world_file
from pfaco_ros.parameters import all_specs
from planner_harness import SMALL
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointField
from visualization_msgs.msg import Marker, MarkerArray

NAN, INF = math.nan, math.inf
ANSWER = 60.0   # generous: a fresh process may compile numba kernels
LONG = {'colony.ants': 10, 'colony.iterations': 1_000_000, 'colony.patience': 0,
        'max_planning_time': 0.0}

WALLS = [cube('walls', 0, (2.5, 5.5, 3.0), (9.0, 1.0, 6.0)),
         cube('walls', 1, (5.0, 12.0, 3.0), (4.0, 1.0, 6.0))]
# A closed hollow box around (8, 15, 3): six walls 0.5 m thick.
POCKET = [cube('pocket', k, c, s) for k, (c, s) in enumerate([
    ((6.75, 15.0, 3.0), (0.5, 3.0, 3.0)), ((9.25, 15.0, 3.0), (0.5, 3.0, 3.0)),
    ((8.0, 13.75, 3.0), (3.0, 0.5, 3.0)), ((8.0, 16.25, 3.0), (3.0, 0.5, 3.0)),
    ((8.0, 15.0, 1.75), (3.0, 3.0, 0.5)), ((8.0, 15.0, 4.25), (3.0, 3.0, 0.5))])]
IN_POCKET = [8.0, 15.0, 3.0]


# --------------------------------------------------------------------- session
class Session:
    """Feeds one node bad input and checks, after each, that it still plans correctly."""

    def __init__(self, h, with_world: bool = True):
        self.h, self.peer, self.node = h, h.peer, h.node
        self.rows = []
        if not with_world:
            return
        self.world = load_world_file(h.node.config.world_file)
        # The first world's status went out before the peer subscribed: ask the node.
        state = self.peer.wait_for(lambda: h.node.scheduler.prepared, 30, 'the first world')
        self.world_key = state.key
        self.start, self.goal = self.world.start, self.world.goal

    # statuses after a mark, so that two refusals of one topic are told apart
    def mark(self):
        return len(self.peer.statuses)

    def after(self, mark, suffix, **match):
        for s in self.peer.statuses[mark:]:
            if s['_name'].endswith(suffix) and all(s.get(k) == v for k, v in match.items()):
                return s
        return None

    def stamp(self):
        return self.node.get_clock().now().to_msg()

    # ----------------------------------------------------------- the service
    def request(self, start, goal, *, tolerance=0.0, start_kw=None, goal_kw=None):
        stamp = self.stamp()
        req = GetPlan.Request()
        req.start = pose(start, stamp=stamp, **(start_kw or {}))
        req.goal = pose(goal, stamp=stamp, **(goal_kw or {}))
        req.tolerance = float(tolerance)
        return req

    def call(self, req):
        """Call plan_path; return the path (N, 3) and the plan status of the call."""
        assert self.peer.client.wait_for_service(timeout_sec=10.0)
        future = self.peer.client.call_async(req)
        future.goal_stamp = conv.format_stamp(req.goal.header.stamp)
        path_msg, stamp = self.peer.result(future, ANSWER)
        status = self.peer.wait_for(lambda: self.peer.status(': plan', goal_stamp=stamp), 10,
                                    'the plan status')
        return conv.path_to_points(path_msg), status

    def call_refused(self, row, req, code):
        pts, s = self.call(req)
        assert len(pts) == 0, f'{row}: no path expected'
        assert s['_level'] == DiagnosticStatus.ERROR and s['error_code'] == code, (row, s)
        self.rows.append((row, code))
        self.serving(row)
        return s

    def serving(self, row=''):
        """Check that a valid request gets a valid path on the world in force."""
        ndim = self.world.ndim
        pts, s = self.call(self.request(self.start, self.goal))
        assert len(pts) >= 2, f'after {row}: no path ({s["_message"]})'
        assert s['world'] == self.world_key, (row, s['world'], self.world_key)
        assert_allclose(pts[0, :ndim], self.start[:ndim], err_msg=row)
        assert_allclose(pts[-1, :ndim], self.goal[:ndim], err_msg=row)
        assert Planner(self.world).checker.path_free(pts[:, :ndim]), row

    # ------------------------------------------------------------ the topics
    def refused(self, row, topic, publish, code):
        mark = self.mark()
        publish()
        s = self.peer.wait_for(lambda: self.after(mark, ': input', topic=topic), 10,
                               f'{row}: the refusal')
        assert s['error_code'] == code and s['_level'] == DiagnosticStatus.ERROR, (row, s)
        self.rows.append((row, code))
        self.serving(row)
        return s

    def topic_goal(self, row, goal, code=None, **kw):
        """Publish a goal; return the plan status and the plan that answers it."""
        stamp = self.stamp()
        self.peer.goal_pub.publish(pose(goal, stamp=stamp, **kw))
        key = conv.format_stamp(stamp)
        s = self.peer.wait_for(lambda: self.peer.status(': plan', goal_stamp=key), ANSWER,
                               f'{row}: the plan status')
        assert s['source'] == 'topic'
        if code is not None:
            assert s['error_code'] == code, (row, s)
            self.rows.append((row, code))
        return s

    def set_start(self, start):
        self.peer.start_pub.publish(pose(start, stamp=self.stamp()))
        known = self.node.scheduler
        self.peer.wait_for(lambda: known.start is not None and np.allclose(
            [known.start.pose.position.x, known.start.pose.position.y,
             known.start.pose.position.z], start), 10, 'the start pose')

    def new_world(self, row, publish, source, world):
        mark = self.mark()
        publish()
        s = self.peer.wait_for(lambda: self.after(mark, ': world', source=source), 30,
                               f'{row}: the new world')
        self.world = world
        self.world_key = f"{source} (version {s['version']})"
        self.rows.append((row, 'accepted'))
        return s


def _cfg_worlds(node):
    cfg = node.config
    geo = dict(bounds_min=cfg.bounds_min, bounds_max=cfg.bounds_max, resolution=cfg.resolution,
               robot_radius=cfg.robot_radius)

    def of_cloud(msg):
        return conv.cloud_to_world(msg, **geo)

    def of_markers(markers, base=conv.MarkerObstacles()):
        obstacles, _ = base.apply(MarkerArray(markers=markers))
        return obstacles, conv.markers_to_world(obstacles, **geo)

    def of_grid(msg):
        return conv.grid_to_world(msg, robot_radius=cfg.robot_radius)

    return of_grid, of_cloud, of_markers


# ------------------------------------------------------------ poses, requests
def test_bad_requests_and_poses_get_their_code_and_the_node_keeps_planning(harness):
    h = harness({**SMALL, 'smooth': False})
    t = Session(h)
    s0, g0 = t.start, t.goal
    t.serving('start-up')
    # The service: every pose rule.
    cases = [
        ('service: goal NaN', t.request(s0, [NAN, 1.0, 1.0]), 'INVALID_POSE'),
        ('service: goal +inf', t.request(s0, [INF, 1.0, 1.0]), 'INVALID_POSE'),
        ('service: start -inf', t.request([1.0, -INF, 1.0], g0), 'INVALID_POSE'),
        ('service: goal zero quaternion',
         t.request(s0, g0, goal_kw={'q': (0, 0, 0, 0)}), 'INVALID_POSE'),
        ('service: goal non-unit quaternion',
         t.request(s0, g0, goal_kw={'q': (0, 0, 1, 1)}), 'INVALID_POSE'),
        ('service: start non-unit quaternion',
         t.request(s0, g0, start_kw={'q': (0.5, 0, 0, 0.5)}), 'INVALID_POSE'),
        ('service: goal NaN quaternion',
         t.request(s0, g0, goal_kw={'q': (0, 0, 0, NAN)}), 'INVALID_POSE'),
        ('service: goal in frame odom',
         t.request(s0, g0, goal_kw={'frame': 'odom'}), 'TF_ERROR'),
        ('service: start in frame base_link',
         t.request(s0, g0, start_kw={'frame': 'base_link'}), 'TF_ERROR'),
        ('service: start outside the bounds', t.request([-9.0, 0.0, 1.0], g0),
         'START_OUTSIDE_MAP'),
        ('service: goal outside the bounds', t.request(s0, [30.0, 1.0, 1.0]),
         'GOAL_OUTSIDE_MAP'),
        ('service: goal below the floor', t.request(s0, [5.0, 17.0, -0.5]),
         'GOAL_OUTSIDE_MAP'),
        ('service: start inside an obstacle', t.request([3.0, 1.0, 1.0], g0),
         'START_OCCUPIED'),
        ('service: goal inside an obstacle', t.request(s0, [3.0, 1.0, 1.0]), 'GOAL_OCCUPIED'),
        ('service: goal within robot_radius of an obstacle', t.request(s0, [5.0, 2.2, 1.0]),
         'GOAL_OCCUPIED'),
        ('service: tolerance NaN', t.request(s0, g0, tolerance=NAN), 'INVALID_POSE'),
        ('service: tolerance negative', t.request(s0, g0, tolerance=-1.0), 'INVALID_POSE'),
    ]
    for row, req, code in cases:
        s = t.call_refused(row, req, code)
        if code == 'TF_ERROR':
            assert "'map'" in s['_message'] and "frame '" in s['_message'], s['_message']
    # Accepted oddities: start == goal is a plan of length 0; a huge tolerance is safe.
    pts, s = t.call(t.request(s0, s0))
    assert len(pts) >= 1 and float(s['length_m']) == 0.0 and np.allclose(pts[-1], s0)
    pts, s = t.call(t.request(s0, [3.0, 1.0, 1.0], tolerance=1e30))
    assert s['_level'] == DiagnosticStatus.WARN and 0.0 < float(s['goal_moved_m']) < 2.0, s
    assert Planner(t.world).checker.path_free(pts)
    t.serving('huge tolerance')

    # The topics: refused at once, or answered by a plan status.
    good_start = np.array([8.0, -4.0, 2.0])
    t.set_start(good_start)
    for row, kw, code in [
            ('goal_pose: NaN', {'goal': [NAN, 0.0, 1.0]}, 'INVALID_POSE'),
            ('goal_pose: inf', {'goal': [1.0, INF, 1.0]}, 'INVALID_POSE'),
            ('goal_pose: zero quaternion', {'q': (0, 0, 0, 0)}, 'INVALID_POSE'),
            ('goal_pose: non-unit quaternion', {'q': (0.1, 0, 0, 0.5)}, 'INVALID_POSE'),
            ('goal_pose: frame odom', {'frame': 'odom'}, 'TF_ERROR')]:
        goal = kw.pop('goal', g0)
        t.refused(row, 'goal_pose', lambda: h.peer.goal_pub.publish(
            pose(goal, stamp=t.stamp(), **kw)), code)
    for row, kw, code in [
            ('start_pose: NaN', {'start': [NAN, 0.0, 1.0]}, 'INVALID_POSE'),
            ('start_pose: non-unit quaternion', {'q': (0, 0, 2, 0)}, 'INVALID_POSE'),
            ('start_pose: frame odom', {'frame': 'odom'}, 'TF_ERROR')]:
        start = kw.pop('start', s0)
        t.refused(row, 'start_pose', lambda: h.peer.start_pub.publish(
            pose(start, stamp=t.stamp(), **kw)), code)
    # The refused starts left the last valid one in place.
    s = t.topic_goal('goal_pose after refused starts', [8.0, 18.0, 2.0])
    assert s['_level'] == DiagnosticStatus.OK and s['start'] == conv.format_point(good_start)
    t.topic_goal('goal_pose: outside the bounds', [8.0, 30.0, 2.0], 'GOAL_OUTSIDE_MAP')
    t.topic_goal('goal_pose: inside an obstacle', [3.0, 1.0, 1.0], 'GOAL_OCCUPIED')
    t.set_start([3.0, 1.0, 1.0])
    t.topic_goal('start_pose inside an obstacle', g0, 'START_OCCUPIED')
    t.set_start([1.0, 30.0, 1.0])
    t.topic_goal('start_pose outside the bounds', g0, 'START_OUTSIDE_MAP')
    t.set_start(good_start)
    s = t.topic_goal('goal_pose == start_pose', good_start)
    assert s['_level'] == DiagnosticStatus.OK and float(s['length_m']) == 0.0
    s = t.topic_goal('goal_pose after everything', g0)
    assert s['_level'] == DiagnosticStatus.OK
    plan = h.peer.wait_for(lambda: [p for p in h.peer.plans if np.allclose(
        conv.path_to_points(p)[-1], g0)], 10, 'the last topic plan')[-1]
    assert Planner(t.world).checker.path_free(conv.path_to_points(plan))
    t.serving('the topic rows')


# --------------------------------------------------------------- world messages
def test_bad_world_messages_are_refused_and_the_world_stays(harness):
    h = harness({**SMALL, 'smooth': False})
    t = Session(h)
    of_grid, of_cloud, of_markers = _cfg_worlds(h.node)

    # OccupancyGrid ------------------------------------------------------------
    def bad_grid(**change):
        msg = wall_grid()
        for key, value in change.items():
            if key == 'data':
                msg.data = value
            elif key == 'frame':
                msg.header.frame_id = value
            elif key in ('x', 'y', 'z', 'w'):
                setattr(msg.info.origin.orientation, key, value)
            elif key == 'origin_x':
                msg.info.origin.position.x = value
            else:
                setattr(msg.info, key, value)
        return lambda: h.peer.map_pub.publish(msg)

    values = np.frombuffer(wall_grid().data, np.int8).copy()
    for row, publish, code in [
            ('map: data length != width x height', bad_grid(width=25), 'INVALID_WORLD'),
            ('map: resolution 0', bad_grid(resolution=0.0), 'INVALID_WORLD'),
            ('map: resolution negative', bad_grid(resolution=-0.5), 'INVALID_WORLD'),
            ('map: resolution NaN', bad_grid(resolution=NAN), 'INVALID_WORLD'),
            ('map: zero width', bad_grid(width=0, data=b''), 'INVALID_WORLD'),
            ('map: zero height', bad_grid(height=0, data=b''), 'INVALID_WORLD'),
            ('map: value 101', bad_grid(data=np.where(values == 100, 101, values).astype(
                np.int8).tobytes()), 'INVALID_WORLD'),
            ('map: value -2', bad_grid(data=np.where(values == 100, -2, values).astype(
                np.int8).tobytes()), 'INVALID_WORLD'),
            ('map: value -128', bad_grid(data=np.where(values == 100, -128, values).astype(
                np.int8).tobytes()), 'INVALID_WORLD'),
            ('map: huge declared size, no data', bad_grid(width=2 ** 31 - 1,
                                                          height=2 ** 31 - 1, data=b''),
             'WORLD_TOO_LARGE'),
            ('map: 10^8 cells declared > max_cells', bad_grid(width=10_000, height=10_000),
             'WORLD_TOO_LARGE'),
            ('map: extent overflows (resolution 1e308)', bad_grid(resolution=1e308),
             'INVALID_WORLD'),
            ('map: origin NaN', bad_grid(origin_x=NAN), 'INVALID_WORLD'),
            ('map: rotated origin', bad_grid(z=0.3826834, w=0.9238795), 'INVALID_WORLD'),
            ('map: zero origin quaternion', bad_grid(w=0.0), 'INVALID_WORLD'),
            ('map: frame odom', bad_grid(frame='odom'), 'TF_ERROR')]:
        t.refused(row, 'map', publish, code)
    # Valid maps: a wall, then an obstacle-free map (which the core cannot prepare as a
    # voxel world: conversions hands it over as a box world without boxes).
    walls = wall_grid()
    t.new_world('map: a wall', lambda: h.peer.map_pub.publish(walls), 'map', of_grid(walls))
    t.serving('map: a wall')
    free = grid(np.zeros(24 * 52), 24, 52, **DEFAULT_MAP)
    t.new_world('map: no obstacle at all', lambda: h.peer.map_pub.publish(free), 'map',
                of_grid(free))
    t.serving('map: no obstacle at all')
    unknown = grid(np.full(24 * 52, -1), 24, 52, **DEFAULT_MAP)
    t.new_world('map: all unknown (allow_unknown)', lambda: h.peer.map_pub.publish(unknown),
                'map', of_grid(unknown))
    t.serving('map: all unknown')
    ring = np.zeros((52, 24), np.int8)   # [row y, column x]
    ring[4:15, 12:23] = 100
    ring[6:13, 14:21] = 0                # a free pocket around (6.75, -1.25), sealed
    pocket_map = grid(ring.ravel(), 24, 52, **DEFAULT_MAP)
    pocket_world = of_grid(pocket_map)
    assert pocket_world.is_free(pocket_world.cell_of([6.75, -1.25]))
    t.new_world('map: an enclosed pocket', lambda: h.peer.map_pub.publish(pocket_map),
                'map', pocket_world)
    t.call_refused('map: goal in the enclosed pocket', t.request(t.start, [6.75, -1.25, 0.0]),
                   'NO_VALID_PATH')

    # PointCloud2 --------------------------------------------------------------
    def bad_cloud(kind):
        msg = cloud(wall_points())
        if kind == 'no z':
            msg.fields = msg.fields[:2]
        elif kind == 'no fields':
            msg.fields = []
        elif kind == 'int16':
            msg.fields[1].datatype = PointField.INT16
        elif kind == 'uint8':
            msg.fields[0].datatype = PointField.UINT8
        elif kind == 'unknown datatype':
            msg.fields[2].datatype = 42
        elif kind == 'point_step too small':
            msg.point_step = 8
        elif kind == 'row_step < width x point_step':
            msg.row_step -= 1
        elif kind == 'row_step > data':
            msg.row_step += 12
        elif kind == 'data too short':
            msg.data = bytes(msg.data)[:-5]
        elif kind == 'data too long':
            msg.data = bytes(msg.data) + b'\0' * 12
        elif kind == 'zero points with data':
            msg.width = 0
        elif kind == 'frame':
            msg.header.frame_id = 'base_link'
        return lambda: h.peer.cloud_pub.publish(msg)

    for kind in ('no z', 'no fields', 'int16', 'uint8', 'unknown datatype',
                 'point_step too small', 'row_step < width x point_step', 'row_step > data',
                 'data too short', 'data too long', 'zero points with data', 'frame'):
        t.refused(f'obstacles: {kind}', 'obstacles', bad_cloud(kind),
                  'TF_ERROR' if kind == 'frame' else 'INVALID_WORLD')
    pts = np.vstack([wall_points(), [[NAN, 1.0, 1.0], [1.0, INF, 1.0], [1.0, 1.0, -INF]],
                     [[50.0, 1.0, 1.0], [1.0, 1.0, -3.0], [-1e30, 0.0, 0.0]]])
    msg = cloud(pts, dtype='<f8')
    world, summary = of_cloud(msg)
    s = t.new_world('obstacles: NaN/inf points and points outside the bounds',
                    lambda: h.peer.cloud_pub.publish(msg), 'obstacles', world)
    assert s['summary'] == str(summary) and summary.non_finite == 3 and summary.outside == 3
    t.serving('obstacles with NaN and outside points')
    assert not Planner(world).checker.segment_free(t.start, t.goal), 'the wall is in the way'
    for row, points in [('obstacles: empty cloud', np.zeros((0, 3))),
                        ('obstacles: only NaN points', np.full((5, 3), NAN)),
                        ('obstacles: only points outside the bounds', [[99.0, 0.0, 0.0]])]:
        msg = cloud(points)
        world, _ = of_cloud(msg)
        assert not world.occupied.any()
        t.new_world(row, lambda: h.peer.cloud_pub.publish(msg), 'obstacles', world)
        t.serving(row)

    # MarkerArray --------------------------------------------------------------
    def markers(*ms):
        return lambda: h.peer.markers_pub.publish(MarkerArray(markers=list(ms)))

    obstacles, world = of_markers(WALLS)
    t.new_world('obstacle_markers: two walls', markers(*WALLS), 'obstacle_markers', world)
    t.serving('obstacle_markers: two walls')
    for row, bad, code in [
            ('obstacle_markers: zero scale', cube('walls', 5, (1, 1, 1), (0.0, 1, 1)),
             'INVALID_WORLD'),
            ('obstacle_markers: negative scale', cube('walls', 5, (1, 1, 1), (1, -1, 1)),
             'INVALID_WORLD'),
            ('obstacle_markers: NaN scale', cube('walls', 5, (1, 1, 1), (1, NAN, 1)),
             'INVALID_WORLD'),
            ('obstacle_markers: inf position', cube('walls', 5, (INF, 1, 1), (1, 1, 1)),
             'INVALID_WORLD'),
            ('obstacle_markers: NaN orientation', cube('walls', 5, (1, 1, 1), (1, 1, 1),
                                                       q=(0, 0, NAN, 1)), 'INVALID_WORLD'),
            ('obstacle_markers: unknown action',
             cube('walls', 5, (1, 1, 1), (1, 1, 1), action=7), 'INVALID_WORLD'),
            ('obstacle_markers: frame odom',
             cube('walls', 5, (1, 1, 1), (1, 1, 1), frame='odom'), 'TF_ERROR')]:
        # Refused as a whole: the DELETEALL before the bad marker does not happen either.
        t.refused(row, 'obstacle_markers', markers(Marker(action=Marker.DELETEALL), bad), code)
    others = [cube('other', 7, (1, 1, 1), (1, 1, 1), mtype=mtype)
              for mtype in (Marker.SPHERE, Marker.ARROW, Marker.TEXT_VIEW_FACING)]
    s = t.new_world('obstacle_markers: markers that are not cubes', markers(*others),
                    'obstacle_markers', world)
    assert s['summary'] == '2 boxes, 3 markers of other types ignored', s['summary']
    t.serving('obstacle_markers: not cubes')
    delete = cube('walls', 1, (0, 0, 0), (1, 1, 1), action=Marker.DELETE)
    obstacles, world = of_markers([delete], obstacles)
    s = t.new_world('obstacle_markers: DELETE one', markers(delete), 'obstacle_markers', world)
    assert s['summary'].startswith('1 boxes')
    t.serving('obstacle_markers: DELETE')
    yaw = (0.0, 0.0, math.sin(math.pi / 8), math.cos(math.pi / 8))
    rotated = cube('walls', 2, (5.0, 12.0, 3.0), (4.0, 1.0, 6.0), q=yaw)
    obstacles, world = of_markers([rotated], obstacles)
    t.new_world('obstacle_markers: a rotated cube (bounded)', markers(rotated),
                'obstacle_markers', world)
    t.serving('obstacle_markers: rotated cube')
    everything = cube('walls', 3, (4.0, 7.0, 3.0), (1e19, 1e19, 1e19))
    obstacles, world = of_markers([everything], obstacles)
    assert world.occupied.all()
    t.new_world('obstacle_markers: a cube of 1e19 m', markers(everything), 'obstacle_markers',
                world)
    pts, s = t.call(t.request(t.start, t.goal))
    assert len(pts) == 0 and s['error_code'] == 'START_OCCUPIED', s
    obstacles, world = of_markers([Marker(action=Marker.DELETEALL)], obstacles)
    assert not world.occupied.any()
    t.new_world('obstacle_markers: DELETEALL', markers(Marker(action=Marker.DELETEALL)),
                'obstacle_markers', world)
    t.serving('obstacle_markers: DELETEALL')


# ------------------------------------------------------------- unreachable goal
def test_goal_in_an_enclosed_pocket_is_refused_before_the_colony_runs(harness):
    h = harness({**SMALL, 'smooth': False})
    t = Session(h)
    _, _, of_markers = _cfg_worlds(h.node)
    _, world = of_markers(POCKET)
    t.new_world('pocket', lambda: h.peer.markers_pub.publish(MarkerArray(markers=POCKET)),
                'obstacle_markers', world)
    t.serving('the pocket world')
    planner = Planner(world)
    assert planner.snap(IN_POCKET, is_goal=True), 'the goal cell itself is free'
    # With an unbounded colony (a million iterations, no time limit) only a check made
    # before the colony runs can answer at all.
    assert all(r.successful for r in h.node.set_parameters(
        [Parameter(k, value=v) for k, v in LONG.items()]))
    pts, s = t.call(t.request(t.start, IN_POCKET))
    assert len(pts) == 0 and s['error_code'] == 'NO_VALID_PATH', s
    assert 'not reachable' in s['_message']
    pocket_ids = [int(s['plan_id'])]
    s = t.topic_goal('goal_pose without a start (worlds from messages have none)', IN_POCKET,
                     'INVALID_POSE')
    assert 'start_pose' in s['_message']
    t.set_start(t.start)
    s = t.topic_goal('goal_pose in the pocket', IN_POCKET, 'NO_VALID_PATH')
    pocket_ids.append(int(s['plan_id']))
    assert all(r.successful for r in h.node.set_parameters(
        [Parameter(k, value=v) for k, v in SMALL.items()]))
    t.serving('after the pocket')
    last = int(h.peer.status(': plan')['plan_id'])
    h.peer.wait_for(lambda: any(pid == last for pid, _ in h.peer.samples), 10, 'samples')
    # Samples of one writer arrive in order: none came for the pocket plans.
    assert not [pid for pid, _ in h.peer.samples if pid in pocket_ids]


# ------------------------------------------------------------------ parameters
def _just_outside(spec):
    """Yield values just outside every finite bound of a parameter's descriptor range."""
    d = spec.descriptor()
    for r in d.integer_range:
        yield r.from_value - 1
        if r.to_value < 2 ** 63 - 1:
            yield r.to_value + 1
    for r in d.floating_point_range:
        for bound, sign in ((r.from_value, -1.0), (r.to_value, 1.0)):
            if math.isfinite(bound):
                yield bound + sign * max(1e-3, abs(bound) * 1e-4)  # beyond rclpy's tolerance


def _same(a, b):
    if isinstance(a, str) or isinstance(b, str) or isinstance(a, (bool, int, float)):
        return a == b
    return list(a) == list(b)


RULES = [
    # node parameters: enumerations, positivity, geometry and the max_cells cross rule
    ('planner', 'dijkstra', 'planner must be one of'),
    ('path_orientation', 'roll', 'path_orientation must be one of'),
    ('resolution', 0.0, 'resolution must be positive'),
    ('max_planning_time', NAN, 'max_planning_time'),
    ('goal_tolerance', INF, 'goal_tolerance'),
    ('bounds_min', [0.0, 0.0], '3 values'),
    ('bounds_max', [1.0, 2.0, 3.0, 4.0], '3 values'),
    ('bounds_min', [NAN, 0.0, 0.0], 'must be finite'),
    ('bounds_max', [10.0, INF, 6.0], 'must be finite'),
    ('bounds_max', [-5.0, 20.0, 6.0], 'must exceed'),
    ('bounds_min', [10.0, -6.0, 0.0], 'must exceed'),
    ('resolution', 0.001, 'max_cells'),
    ('max_cells', 1000, 'max_cells'),
    ('map_frame', 'odom', 'read-only'),
    ('world_file', '/tmp/other.yaml', 'read-only'),
    ('colony.ants', 2.5, 'type'),
    ('smooth', 'yes', 'type'),
    ('bounds_min', 'origin', 'type'),
    # colony settings: the rules Settings checks beyond the descriptor ranges
    ('colony.tau_min', 20.0, 'tau_min < tau_max'),
    ('colony.tau_max', 0.005, 'tau_min < tau_max'),
    ('colony.tau0', 16.0, 'tau0 must not exceed tau_max'),
    ('colony.rho', 0.01, 'rho_min must be in (0, rho=0.01]'),
    ('colony.rho', 0.0, 'rho must be in (0, 1]'),
    ('colony.rho_min', 0.5, 'rho_min must be in (0, rho=0.3]'),
    ('colony.rho_min', 0.0, 'rho_min must be in'),
    ('colony.local_rate', 0.0, 'local_rate must be in (0, 1)'),
    ('colony.local_rate', 1.0, 'local_rate must be in (0, 1)'),
    ('colony.tau_shrink', 1.0, 'tau_shrink must be in (0, 1)'),
    ('colony.rho_decay', 0.0, 'rho_decay must be in (0, 1)'),
    ('colony.step_limit_factor', 0.5, 'step_limit_factor must be 0'),
    ('colony.aco_heuristic', 'nearest', 'aco_heuristic must be one of'),
    ('colony.K', INF, 'out of range'),
    ('colony.Q', -1.0, 'out of range'),
    ('colony.ants', 0, 'out of range'),
    ('colony.q0', 1.5, 'out of range'),
    ('colony.ants', 'many', 'type'),
]


def test_every_parameter_rule_is_refused_with_a_reason_and_keeps_the_old_value(harness):
    h = harness({**SMALL, 'smooth': False})
    t = Session(h)
    node = h.node
    before = node.config
    tried = []

    def rejected(name, value, match=None):
        old = node.get_parameter(name).value
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, f'{name}={value!r} was accepted'
        assert result.reason and (match is None or match in result.reason), (
            name, value, result.reason)
        assert _same(node.get_parameter(name).value, old), f'{name} must keep its value'
        tried.append((name, value))

    ranged = 0
    for spec in all_specs():
        for value in _just_outside(spec):
            # A read-only parameter (planner_threads) is refused before its range.
            rejected(spec.name, type(spec.default)(value),
                     'read-only' if spec.read_only else 'out of range')
            ranged += 1
    assert ranged >= 40, ranged
    for name, value, match in RULES:
        rejected(name, value, match)
    assert node.config is before, 'a refused change must not reach the config'
    assert node.get_parameter('planner').value == 'pfaco'
    assert list(node.get_parameter('bounds_min').value) == list(before.bounds_min)
    # Set together, each change is checked against the other: a pair valid together
    # passes, a pair invalid together is refused as a whole.
    result = node.set_parameters_atomically([Parameter('colony.tau_min', value=20.0),
                                             Parameter('colony.tau_max', value=10.0)])
    assert not result.successful and 'tau_min' in result.reason
    assert node.get_parameter('colony.tau_max').value == before.settings.tau_max
    result = node.set_parameters_atomically([Parameter('colony.tau_min', value=20.0),
                                             Parameter('colony.tau_max', value=30.0)])
    assert result.successful
    assert (node.config.settings.tau_min, node.config.settings.tau_max) == (20.0, 30.0)
    # Over DDS, as `ros2 param set` does it.
    set_client = h.peer.node.create_client(SetParameters, '/planner_node/set_parameters')
    get_client = h.peer.node.create_client(GetParameters, '/planner_node/get_parameters')
    assert set_client.wait_for_service(timeout_sec=10.0)
    assert get_client.wait_for_service(timeout_sec=10.0)
    bad = ParameterMsg(name='colony.ants', value=ParameterValue(
        type=ParameterType.PARAMETER_INTEGER, integer_value=0))
    future = set_client.call_async(SetParameters.Request(parameters=[bad]))
    h.peer.wait_for(future.done, 10, 'set_parameters')
    result = future.result().results[0]
    assert not result.successful and 'out of range' in result.reason
    future = get_client.call_async(GetParameters.Request(names=['colony.ants']))
    h.peer.wait_for(future.done, 10, 'get_parameters')
    assert future.result().values[0].integer_value == SMALL['colony.ants']
    t.serving('after every refused parameter')
    assert len(tried) == ranged + len(RULES)
    # Valid changes of two parameters in one call both apply.
    assert node.set_parameters_atomically([
        Parameter('colony.tau_min', value=before.settings.tau_min),
        Parameter('colony.tau_max', value=before.settings.tau_max)]).successful
    result = node.set_parameters([Parameter('colony.ants', value=12),
                                  Parameter('colony.tau_max', value=5.0)])
    assert all(r.successful for r in result)
    assert node.config.settings.ants == 12 and node.config.settings.tau_max == 5.0


# ------------------------------------------------------------------ world files
@pytest.mark.parametrize('text, code', [
    ('resolution: 0.5\nbounds: {min: [0, 0, 0], max: [4, 4, 2]}\n'
     'boxes: [{min: [3, 3, 0], max: [1, 1, 1]}]\n', 'INVALID_WORLD'),
    ('bounds: {min: [0, 0, 0], max: [4, 4, 2]}\n', 'INVALID_WORLD'),
    ('resolution: 0.001\nbounds: {min: [0, 0, 0], max: [40, 40, 20]}\n', 'WORLD_TOO_LARGE'),
], ids=['min > max', 'missing resolution', 'over max_cells'])
def test_malformed_world_file_leaves_the_node_up_waiting_for_a_map(harness, tmp_path, capfd,
                                                                   text, code):
    path = tmp_path / 'world.yaml'
    path.write_text(text)
    h = harness({**SMALL, 'smooth': False, 'world_file': str(path)})
    assert f'world_file refused: {code}' in capfd.readouterr().err
    t = Session(h, with_world=False)
    pts, s = t.call(t.request([1.0, -4.0, 1.0], [5.0, 17.0, 3.0]))
    assert len(pts) == 0 and s['error_code'] == 'NO_MAP'
    walls = wall_grid()
    h.peer.map_pub.publish(walls)
    h.peer.wait_for(lambda: h.peer.status(': world', source='map'), 30, 'the map')
    pts, s = t.call(t.request([1.0, -4.0, 1.0], [5.0, 17.0, 3.0]))
    assert s['_level'] == DiagnosticStatus.OK and len(pts) >= 2
    grid_world = conv.grid_to_world(walls, robot_radius=h.node.config.robot_radius)
    assert Planner(grid_world).checker.path_free(pts[:, :2])
