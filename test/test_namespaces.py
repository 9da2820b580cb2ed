"""Several vehicles: two installed planner_nodes in /uav1 and /uav2 plan at the same time.

Each is started as a user would (``--ros-args -r __ns:=/uavN``), gets its own map on
``/uavN/map`` and answers ``/uavN/plan_path`` with a path through the gap of its own map,
while the other plans on the other map; /diagnostics names each node with its namespace.
"""

import os
import subprocess

from messages import grid
import numpy as np
from pfaco_ros import conversions as conv
from pfaco_ros.core.planner import Planner
from pfaco_ros.node import PlannerNode
from pfaco_ros.resources import default_params_path
from pfaco_ros.spinner import Spinner
from planner_harness import dds_context, FIRST_PLAN_TIMEOUT, Peer
import pytest
import rclpy
from std_msgs.msg import Float64MultiArray
from test_node_process import executable, Process
import yaml

VEHICLES = ('uav1', 'uav2')
#: 20 x 20 cells of 1 m; a wall across y = 10 with a 4 m gap: uav1's on the right, uav2's on
#: the left, so a path free on one map crosses the other's wall.
GAPS = {'uav1': slice(16, 20), 'uav2': slice(0, 4)}
START, GOAL = (10.0, 3.0), (10.0, 17.0)
#: A colony that never completes: each plan runs until its time budget and returns its
#: best path, so the two plans overlap in time.
ARGS = ['-p', "world_file:=''", '-p', 'colony.ants:=10', '-p', 'colony.iterations:=1000000',
        '-p', 'colony.patience:=0',
        '-p', 'max_planning_time:=3.0']


def _map(vehicle):
    values = np.zeros((20, 20), np.int8)
    values[10, :] = 100
    values[10, GAPS[vehicle]] = 0
    return grid(values.ravel(), 20, 20)


@pytest.fixture
def fleet():
    """Start planner_node in /uav1 and /uav2; return {vehicle: Peer in its namespace}."""
    ctx = dds_context(offset=70)
    peers = {v: Peer(ctx, namespace=f'/{v}') for v in VEHICLES}
    spinner = Spinner(ctx, [p.node for p in peers.values()], threads=1)
    procs = {v: Process([executable('planner_node'), '--ros-args', '-r', f'__ns:=/{v}']
                        + ARGS, None) for v in VEHICLES}
    yield peers, procs
    for proc in procs.values():
        proc.stop()
    spinner.close()
    for peer in peers.values():
        peer.node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_two_namespaced_nodes_plan_at_the_same_time_on_their_own_maps(fleet):
    peers, procs = fleet
    order = []      # which vehicle each convergence sample came from, in arrival order
    for v, peer in peers.items():
        peer.node.create_subscription(Float64MultiArray, 'planner_node/convergence',
                                      lambda _, v=v: order.append(v), 1000)
        assert peer.client.wait_for_service(timeout_sec=30.0), f'/{v}/plan_path'
        peer.map_pub.publish(_map(v))
    for v, peer in peers.items():
        s = peer.wait_for(lambda v=v, peer=peer: peer.status(f'{v}/planner_node: world'),
                          FIRST_PLAN_TIMEOUT, f'the {v} world')
        assert s['_name'] == f'{v}/planner_node: world' and s['source'] == 'map', s
    futures = {v: peer.call_async(START, GOAL) for v, peer in peers.items()}
    paths = {v: conv.path_to_points(peers[v].result(f, FIRST_PLAN_TIMEOUT)[0])
             for v, f in futures.items()}
    worlds = {v: conv.grid_to_world(_map(v), robot_radius=0.3) for v in VEHICLES}
    for v, other in (VEHICLES, VEHICLES[::-1]):
        assert len(paths[v]) >= 2 and paths[v][-1][:2] == pytest.approx(GOAL), v
        assert Planner(worlds[v]).checker.path_free(paths[v][:, :2]), f'{v} on its own map'
        assert not Planner(worlds[other]).checker.path_free(paths[v][:, :2]), (
            f'{v} planned on the map of {other}')
        stamp = futures[v].goal_stamp
        s = peers[v].wait_for(lambda v=v, stamp=stamp: peers[v].status(
            ': plan', goal_stamp=stamp), 10, f'the {v} plan status')
        assert s['_name'] == f'{v}/planner_node: plan' and s['stopped_by'] == 'timeout', s
        # Its convergence samples reached only the peer in its namespace, and the two
        # plans ran at the same time: each one's samples come between the other's.
        assert peers[v].samples, v
        inside = order[order.index(other):len(order) - order[::-1].index(other)]
        assert v in inside, f'{v} did not plan while {other} planned: {order}'
    # The client executable in a namespace asks the node of that namespace.
    client = subprocess.run([executable('plan_client'), '--start', *map(str, START), '--goal',
                             *map(str, GOAL), '--timeout', '60', '--ros-args', '-r',
                             '__ns:=/uav2'], capture_output=True, text=True, timeout=120)
    assert client.returncode == 0 and 'convergence iteration' in client.stdout, (
        client.stdout + client.stderr)


def test_the_installed_params_file_applies_in_a_namespace(tmp_path):
    # The shipped file with one value changed, so that it differs from the default.
    with open(default_params_path(), encoding='utf-8') as f:
        tree = yaml.safe_load(f)
    (key, section), = tree.items()
    section['ros__parameters']['colony']['ants'] = 7
    path = os.path.join(tmp_path, 'planner.yaml')
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump({key: section}, f)
    ctx = dds_context(offset=71)
    try:
        node = PlannerNode(context=ctx, cli_args=['--ros-args', '-r', '__ns:=/uav1',
                                                  '--params-file', path])
        try:
            assert node.get_fully_qualified_name() == '/uav1/planner_node'
            assert node.config.settings.ants == 7, f'{key!r} does not match /uav1/planner_node'
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
