"""The world files users already have: map_server maps and OctoMap files (core, no ROS)."""

import os
import sys

import numpy as np
from pfaco_ros.core.errors import WorldError, WorldTooLargeError
from pfaco_ros.core.map_server import map_values
from pfaco_ros.core.occupancy import occupancy_to_world
from pfaco_ros.core.octomap_file import voxel_factor
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.world import load_world_file
from PIL import Image
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
NAV2 = os.path.join(HERE, 'data', 'nav2')
DEPOT = os.path.join(NAV2, 'depot.yaml')
SANDBOX = os.path.join(NAV2, 'tb3_sandbox.yaml')
GEB079 = os.path.join(HERE, 'data', 'octomap', 'geb079.bt')
#: Free cells of geb079 at 0.16 m with 0.1 m clearance, joined by the corridor.
GEB_START, GEB_GOAL = (-6.16, -0.72, 1.84), (27.6, -1.04, 0.72)

MAP_KEYS = 'resolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: 0\n' \
           'occupied_thresh: 0.65\nfree_thresh: 0.25\n'


def read_pgm(path):
    """Return the pixels of a binary 8-bit PGM (P5), parsed without Pillow."""
    with open(path, 'rb') as f:
        data = f.read()
    fields, pos = [], 0
    while len(fields) < 4:
        while data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b'#':
            pos = data.index(b'\n', pos)
            continue
        end = pos
        while not data[end:end + 1].isspace():
            end += 1
        fields.append(data[pos:end])
        pos = end
    assert fields[0] == b'P5' and int(fields[3]) == 255
    width, height = int(fields[1]), int(fields[2])
    return np.frombuffer(data[pos + 1:pos + 1 + width * height], np.uint8).reshape(height, width)


def map_file(tmp_path, pixels, mode_line='', keys=MAP_KEYS, name='m.png'):
    """Write an image and its map_server YAML; return the YAML's path."""
    Image.fromarray(np.asarray(pixels, dtype=np.uint8)).save(tmp_path / name)
    path = tmp_path / 'm.yaml'
    path.write_text(f'image: {name}\n{mode_line}{keys}')
    return str(path)


# ---------------------------------------------------------------- map_server
def test_depot_cells_are_map_servers_trinary_values():
    # Reference: the rule of map_io.cpp written out on the raw PGM bytes (no Pillow).
    pixels = read_pgm(os.path.join(NAV2, 'depot.pgm')).astype(float)
    occ = (255.0 - pixels) / 255.0
    expected = np.where(occ > 0.65, 100, np.where(occ < 0.25, 0, -1))[::-1]
    values = map_values(os.path.join(NAV2, 'depot.pgm'), occupied_thresh=0.65,
                        free_thresh=0.25)
    assert values.shape == (307, 604)
    np.testing.assert_array_equal(values, expected)
    world = load_world_file(DEPOT)
    assert world.shape == (604, 307) and world.resolution == 0.05
    np.testing.assert_allclose(world.origin, [0.0, 0.0])
    np.testing.assert_allclose(world.upper, [30.2, 15.35])
    # Same cells as the map topic's rule on those values, radius and all.
    same = occupancy_to_world(expected, origin=(0.0, 0.0), resolution=0.05, robot_radius=0.2)
    np.testing.assert_array_equal(load_world_file(DEPOT, robot_radius=0.2).occupied,
                                  same.occupied)


def test_row_zero_is_the_image_bottom(tmp_path):
    pixels = np.full((3, 4), 255)
    pixels[0, 0] = 0                      # top-left pixel black
    world = load_world_file(map_file(tmp_path, pixels))
    assert world.shape == (4, 3)
    assert np.argwhere(world.occupied).tolist() == [[0, 2]]
    # origin is the lower-left corner: the black pixel's centre is at x 1.25, y 3.25.
    assert world.cell_of((1.25, 3.25)) == (0, 2)


def test_unknown_cells_follow_allow_unknown_and_thresholds(tmp_path):
    pixels = [[0, 128, 255]]              # occ 1.0, ~0.5, 0.0: 100, -1, 0
    path = map_file(tmp_path, pixels)
    assert load_world_file(path).occupied[:, 0].tolist() == [True, False, False]
    assert load_world_file(path, allow_unknown=False).occupied[:, 0].tolist() == \
        [True, True, False]
    sandbox = load_world_file(SANDBOX)
    closed = load_world_file(SANDBOX, allow_unknown=False)
    assert closed.occupied.sum() > 10 * sandbox.occupied.sum()


def test_negate_scale_raw_and_alpha(tmp_path):
    grey = np.array([[0, 40, 100, 128, 200, 255]], dtype=np.uint8)
    occ = 1.0 - grey / 255.0
    trinary = np.where(occ > 0.65, 100, np.where(occ < 0.25, 0, -1))
    v = map_values(_png(tmp_path, grey))
    np.testing.assert_array_equal(v[0], trinary[0])
    neg = map_values(_png(tmp_path, grey), negate=True)
    occ_n = grey / 255.0
    np.testing.assert_array_equal(neg[0], np.where(occ_n > 0.65, 100,
                                                   np.where(occ_n < 0.25, 0, -1))[0])
    scale = map_values(_png(tmp_path, grey), mode='scale')
    mid = np.rint((occ - 0.25) / 0.4 * 100)
    np.testing.assert_array_equal(scale[0], np.where(occ > 0.65, 100,
                                                     np.where(occ < 0.25, 0, mid))[0])
    raw = map_values(_png(tmp_path, grey), mode='raw')
    np.testing.assert_array_equal(raw[0], [0, 40, 100, -1, -1, -1])
    # Alpha: scale makes a translucent pixel unknown; trinary averages alpha in.
    rgba = np.zeros((1, 2, 4), dtype=np.uint8)
    rgba[..., :3] = 255
    rgba[0, 0, 3], rgba[0, 1, 3] = 255, 0
    path = tmp_path / 'a.png'
    Image.fromarray(rgba, 'RGBA').save(path)
    assert map_values(str(path), mode='scale')[0].tolist() == [0, -1]
    # white + transparent: shade (3 * 1 + 0) / 4 = 0.75, occ 0.25: neither free nor occupied
    assert map_values(str(path), mode='trinary')[0].tolist() == [0, -1]


def test_sixteen_bit_images(tmp_path):
    # 16-bit grey (PNG: Pillow mode I;16; PGM: mode I) on map_server's 16-bit scale.
    grey = np.array([[0, 16383, 32768, 65535]], dtype=np.uint16)
    occ = 1.0 - grey / 65535.0
    expected = np.where(occ > 0.65, 100, np.where(occ < 0.25, 0, -1))[0]
    png = tmp_path / 'g16.png'
    Image.fromarray(grey).save(png)
    pgm = tmp_path / 'g16.pgm'
    pgm.write_bytes(b'P5\n4 1\n65535\n' + grey.astype('>u2').tobytes())
    for path in (png, pgm):
        np.testing.assert_array_equal(map_values(str(path))[0], expected, err_msg=str(path))


def _png(tmp_path, pixels):
    path = tmp_path / 'g.png'
    Image.fromarray(pixels).save(path)
    return str(path)


@pytest.mark.parametrize('keys, message', [
    ('resolution: 0.5\norigin: [0, 0, 0.1]\nnegate: 0\noccupied_thresh: 0.65\n'
     'free_thresh: 0.25\n', 'yaw 0.1'),
    ('resolution: 0.5\norigin: [0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n',
     "'origin' must be"),
    ('resolution: 0.5\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 1.5\nfree_thresh: 0.25\n',
     "'occupied_thresh' must be in 0..1"),
    ('resolution: 0.5\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.6\n'
     'free_thresh: -0.1\n', "'free_thresh' must be in 0..1"),
    ('resolution: 0.5\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.3\nfree_thresh: 0.6\n',
     'must be smaller than'),
    ('resolution: 0\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.6\nfree_thresh: 0.2\n',
     "'resolution' must be positive"),
    ('resolution: fine\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.6\n'
     'free_thresh: 0.2\n', "'resolution' must be a number"),
    ('resolution: 0.5\norigin: [0, 0, 0]\nnegate: 2\noccupied_thresh: 0.6\nfree_thresh: 0.2\n',
     "'negate' must be 0 or 1"),
    ('resolution: 0.5\norigin: [0, 0, 0]\noccupied_thresh: 0.6\nfree_thresh: 0.2\n',
     "missing key 'negate'"),
    ('mode: binary\n' + MAP_KEYS, "'mode' must be one of trinary, scale, raw"),
], ids=['yaw', 'origin 2', 'occupied 1.5', 'free -0.1', 'free >= occupied', 'resolution 0',
        'resolution str', 'negate 2', 'no negate', 'bad mode'])
def test_malformed_map_server_yaml(tmp_path, keys, message):
    path = map_file(tmp_path, [[0, 255]], keys=keys)
    with pytest.raises(WorldError, match=message) as info:
        load_world_file(path)
    assert str(info.value).startswith(path)


def test_map_server_image_problems(tmp_path):
    path = tmp_path / 'm.yaml'
    path.write_text('image: absent.pgm\n' + MAP_KEYS)
    with pytest.raises(WorldError, match='absent.pgm: cannot read map image: No such file'):
        load_world_file(str(path))
    (tmp_path / 'text.pgm').write_text('P5 this is not an image\n')
    path.write_text('image: text.pgm\n' + MAP_KEYS)
    with pytest.raises(WorldError, match='text.pgm: not a map image Pillow can read'):
        load_world_file(str(path))
    path.write_text("image: ''\n" + MAP_KEYS)
    with pytest.raises(WorldError, match="'image' must be a file name"):
        load_world_file(str(path))
    big = map_file(tmp_path, np.zeros((20, 30)))
    with pytest.raises(WorldTooLargeError, match=r'600 pixels.*max_cells=599.*--max-cells'):
        load_world_file(big, max_cells=599)


def test_cli_plans_on_the_depot_map(capsys):
    from pfaco_ros.plan import main as cli_main
    rc = cli_main(['--world', DEPOT, '--robot-radius', '0.2', '--start', '2', '2',
                   '--goal', '28', '13', '--iterations', '5', '--ants', '10', '--json'])
    out = capsys.readouterr().out
    assert rc == 0, out
    import json
    path = np.array(json.loads(out)['path'])
    np.testing.assert_allclose(path[[0, -1]], [[2, 2], [28, 13]])
    world = load_world_file(DEPOT, robot_radius=0.2)
    assert Planner(world).checker.path_free(path)
    # --robot-radius is refused for a YAML world file, which sets its own.
    rc = cli_main(['--world', os.path.join(HERE, '..', 'config', 'worlds', 'paper_city.yaml'),
                   '--robot-radius', '0.2', '--json'])
    assert rc == 1 and 'sets its own robot_radius' in capsys.readouterr().out


def test_cli_allow_unknown_flags(capsys):
    from pfaco_ros.plan import main as cli_main
    unknown, free = ['-9.975', '-9.975'], ['-0.025', '1.525']   # tb3_sandbox cells -1 and 0
    base = ['--world', SANDBOX, '--planner', 'astar', '--json', '--start', *unknown]
    # Default for a map_server map: unknown cells are free, as on the map topic.
    assert cli_main(base + ['--goal', *unknown]) == 0
    capsys.readouterr()
    assert cli_main(base + ['--goal', *free, '--no-allow-unknown']) == 1
    assert '"START_OCCUPIED"' in capsys.readouterr().out
    # For an OctoMap the default is the other way round; --allow-unknown opens it.
    outside = ['10.0', '7.0', '2.6']
    base = ['--world', GEB079, '--resolution', '0.32', '--planner', 'astar', '--json',
            '--start', *outside, '--goal', *outside]
    assert cli_main(base) == 1 and '"START_OCCUPIED"' in capsys.readouterr().out
    assert cli_main(base + ['--allow-unknown']) == 0


def test_cli_max_cells_names_the_limit(capsys):
    from pfaco_ros.plan import main as cli_main
    rc = cli_main(['--world', DEPOT, '--max-cells', '1000', '--start', '2', '2', '--goal',
                   '28', '13', '--json'])
    out = capsys.readouterr().out
    assert rc == 1 and '"WORLD_TOO_LARGE"' in out and 'max_cells=1000' in out
    assert '--max-cells' in out and 'max_cells' in out


# ------------------------------------------------------------------- OctoMap
def test_geb079_voxels_match_the_tree():
    world = load_world_file(GEB079, allow_unknown_3d=True)
    assert world.resolution == pytest.approx(0.08) and world.shape == (487, 187, 39)
    np.testing.assert_allclose(world.origin, [-8.0, -7.52, -0.32], atol=1e-9)
    np.testing.assert_allclose(world.upper, [30.96, 7.44, 2.8], atol=1e-9)
    # 137,745 occupied 0.08 m leaves + 5,983 of 0.16 m (8 voxels) + one of 0.32 m (64).
    assert int(world.raw.sum()) == 137745 + 5983 * 8 + 64
    closed = load_world_file(GEB079)
    # Free voxels: 243,351 + 36,154 x 8 + 4,678 x 64 + 232 x 512 tree cells.
    assert int((~closed.raw).sum()) == 243351 + 36154 * 8 + 4678 * 64 + 232 * 512


def test_ot_files_read_like_bt_files(tmp_path):
    import pyoctomap
    tree = pyoctomap.OcTree(0.1)
    assert tree.readBinary(GEB079)
    path = tmp_path / 'geb079.ot'
    assert tree.write(str(path))
    bt = load_world_file(GEB079, resolution=0.32)
    ot = load_world_file(str(path), resolution=0.32)
    assert ot.shape == bt.shape
    np.testing.assert_array_equal(ot.raw, bt.raw)


def test_coarser_octomap_voxels_are_conservative():
    fine = load_world_file(GEB079, allow_unknown_3d=True)
    coarse = load_world_file(GEB079, resolution=0.2, allow_unknown_3d=True)  # -> 0.16 m
    assert coarse.resolution == pytest.approx(0.16)
    # Every occupied fine voxel lies in an occupied coarse voxel.
    cells = np.argwhere(fine.raw)
    assert coarse.raw[tuple(((fine.points_of(cells) - coarse.origin) // 0.16).astype(int).T)
                      ].all()
    assert voxel_factor(0.08, 0.5) == 4 and voxel_factor(0.08, 0.1) == 1
    assert voxel_factor(0.08, None) == 1 and voxel_factor(0.1, 0.8) == 8


def test_unknown_octomap_space_is_not_planned_through_by_default():
    outside = (10.0, 7.0, 2.6)           # inside the tree's box, never observed
    closed = load_world_file(GEB079)
    open_ = load_world_file(GEB079, allow_unknown_3d=True)
    assert not closed.is_free(closed.cell_of(outside))
    assert open_.is_free(open_.cell_of(outside))


def test_cli_plans_through_the_geb079_corridor(capsys):
    from pfaco_ros.plan import main as cli_main
    args = ['--world', GEB079, '--resolution', '0.16', '--robot-radius', '0.1',
            '--start', *map(str, GEB_START), '--goal', *map(str, GEB_GOAL), '--json']
    rc = cli_main(args + ['--planner', 'astar'])
    out = capsys.readouterr().out
    assert rc == 0, out
    import json
    path = np.array(json.loads(out)['path'])
    world = load_world_file(GEB079, resolution=0.16, robot_radius=0.1)
    assert Planner(world).checker.path_free(path)
    # Every cell of the path is scanned free space: no shortcut through unknown voxels.
    closed = load_world_file(GEB079, resolution=0.16)
    assert all(closed.is_free(closed.cell_of(p)) for p in path)
    rc = cli_main(args + ['--iterations', '3', '--ants', '10'])
    assert rc == 0, capsys.readouterr().out


def test_octomap_leaves_larger_than_a_voxel_and_small_trees(tmp_path):
    import pyoctomap
    tree = pyoctomap.OcTree(0.1)
    # Eight free children of one 0.2 m node: writeBinary prunes them into one 0.2 m leaf.
    for x in (0.05, 0.15):
        for y in (0.05, 0.15):
            for z in (0.05, 0.15):
                tree.updateNode(np.array([x, y, z]), False)
    tree.updateNode(np.array([0.35, 0.05, 0.05]), True)
    path = tmp_path / 't.bt'
    assert tree.writeBinary(str(path))
    back = pyoctomap.OcTree(0.1)
    assert back.readBinary(str(path))
    assert sorted(round(leaf.getSize(), 3) for leaf in back.begin_leafs()) == [0.1, 0.2]
    world = load_world_file(str(path), allow_unknown_3d=False)
    assert world.shape == (4, 2, 2) and world.resolution == pytest.approx(0.1)
    # x 0..0.2 known free (the 0.2 m leaf expanded), x 0.2..0.3 unknown, x 0.3..0.4 occupied
    # at y, z < 0.1, unknown elsewhere.
    free = ~world.occupied
    assert free[:2].all() and not free[2:].any()
    assert world.raw[3, 0, 0] and load_world_file(str(path), allow_unknown_3d=True).raw.sum() == 1
    coarse = load_world_file(str(path), resolution=0.2)
    assert coarse.shape == (2, 1, 1) and coarse.occupied.tolist() == [[[False]], [[True]]]


@pytest.mark.parametrize('make, message', [
    (lambda p, good: p.write_bytes(good[:len(good) // 2]), 'corrupt or truncated'),
    (lambda p, good: p.write_bytes(good[:200] + os.urandom(5000)), 'corrupt or truncated'),
    (lambda p, good: p.write_bytes(b''), 'not an OctoMap .bt file'),
    (lambda p, good: p.write_bytes(os.urandom(5000)), 'not an OctoMap .bt file'),
    (lambda p, good: p.write_bytes(good.replace(b'id OcTree', b'id ColorOcTree', 1)),
     "holds a 'ColorOcTree'"),
], ids=['truncated', 'random body', 'empty', 'random', 'other tree type'])
def test_corrupt_octomap_files(tmp_path, make, message):
    with open(GEB079, 'rb') as f:
        good = f.read()
    path = tmp_path / 'bad.bt'
    make(path, good)
    with pytest.raises(WorldError, match=message) as info:
        load_world_file(str(path))
    assert str(info.value).startswith(str(path)) and '\n' not in str(info.value)


def test_octomap_over_max_cells_names_the_limit():
    with pytest.raises(WorldTooLargeError, match=r'max_cells=1000 .*--max-cells'):
        load_world_file(GEB079, max_cells=1000)


def test_a_missing_reader_library_is_a_world_error(monkeypatch):
    # A native ROS install may lack pyoctomap (PyPI only): one line, not a traceback.
    monkeypatch.setitem(sys.modules, 'pyoctomap', None)
    monkeypatch.setitem(sys.modules, 'PIL', None)
    with pytest.raises(WorldError, match='reading OctoMap files needs pyoctomap'):
        load_world_file(GEB079)
    with pytest.raises(WorldError, match='reading map images needs Pillow'):
        load_world_file(DEPOT)
