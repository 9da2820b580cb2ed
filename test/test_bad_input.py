"""Bad input below the node: conversions, world files and Moving AI files.

Rows of docs/robustness.md that need no running node. Worlds built from messages must
be plannable whatever they hold (none or all obstacles, boxes of any finite size); world
files and benchmark files must fail with a domain error naming the problem.
"""

import math

from hypothesis import given, settings, strategies as st
from messages import cloud, cube, grid
import numpy as np
from pfaco_ros import conversions as conv
from pfaco_ros.core.errors import WorldError
from pfaco_ros.core.movingai import load_any, load_map, load_scenarios
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.world import World, world_from_dict
import pytest
from visualization_msgs.msg import MarkerArray

BOUNDS = dict(bounds_min=[0.0, 0.0, 0.0], bounds_max=[4.0, 4.0, 2.0], resolution=0.5)


def _plans(world, start, goal):
    planner = Planner(world)
    result = planner.plan(start, goal, planner='astar', smooth=True, seed=0)
    assert planner.checker.path_free(result.path)
    return result


# ---------------------------------------------------- worlds without obstacles
@pytest.mark.parametrize('values', [np.zeros(12), np.full(12, -1), np.full(12, 64)],
                         ids=['free', 'unknown', 'below threshold'])
def test_obstacle_free_grid_is_plannable(values):
    world = conv.grid_to_world(grid(values, 4, 3, resolution=0.5), robot_radius=0.3)
    assert world.shape == (4, 3) and not world.occupied.any()
    result = _plans(world, [0.1, 0.1], [1.9, 1.4])
    assert len(result.path) == 2, 'the straight line'


@pytest.mark.parametrize('points', [np.zeros((0, 3)), np.full((4, 3), np.nan),
                                    [[9.0, 9.0, 9.0], [-1.0, 0.0, 0.0]]],
                         ids=['empty', 'only NaN', 'only outside'])
def test_obstacle_free_cloud_is_plannable(points):
    world, summary = conv.cloud_to_world(cloud(points, frame=''), **BOUNDS, robot_radius=0.3)
    assert world.shape == (8, 8, 4) and not world.occupied.any() and summary.used == 0
    _plans(world, [0.5, 0.5, 0.5], [3.5, 3.5, 1.5])


def test_grid_extent_must_be_finite():
    with pytest.raises(WorldError, match='extent'):
        conv.grid_to_world(grid(np.zeros(12), 4, 3, resolution=1e308))
    msg = grid(np.zeros(12), 4, 3, resolution=1e-300)
    msg.info.origin.position.x = 1e6           # 1e6 + 4e-300 == 1e6: no extent at all
    with pytest.raises(WorldError, match='extent'):
        conv.grid_to_world(msg)


# ------------------------------------------------------------ boxes of any size
@pytest.mark.parametrize('size', [1e3, 1e19, 1e300])
def test_a_cube_larger_than_the_world_blocks_it(size):
    obstacles, _ = conv.MarkerObstacles().apply(MarkerArray(markers=[
        cube('b', 0, (2.0, 2.0, 1.0), (size, size, size), frame='')]))
    world = conv.markers_to_world(obstacles, **BOUNDS, robot_radius=0.3)
    assert world.occupied.all()
    assert np.all(np.isfinite(world.boxes)) and np.all(np.abs(world.boxes) < 10.0)


def test_a_slab_wider_than_the_world_blocks_its_row():
    obstacles, _ = conv.MarkerObstacles().apply(MarkerArray(markers=[
        cube('b', 0, (0.0, 2.0, 1.0), (1e25, 0.4, 4.0), frame='')]))
    world = conv.markers_to_world(obstacles, **BOUNDS)
    assert world.occupied[:, 3:5, :].all() and not world.occupied[:, :3, :].any()
    with pytest.raises(Exception):
        Planner(world).plan([1.0, 0.5, 1.0], [1.0, 3.5, 1.0], planner='astar')


COORD = st.floats(-6.0, 10.0)


@settings(max_examples=200, deadline=None)
@given(boxes=st.lists(st.tuples(st.tuples(COORD, COORD, COORD),
                                st.tuples(st.floats(0.0, 8.0), st.floats(0.0, 8.0),
                                          st.floats(0.0, 8.0))), max_size=6),
       radius=st.sampled_from([0.0, 0.2, 0.3, 0.6]), res=st.sampled_from([0.5, 1.0]))
def test_clipping_boxes_to_the_bounds_changes_no_cell(boxes, radius, res):
    arr = np.array([[lo, np.add(lo, size)] for lo, size in boxes], dtype=float).reshape(
        -1, 2, 3)
    geometry = dict(bounds_min=[0.0, 0.0, 0.0], bounds_max=[4.0, 4.0, 2.0], resolution=res)
    whole = World.from_boxes(**geometry, boxes=arr, robot_radius=radius)
    lo, hi = np.array(geometry['bounds_min']), np.array(geometry['bounds_max'])
    clipped = World.from_boxes(**geometry, boxes=conv.clip_boxes(arr, lo - radius - res,
                                                                 hi + radius + res),
                               robot_radius=radius)
    np.testing.assert_array_equal(clipped.occupied, whole.occupied)


# ----------------------------------------------------------------- world files
GOOD = {'resolution': 0.5, 'bounds': {'min': [0, 0, 0], 'max': [4, 4, 2]},
        'boxes': [{'min': [1, 1, 0], 'max': [2, 2, 2]}], 'start': [0.5, 0.5, 0.5]}


@pytest.mark.parametrize('change, needle', [
    ({'bounds': None}, "missing key 'bounds'"),
    ({'bounds': [[0, 0, 0], [4, 4, 2]]}, "'bounds' must be a mapping"),
    ({'bounds': {'min': 'zero', 'max': [4, 4, 2]}}, "'bounds.min' must be a list"),
    ({'bounds': {'min': [0, 0, 'a'], 'max': [4, 4, 2]}}, "'bounds.min' must be a number"),
    ({'resolution': True}, "'resolution' must be a number"),
    ({'resolution': math.nan}, "'resolution' must be finite"),
    ({'resolution': 0}, 'positive'),
    ({'robot_radius': '0.3'}, "'robot_radius' must be a number"),
    ({'boxes': ['box']}, 'boxes[0] must be'),
    ({'boxes': [{'min': [1, 1, 0], 'max': [2, 2, math.inf]}]}, 'must be finite'),
    ({'boxes': [{'min': [3, 1, 0], 'max': [2, 2, 2]}]}, 'greater than max'),
    ({'start': 'origin'}, "'start' must be a list"),
    ({'goal': [1, 1]}, "'goal' has 2 coordinates"),
    ({'frame_id': ''}, 'frame_id'),
])
def test_malformed_world_documents(change, needle):
    doc = {k: v for k, v in GOOD.items()}
    for key, value in change.items():
        if value is None:
            doc.pop(key)
        else:
            doc[key] = value
    with pytest.raises(WorldError) as info:
        world_from_dict(doc)
    assert needle in str(info.value), str(info.value)


def test_world_file_top_level_must_be_a_mapping():
    for doc in ([1, 2, 3], 'text', None, 42):
        with pytest.raises(WorldError, match='mapping'):
            world_from_dict(doc)


# ------------------------------------------------------------ Moving AI files
def _refused(tmp_path, name, text, loader):
    """Write ``text`` to ``name``, load it, return the WorldError's message."""
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(WorldError) as info:
        loader(str(path))
    return str(info.value)


@pytest.mark.parametrize('text, needle', [
    ('type octile\nheight 2\nwidth 3\n', "no 'map' line"),
    ('type octile\nheight 2\nwidth 3\n...\n...\n', 'expected a header line'),
    ('type octile\nheight 0\nwidth 3\nmap\n', 'must be positive'),
    ('type octile\nwidth 3\nmap\n...\n', 'integer "height" and "width"'),
    ('type octile\nheight two\nwidth 3\nmap\n...\n', 'integer'),
    ('type octile\nheight 3\nwidth 3\nmap\n...\n...\n', 'header says 3 rows'),
    ('type octile\nheight 2\nwidth 3\nmap\n...\n..\n', '2 characters, expected 3'),
    ('type octile\nheight 1\nwidth 3\nmap\n.x.\n', "unknown map character 'x'"),
    ('type octile\nheight 2\nwidth 3\nmap\n...\n.?.\n', "bad.map:6: unknown map character '?'"),
    ('type octile\nheight 1\nwidth 3\nmap\n.\t.\n', 'unknown map character'),
    ('type octile extra\nheight 1\nwidth 3\nmap\n...\n', 'key value'),
])
def test_malformed_map_files(tmp_path, text, needle):
    message = _refused(tmp_path, 'bad.map', text, load_map)
    assert needle in message and 'bad.map' in message, message


@pytest.mark.parametrize('name, text, needle', [
    ('a.map.scen', '0\ta.map\t3\t2\t0\t0\t1\t1\t2.0\n', 'expected a "version" line'),
    ('a.map.scen', 'version 1\n0\ta.map\t3\t2\t0\t0\t1\t1\n', 'expected 9 tab-separated'),
    ('a.map.scen', 'version 1\n0 a.map 3 2 0 0 1 1 2.0\n', 'expected 9 tab-separated'),
    ('a.map.scen', 'version 1\n0\ta.map\t3\t2\t0\t0\t1\t1\tlong\n', 'cannot parse'),
    ('a.map.scen', 'version 1\n0\ta.map\t3\t2\t0\t0\tx\t1\t2.0\n', 'a.map.scen:2: cannot parse'),
    ('b.3dmap.3dscen', 'version 1\nb.3dmap\n1 2 3 4 5 6 x 1\n', 'cannot parse'),
    ('b.3dmap.3dscen', 'version 1\nb.3dmap\n1 2 3 4 5 6 7.0 1 9\n', 'expected 8 fields'),
    ('b.3dmap.3dscen', 'version 1\nb.3dmap\n1 2 3 4 5\n', 'expected 8 fields'),
])
def test_malformed_scenario_files(tmp_path, name, text, needle):
    message = _refused(tmp_path, name, text, load_scenarios)
    assert needle in message, message


@pytest.mark.parametrize('text, needle', [
    ('', 'empty file'),
    ('voxel 2 2 x\n', 'integers'),
    ('voxel 2 0 2\n', 'positive'),
    ('voxels 2 2\n', 'voxel X Y Z'),
    ('voxel 2 2 2\n0 0\n', 'three integers'),
    ('voxel 2 2 2\n0 0 one\n', 'three integers'),
    ('voxel 2 2 2\n0 -1 0\n', 'outside'),
    ('voxel 2 2 2\n0 0 5\n', 'outside'),
])
def test_malformed_3dmap_files(tmp_path, text, needle):
    message = _refused(tmp_path, 'c.3dmap', text, load_any)
    assert needle in message, message


def test_unknown_benchmark_extension(tmp_path):
    with pytest.raises(WorldError, match='expected a .map or .3dmap'):
        load_any(str(tmp_path / 'x.txt'))


# ------------------------------------ former core bugs, fixed in the core since
def test_voxel_world_without_obstacles_plans():
    # Was: Planner(world) raised IndexError (world._voxel_runs_to_boxes indexed an empty
    # array) for a voxel world without any obstacle voxel.
    world = World.from_voxels(np.zeros((4, 3), bool), origin=[0.0, 0.0], resolution=1.0)
    p = Planner(world)
    assert p.checker.box_count == 0
    r = p.plan([0.5, 0.5], [3.5, 2.5], planner='astar')
    assert p.checker.path_free(r.path)


def test_moving_ai_map_without_obstacles_plans(tmp_path):
    path = tmp_path / 'open.map'
    path.write_text('type octile\nheight 2\nwidth 3\nmap\n...\n...\n')
    p = Planner(load_map(str(path)))
    r = p.plan([0, 0], [2, 1], planner='pfaco', seed=0)
    assert abs(r.cell_length - (1 + 2 ** 0.5)) < 1e-9


def test_huge_box_blocks_the_world_in_the_core_too():
    # Was a core bug (int64 overflow dropped boxes wider than ~4.6e18 cells), fixed in
    # the core by 2a1d629; conversions clips marker boxes to the bounds regardless.
    world = World.from_boxes(bounds_min=[0.0, 0.0], bounds_max=[4.0, 4.0], resolution=1.0,
                             boxes=[([-1e19, -1e19], [1e19, 1e19])])
    assert world.occupied.all()


@pytest.mark.parametrize('name, text, code', [
    ('bad.map', 'type octile\nheight 1\nwidth 3\nmap\n.?.\n', 'INVALID_WORLD'),
    ('bad.3dmap', 'voxel 2 2 2\n0 0 5\n', 'INVALID_WORLD'),
    ('bad.yaml', 'resolution: 0.5\nbounds: {min: [0, 0], max: [4, 4]}\n'
                 'boxes: [{min: [3, 3], max: [1, 1]}]\n', 'INVALID_WORLD'),
    ('missing.yaml', None, 'INVALID_WORLD'),
])
def test_cli_reports_malformed_files_with_exit_1(tmp_path, capsys, name, text, code):
    from pfaco_ros.plan import main as cli_main
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    option = '--world' if name.endswith('.yaml') else '--map'
    rc = cli_main([option, str(path), '--start', '0', '0', '0', '--goal', '1', '1', '1',
                   '--json'])
    out = capsys.readouterr().out
    assert rc == 1 and f'"error": "{code}"' in out and name in out, out
