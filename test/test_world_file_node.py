"""The node on the world files users already have, and on unreadable ones, over DDS."""

import json
import os
import subprocess

from diagnostic_msgs.msg import DiagnosticStatus
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.world import load_world_file
from planner_harness import SMALL
import pytest
from test_node_process import executable
from test_robustness import Session
from test_unreadable_files import ALIAS_BOMB, fifo, link_to, text_file
from test_world_files import DEPOT, GEB079, GEB_GOAL, GEB_START


def plan_ok(h, start, goal):
    """Return the path of one plan_path call, checking that it succeeded."""
    t = Session(h, with_world=False)
    h.peer.wait_for(lambda: h.node.scheduler.prepared, 30, 'the world file')
    pts, s = t.call(t.request(start, goal))
    assert s['_level'] in (DiagnosticStatus.OK, DiagnosticStatus.WARN), s
    assert len(pts) >= 2 and s['error_code'] == 'NONE', s
    return pts


def test_node_plans_on_a_map_server_world_file(harness):
    h = harness({**SMALL, 'smooth': False, 'world_file': DEPOT, 'robot_radius': 0.2})
    pts = plan_ok(h, [2.0, 2.0], [28.0, 13.0])
    world = load_world_file(DEPOT, robot_radius=0.2)
    assert Planner(world).checker.path_free(pts[:, :2])
    assert pts[0, :2].tolist() == [2.0, 2.0] and pts[-1, :2].tolist() == [28.0, 13.0]
    # The node's robot_radius applies to the map (which carries none): free at 0 m, not here.
    near_wall = [23.775, 5.675]
    assert load_world_file(DEPOT).is_free(world.cell_of(near_wall))
    t = Session(h, with_world=False)
    pts, s = t.call(t.request(near_wall, [28.0, 13.0]))
    assert len(pts) == 0 and s['error_code'] == 'START_OCCUPIED', s


def test_a_map_server_world_file_is_in_the_nodes_map_frame(harness):
    # A map_server map names no frame: it is in map_frame, whatever that is.
    h = harness({**SMALL, 'smooth': False, 'world_file': DEPOT, 'map_frame': 'world',
                 'planner': 'astar'})
    t = Session(h, with_world=False)
    h.peer.wait_for(lambda: h.node.scheduler.prepared, 30, 'the world file')
    frame = {'frame': 'world'}
    pts, s = t.call(t.request([2.0, 2.0], [28.0, 13.0], start_kw=frame, goal_kw=frame))
    assert len(pts) >= 2 and s['error_code'] == 'NONE', s


def test_node_plans_on_an_octomap_world_file_inside_the_scan(harness):
    h = harness({**SMALL, 'smooth': False, 'planner': 'astar', 'world_file': GEB079,
                 'resolution': 0.2, 'robot_radius': 0.1})
    pts = plan_ok(h, list(GEB_START), list(GEB_GOAL))
    world = load_world_file(GEB079, resolution=0.2, robot_radius=0.1)
    assert world.resolution == pytest.approx(0.16)
    assert Planner(world).checker.path_free(pts)


@pytest.mark.parametrize('make', [fifo, link_to('/dev/urandom'), text_file(ALIAS_BOMB)],
                         ids=['FIFO', '/dev/urandom', 'alias bomb'])
def test_unreadable_world_file_starts_the_node_answering_no_map(harness, tmp_path, capfd,
                                                                make):
    path = make(tmp_path / 'world.yaml')
    h = harness({**SMALL, 'world_file': str(path)})
    err = capfd.readouterr().err
    assert f'world_file refused: INVALID_WORLD: {os.fspath(path)}' in err
    assert 'Traceback' not in err
    t = Session(h, with_world=False)
    pts, s = t.call(t.request([1.0, -4.0, 1.0], [5.0, 17.0, 3.0]))
    assert len(pts) == 0 and s['error_code'] == 'NO_MAP'


@pytest.mark.parametrize('world, extra', [
    (DEPOT, ['--robot-radius', '0.2', '--start', '2', '2', '--goal', '28', '13']),
    (GEB079, ['--resolution', '0.16', '--robot-radius', '0.1',
              '--start', *map(str, GEB_START), '--goal', *map(str, GEB_GOAL)]),
], ids=['depot.yaml', 'geb079.bt'])
def test_installed_pfaco_plan_on_the_shipped_maps(world, extra):
    # The executable colcon installs, as a user runs it on the files in test/data.
    run = subprocess.run([executable('pfaco_plan'), '--world', world, '--planner', 'astar',
                          '--json', *extra], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    out = json.loads(run.stdout)
    assert out['success'] and len(out['path']) >= 2


def test_installed_pfaco_plan_on_an_unreadable_file(tmp_path):
    path = fifo(tmp_path / 'world.yaml')
    run = subprocess.run([executable('pfaco_plan'), '--world', str(path)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and 'Traceback' not in run.stderr, run.stderr
    assert run.stdout.strip().splitlines() == [
        f'pfaco: FAILED INVALID_WORLD: {path}: cannot read world file: it is a FIFO '
        '(named pipe), not a file']
