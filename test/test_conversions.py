"""Message <-> core conversions: correct parses, and a domain error for malformed input."""

import math
import os

from geometry_msgs.msg import Point
from hypothesis import given, settings, strategies as st
from messages import cloud, cube, grid, pose
from nav_msgs.msg import OccupancyGrid
import numpy as np
from numpy.testing import assert_allclose
from pfaco_ros import conversions as conv
from pfaco_ros.core.errors import (InvalidPoseError, PlanningCancelledError, PlanningError,
                                   StartOccupiedError, WorldError, WorldTooLargeError)
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.result import IterationStats, PlanResult
from pfaco_ros.core.world import load_world_file, World
import pytest
from sensor_msgs.msg import PointCloud2, PointField
from visualization_msgs.msg import Marker, MarkerArray


BOUNDS = dict(bounds_min=[0.0, 0.0, 0.0], bounds_max=[4.0, 4.0, 2.0], resolution=1.0)


# ------------------------------------------------------------- OccupancyGrid
def test_grid_axes_threshold_and_unknown():
    # 3 wide, 2 high: data[iy * 3 + ix]
    values = [0, 65, -1,
              64, 100, 0]
    msg = grid(values, 3, 2, resolution=0.5, origin=(1.0, -2.0))
    w = conv.grid_to_world(msg, occupied_threshold=65, allow_unknown=True)
    assert w.shape == (3, 2)
    assert_allclose(w.origin, [1.0, -2.0])
    assert_allclose(w.upper, [2.5, -1.0])
    expected = np.array([[0, 0], [1, 1], [0, 0]], dtype=bool)
    np.testing.assert_array_equal(w.occupied, expected)
    strict = conv.grid_to_world(msg, occupied_threshold=65, allow_unknown=False)
    assert strict.occupied[2, 0] and not strict.occupied[2, 1]
    low = conv.grid_to_world(msg, occupied_threshold=1)
    assert low.occupied[0, 1] and not low.occupied[0, 0]


def test_grid_inflation_and_empty_frame():
    values = np.zeros((5, 5), np.int8)
    values[2, 2] = 100
    w = conv.grid_to_world(grid(values.ravel(), 5, 5, frame=''), robot_radius=1.0)
    assert w.frame_id == 'map'
    assert w.occupied[1:4, 1:4].all() and w.occupied.sum() == 9


def test_a_map_from_the_topic_has_the_cells_of_the_same_map_from_its_file():
    # info.resolution is a float32 on the wire: 0.05 arrives as 0.0500000007. Read as
    # such, the topic's map had other cells than the map_server file's (a cold replan
    # and a rerun of the running plan after the switch).
    path = os.path.join(os.path.dirname(__file__), 'data', 'nav2', 'depot.yaml')
    world = load_world_file(path, robot_radius=0.2)
    msg = grid(np.where(world.raw.T, 100, 0).ravel(), *world.shape,
               resolution=float(np.float32(world.resolution)), origin=tuple(world.origin))
    topic = conv.grid_to_world(msg, robot_radius=0.2)
    assert topic.same_geometry(world) and topic.same_obstacles(world)


def test_grid_large_converts():
    rng = np.random.default_rng(0)
    values = rng.choice(np.array([-1, 0, 100], np.int8), size=1000 * 1000)
    w = conv.grid_to_world(grid(values, 1000, 1000, resolution=0.05))
    assert w.shape == (1000, 1000)
    assert w.raw.sum() == (values == 100).sum()


@pytest.mark.parametrize('change, match', [
    (dict(values=[0] * 5), 'data has 5 values'),
    (dict(resolution=0.0), 'resolution must be positive'),
    (dict(resolution=-1.0), 'resolution must be positive'),
    (dict(resolution=math.nan), 'resolution must be positive'),
    (dict(width=0, values=[]), 'zero size'),
    (dict(values=[0, 0, 0, 101, 0, 0]), 'outside -1..100'),
    (dict(values=[0, -2, 0, 0, 0, 0]), 'outside -1..100'),
])
def test_grid_malformed(change, match):
    args = dict(values=[0] * 6, width=3, height=2, resolution=1.0)
    args.update(change)
    msg = grid(args['values'], args['width'], args['height'],
               resolution=args['resolution'])
    with pytest.raises(WorldError, match=match):
        conv.grid_to_world(msg)


def test_grid_huge_is_refused_before_allocating():
    msg = grid([], 1, 1)
    msg.info.width, msg.info.height = 2 ** 31 - 1, 2 ** 31 - 1
    with pytest.raises(WorldTooLargeError, match='max_cells'):
        conv.grid_to_world(msg, max_cells=10 ** 7)


def test_grid_rotated_origin_and_frame():
    msg = grid([0] * 4, 2, 2)
    msg.info.origin.orientation.z, msg.info.origin.orientation.w = 0.3826834, 0.9238795
    with pytest.raises(WorldError, match='rotated'):
        conv.grid_to_world(msg)
    msg = grid([0] * 4, 2, 2)
    msg.info.origin.orientation.w = 0.0
    with pytest.raises(WorldError, match='zero quaternion'):
        conv.grid_to_world(msg)
    with pytest.raises(conv.FrameMismatchError, match="'odom'.*'map'"):
        conv.grid_to_world(grid([0] * 4, 2, 2, frame='odom'))


# ---------------------------------------------------------------- PointCloud2
POINTS = np.array([[0.5, 0.5, 0.5], [3.2, 1.7, 1.2], [4.0, 4.0, 2.0]])


@pytest.mark.parametrize('layout', [
    dict(),
    dict(dtype='<f8'),
    dict(dtype='>f4', bigendian=True),
    dict(dtype='>f8', bigendian=True),
    dict(point_step=32, offsets=(16, 4, 24)),
    dict(point_step=48, offsets=(8, 0, 40), dtype='<f8'),
    dict(row_pad=7),
])
def test_cloud_layouts(layout):
    pts = np.vstack([POINTS, POINTS + 0.25])
    height = 2 if layout.get('row_pad') else 1
    msg = cloud(pts, height=height, **layout)
    assert_allclose(conv.cloud_to_points(msg), pts, atol=1e-6)


def test_cloud_voxels_nan_and_outside():
    pts = np.vstack([POINTS, [[math.nan, 1.0, 1.0], [1.0, math.inf, 1.0],
                              [9.0, 1.0, 1.0], [1.0, 1.0, -0.5]]])
    world, summary = conv.cloud_to_world(cloud(pts), **BOUNDS, robot_radius=0.0)
    assert (summary.points, summary.used, summary.non_finite, summary.outside) == (7, 3, 2, 2)
    assert world.shape == (4, 4, 2)
    assert set(map(tuple, np.argwhere(world.raw))) == {(0, 0, 0), (3, 1, 1), (3, 3, 1)}
    assert 'NaN' in str(summary)


def test_cloud_empty_is_free_world():
    world, summary = conv.cloud_to_world(cloud(np.zeros((0, 3))), **BOUNDS)
    assert summary.points == 0 and not world.occupied.any()


def test_cloud_million_points():
    rng = np.random.default_rng(1)
    pts = rng.uniform([0, 0, 0], [4, 4, 2], size=(1_000_000, 3))
    world, summary = conv.cloud_to_world(cloud(pts), **BOUNDS)
    assert summary.used == 1_000_000 and world.raw.all()


def _broken(kind):
    msg = cloud(POINTS)
    if kind == 'no z':
        msg.fields = msg.fields[:2]
    elif kind == 'int16':
        msg.fields[1].datatype = PointField.INT16
    elif kind == 'offset':
        msg.fields[2].offset = 10
    elif kind == 'short data':
        msg.data = bytes(msg.data)[:-1]
    elif kind == 'long data':
        msg.data = bytes(msg.data) + b'\x00'
    elif kind == 'row_step':
        msg.row_step = msg.point_step * msg.width - 1
    elif kind == 'point_step':
        msg.point_step = 4
    elif kind == 'zero points with data':
        msg.width = 0
    return msg


@pytest.mark.parametrize('kind, match', [
    ('no z', 'no field z'), ('int16', 'datatype'), ('offset', 'does not fit'),
    ('short data', 'bytes'), ('long data', 'bytes'), ('row_step', 'row_step'),
    ('point_step', 'does not fit'), ('zero points with data', '0 points'),
])
def test_cloud_malformed(kind, match):
    with pytest.raises(WorldError, match=match):
        conv.cloud_to_world(_broken(kind), **BOUNDS)


@pytest.mark.parametrize('bounds, error', [
    (dict(bounds_min=[0, 0], bounds_max=[1, 1], resolution=1.0), WorldError),
    (dict(bounds_min=[0, 0, 0], bounds_max=[0, 1, 1], resolution=1.0), WorldError),
    (dict(bounds_min=[0, 0, 0], bounds_max=[1, 1, 1], resolution=0.0), WorldError),
    (dict(bounds_min=[0, 0, 0], bounds_max=[1e4, 1e4, 1e4], resolution=0.01),
     WorldTooLargeError),
])
def test_cloud_bad_bounds(bounds, error):
    with pytest.raises(error):
        conv.cloud_to_world(cloud(POINTS), **bounds)


def test_cloud_frame():
    with pytest.raises(conv.FrameMismatchError, match="'base_link'"):
        conv.cloud_to_world(cloud(POINTS, frame='base_link'), **BOUNDS)


# ------------------------------------------------------------------ MarkerArray
def test_markers_cubes_rotation_and_list():
    yaw45 = (0.0, 0.0, math.sin(math.pi / 8), math.cos(math.pi / 8))
    msg = MarkerArray(markers=[
        cube('a', 0, (1.0, 1.0, 1.0), (2.0, 2.0, 2.0)),
        cube('a', 1, (3.0, 3.0, 1.0), (1.0, 1.0, 1.0), q=yaw45),
        cube('a', 2, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), q=(0.0, 0.0, 0.0, 0.0)),
        cube('a', 3, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), mtype=Marker.SPHERE),
    ])
    lst = cube('b', 0, (1.0, 0.0, 0.0), (0.5, 0.5, 0.5), mtype=Marker.CUBE_LIST)
    lst.points = [Point(x=0.0, y=0.0, z=0.0), Point(x=1.0, y=2.0, z=0.0)]
    msg.markers.append(lst)
    obstacles, ignored = conv.MarkerObstacles().apply(msg)
    assert ignored == 1
    boxes = dict(obstacles.boxes)
    assert_allclose(boxes[('a', 0)], [[[0, 0, 0], [2, 2, 2]]])
    h = math.sqrt(2) / 2
    assert_allclose(boxes[('a', 1)], [[[3 - h, 3 - h, 0.5], [3 + h, 3 + h, 1.5]]], atol=1e-6)
    assert_allclose(boxes[('a', 2)], [[[-0.5] * 3, [0.5] * 3]])
    assert_allclose(boxes[('b', 0)], [[[0.75, -0.25, -0.25], [1.25, 0.25, 0.25]],
                                      [[1.75, 1.75, -0.25], [2.25, 2.25, 0.25]]])
    world = conv.markers_to_world(obstacles, **BOUNDS)
    ref = World.from_boxes(bounds_min=[0, 0, 0], bounds_max=[4, 4, 2], resolution=1.0,
                           boxes=list(obstacles.all_boxes()))
    np.testing.assert_array_equal(world.occupied, ref.occupied)


def test_markers_delete_and_deleteall():
    base, _ = conv.MarkerObstacles().apply(MarkerArray(markers=[
        cube('a', 0, (1, 1, 1), (1, 1, 1)), cube('a', 1, (3, 3, 1), (1, 1, 1)),
        cube('b', 0, (2, 2, 1), (1, 1, 1))]))
    deleted, _ = base.apply(MarkerArray(markers=[
        cube('a', 1, (0, 0, 0), (1, 1, 1), action=Marker.DELETE),
        cube('z', 9, (0, 0, 0), (1, 1, 1), action=Marker.DELETE)]))
    assert sorted(k for k, _ in deleted.boxes) == [('a', 0), ('b', 0)]
    cleared, _ = deleted.apply(MarkerArray(markers=[
        Marker(action=Marker.DELETEALL), cube('c', 0, (1, 1, 1), (1, 1, 1))]))
    assert [k for k, _ in cleared.boxes] == [('c', 0)]
    assert len(base.boxes) == 3, 'apply must not change the original'


@pytest.mark.parametrize('bad, match', [
    (cube('a', 0, (1, 1, 1), (0.0, 1, 1)), 'zero or negative scale'),
    (cube('a', 0, (1, 1, 1), (1, -1, 1)), 'zero or negative scale'),
    (cube('a', 0, (math.nan, 1, 1), (1, 1, 1)), 'NaN'),
    (cube('a', 0, (1, 1, 1), (1, 1, 1), q=(math.inf, 0, 0, 1)), 'NaN'),
    (cube('a', 0, (1, 1, 1), (1, 1, 1), frame='odom'), "'odom'"),
    (cube('a', 0, (1, 1, 1), (1, 1, 1), action=1), 'unknown action'),
])
def test_markers_malformed_changes_nothing(bad, match):
    base, _ = conv.MarkerObstacles().apply(MarkerArray(markers=[
        cube('keep', 0, (1, 1, 1), (1, 1, 1))]))
    with pytest.raises(PlanningError, match=match) as info:
        base.apply(MarkerArray(markers=[Marker(action=Marker.DELETEALL), bad]))
    assert info.value.code in ('INVALID_WORLD', 'TF_ERROR')
    assert [k for k, _ in base.boxes] == [('keep', 0)]


# ---------------------------------------------------------------------- poses
def test_pose_valid_2d_3d_and_empty_frame():
    assert_allclose(conv.pose_to_point(pose((1, 2, 3)), map_frame='map', ndim=3,
                                       what='goal'), [1, 2, 3])
    assert_allclose(conv.pose_to_point(pose((1, 2, 3), frame=''), map_frame='map', ndim=2,
                                       what='goal'), [1, 2])
    q = conv.check_pose(pose((0, 0), q=(0, 0, 0.7071, 0.7071)), map_frame='map',
                        what='goal')
    assert_allclose(np.linalg.norm(q), 1.0)


@pytest.mark.parametrize('pose, error, match', [
    (pose((math.nan, 0)), InvalidPoseError, 'NaN'),
    (pose((0, math.inf)), InvalidPoseError, 'NaN'),
    (pose((0, 0), q=(0, 0, 0, 0)), InvalidPoseError, 'zero quaternion'),
    (pose((0, 0), q=(0, 0, 1, 1)), InvalidPoseError, 'not a unit quaternion'),
    (pose((0, 0), q=(0, 0, 0, math.nan)), InvalidPoseError, 'NaN'),
    (pose((0, 0), frame='odom'), conv.FrameMismatchError, "'odom'.*'map'"),
])
def test_pose_invalid(pose, error, match):
    with pytest.raises(error, match=match):
        conv.pose_to_point(pose, map_frame='map', ndim=3, what='goal')


# ------------------------------------------------------------------------ Path
def _rotate_x(q):
    x, y, z, w = q
    return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])


def test_path_orientation_along_travel():
    path = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 1], [1, 1, 1], [0, 1, 1]], dtype=float)
    goal_q = (0.0, 0.0, 1.0, 0.0)
    msg = conv.path_to_msg(path, frame_id='map', stamp=pose((0, 0)).header.stamp,
                           goal_orientation=goal_q)
    assert msg.header.frame_id == 'map' and len(msg.poses) == 5
    assert_allclose(conv.path_to_points(msg), path)
    quats = [(p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
              p.pose.orientation.w) for p in msg.poses]
    for i, expect in enumerate([[1, 0, 0], [0, 1 / math.sqrt(2), 1 / math.sqrt(2)],
                                [0, 1 / math.sqrt(2), 1 / math.sqrt(2)], [-1, 0, 0]]):
        assert_allclose(_rotate_x(quats[i]), expect, atol=1e-9)
        assert_allclose(np.linalg.norm(quats[i]), 1.0)
    assert_allclose(quats[-1], goal_q)
    level = conv.path_to_msg(path, frame_id='map', stamp=msg.header.stamp, pitch=False)
    q1 = level.poses[1].pose.orientation
    assert_allclose(_rotate_x((q1.x, q1.y, q1.z, q1.w)), [0, 1, 0], atol=1e-9)
    for p in level.poses:
        o = p.pose.orientation
        assert abs(_rotate_x((o.x, o.y, o.z, o.w))[2]) < 1e-12


def test_path_2d_and_degenerate():
    msg = conv.path_to_msg(np.array([[0.0, 0.0], [0.0, 2.0]]), frame_id='map',
                           stamp=pose((0, 0)).header.stamp)
    assert_allclose(conv.path_to_points(msg), [[0, 0, 0], [0, 2, 0]])
    q = msg.poses[0].pose.orientation
    assert_allclose(_rotate_x((q.x, q.y, q.z, q.w)), [0, 1, 0], atol=1e-9)
    one = conv.path_to_msg(np.array([[1.0, 1.0, 1.0]]), frame_id='map',
                           stamp=msg.header.stamp)
    assert len(one.poses) == 1 and one.poses[0].pose.orientation.w == 1.0
    same = conv.travel_orientations(np.zeros((3, 3)))
    assert_allclose(same, [[0, 0, 0, 1]] * 2)
    assert len(conv.path_to_msg(np.zeros((0, 3)), frame_id='map',
                                stamp=msg.header.stamp).poses) == 0


# --------------------------------------------------------- convergence, status
def _stats(i, best):
    return IterationStats(iteration=i, best_length=best, iteration_best=best,
                          mean_length=best + 1, worst_length=best + 2, arrived=3, rho=0.3,
                          elapsed=0.01 * i)


def test_convergence_layout_and_roundtrip():
    msg = conv.convergence_msg(7, _stats(2, math.inf))
    assert msg.layout.dim[0].label.split(',') == list(conv.CONVERGENCE_FIELDS)
    assert msg.layout.dim[0].size == len(msg.data) == len(conv.CONVERGENCE_FIELDS)
    assert msg.data[0] == 7 and msg.data[1] == 2 and math.isnan(msg.data[2])
    plan_id, stats = conv.convergence_from_msg(conv.convergence_msg(3, _stats(5, 12.5)))
    assert plan_id == 3 and stats == _stats(5, 12.5)


def test_plan_status_levels():
    path = np.array([[0.0, 0.0], [3.0, 4.0]])
    result = PlanResult(planner='pfaco', path=path, length=5.0, grid_path=path,
                        grid_length=5.0, history=[_stats(1, 6.0), _stats(2, 5.0)])
    ok = conv.plan_status(name='n: plan', hardware_id='h', values={'plan_id': 1},
                          result=result)
    values = conv.status_values(ok)
    assert ok.level == ok.OK and values['error_code'] == 'NONE'
    assert values['iterations'] == '2' and values['convergence_iteration'] == '2'
    assert values['plan_id'] == '1' and float(values['length_m']) == 5.0
    warn = conv.plan_status(name='n', hardware_id='h', values={'goal_moved_m': '0.5'},
                            result=result)
    assert warn.level == warn.WARN
    err = conv.plan_status(name='n', hardware_id='h', values={},
                           error=StartOccupiedError('start in a wall'))
    assert err.level == err.ERROR
    assert conv.status_values(err)['error_code'] == 'START_OCCUPIED'
    cancelled = conv.plan_status(name='n', hardware_id='h', values={},
                                 error=PlanningCancelledError('preempted'))
    assert cancelled.level == cancelled.WARN
    assert isinstance(StartOccupiedError('x'), PlanningError)


# ------------------------------------------------------------------ out markers
def test_world_and_plan_markers(paper_city):
    stamp = pose((0, 0)).header.stamp
    ms = conv.world_markers(paper_city, stamp=stamp)
    assert [m.ns for m in ms].count('obstacles') == len(paper_city.boxes)
    assert ms[0].ns == 'bounds' and len(ms[0].points) == 24
    voxels = World.from_voxels(np.eye(4, dtype=bool), origin=[0.0, 0.0], resolution=0.5)
    vm = conv.world_markers(voxels, stamp=stamp)
    assert vm[1].type == Marker.CUBE_LIST and len(vm[1].points) == 4
    pm = conv.plan_markers(np.array([[0.0, 0.0], [1.0, 1.0]]), frame_id='map', stamp=stamp,
                           resolution=0.5)
    arr = conv.marker_array(ms, pm)
    assert arr.markers[0].action == Marker.DELETEALL
    assert len(arr.markers) == 1 + len(ms) + 3


def test_planner_on_converted_grid():
    values = np.zeros((10, 10), np.int8)
    values[5, :8] = 100
    world = conv.grid_to_world(grid(values.ravel(), 10, 10))
    result = Planner(world).plan([0.5, 0.5], [0.5, 9.5], planner='astar')
    assert Planner(world).checker.path_free(result.path)


# ------------------------------------------------------- property: never a crash
FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(fields=st.lists(st.tuples(st.sampled_from(['x', 'y', 'z', 'rgb']),
                                 st.integers(0, 40), st.integers(0, 9), st.integers(0, 2)),
                       max_size=5),
       width=st.integers(0, 6), height=st.integers(0, 3), point_step=st.integers(0, 48),
       row_step=st.integers(0, 300), bigendian=st.booleans(),
       data=st.binary(max_size=600))
def test_cloud_random_layouts_parse_or_refuse(fields, width, height, point_step, row_step,
                                              bigendian, data):
    msg = PointCloud2()
    msg.fields = [PointField(name=n, offset=o, datatype=d, count=c) for n, o, d, c in fields]
    msg.width, msg.height, msg.point_step, msg.row_step = width, height, point_step, row_step
    msg.is_bigendian = bigendian
    msg.data = data
    try:
        world, summary = conv.cloud_to_world(msg, **BOUNDS)
    except PlanningError:
        return
    assert summary.points == width * height
    assert summary.used + summary.non_finite + summary.outside == summary.points
    assert world.raw.sum() <= summary.used


@settings(max_examples=300, deadline=None)
@given(width=st.integers(0, 2 ** 32 - 1) | st.integers(0, 8),
       height=st.integers(0, 2 ** 32 - 1) | st.integers(0, 8),
       resolution=FLOATS, values=st.lists(st.integers(-128, 127), max_size=64),
       origin=st.tuples(FLOATS, FLOATS), q=st.tuples(FLOATS, FLOATS, FLOATS, FLOATS))
def test_grid_random_messages_parse_or_refuse(width, height, resolution, values, origin, q):
    msg = OccupancyGrid()
    msg.info.width, msg.info.height, msg.info.resolution = width, height, resolution
    msg.info.origin.position.x, msg.info.origin.position.y = origin
    o = msg.info.origin.orientation
    o.x, o.y, o.z, o.w = q
    msg.data = np.asarray(values, np.int8).tobytes()
    try:
        world = conv.grid_to_world(msg, max_cells=10 ** 6)
    except PlanningError:
        return
    assert world.shape == (width, height)


@settings(max_examples=300, deadline=None)
@given(markers=st.lists(st.tuples(st.integers(0, 11), st.sampled_from([0, 1, 2, 3, 4]),
                                  st.tuples(FLOATS, FLOATS, FLOATS),
                                  st.tuples(FLOATS, FLOATS, FLOATS),
                                  st.tuples(FLOATS, FLOATS, FLOATS, FLOATS),
                                  st.lists(st.tuples(FLOATS, FLOATS, FLOATS), max_size=3)),
                        max_size=4))
def test_markers_random_parse_or_refuse(markers):
    msg = MarkerArray()
    for k, (mtype, action, pos, scale, q, points) in enumerate(markers):
        m = cube('r', k % 2, pos, scale, q=q, action=action, mtype=mtype)
        m.points = [Point(x=a, y=b, z=c) for a, b, c in points]
        msg.markers.append(m)
    try:
        obstacles, _ = conv.MarkerObstacles().apply(msg)
        world = conv.markers_to_world(obstacles, **BOUNDS)
    except PlanningError:
        return
    assert world.shape == (4, 4, 2)


def test_grid_any_origin_rotation_is_refused_with_its_angle():
    # 0.1 degree about z: w = cos(0.05 deg) differs from 1 by 4e-7 only.
    half = math.radians(0.1) / 2.0
    msg = grid([0] * 4, 2, 2)
    msg.info.origin.orientation.z, msg.info.origin.orientation.w = math.sin(half), math.cos(half)
    with pytest.raises(WorldError, match='rotated by 0.1 degrees'):
        conv.grid_to_world(msg)


def test_cloud_with_a_duplicate_field_is_refused_with_the_reason():
    msg = cloud([[1.0, 2.0, 3.0]])
    msg.fields = list(msg.fields) + [PointField(name='z', offset=0, datatype=PointField.FLOAT32,
                                                count=1)]
    with pytest.raises(WorldError, match='duplicate fields z'):
        conv.cloud_to_points(msg)


def test_inflation_window_is_bounded_by_the_grid_not_by_radius_over_resolution():
    # 24 x 52 cells of 1e-9 m with a 0.3 m robot: the radius spans 3e8 cells, the grid 52;
    # the window is cut to the grid (it was 6e8 cells wide: minutes and gigabytes).
    values = [0] * (24 * 52)
    values[5] = 100
    world = conv.grid_to_world(grid(values, 24, 52, resolution=1e-9), robot_radius=0.3)
    assert world.shape == (24, 52) and world.occupied.all()
