"""Moving AI maps: the A* reference reproduces the published optimal lengths."""

import os

import numpy as np

from pfaco_ros.core.astar import astar
from pfaco_ros.core.errors import WorldError
from pfaco_ros.core.graph import GridGraph
from pfaco_ros.core.movingai import load_any, load_map, load_scenarios
import pytest

MAPS_2D = ['den201d', 'den312d', 'Boston_0_256', 'maze512-32-9', 'random512-40-5',
           '64room_005']
MAPS_3D = ['Simple', 'Complex']


def _sample(scenarios, count):
    """Evenly spread over the file, always including the last (longest) ones."""
    idx = np.unique(np.linspace(0, len(scenarios) - 1, count).round().astype(int))
    return [scenarios[i] for i in idx]


@pytest.mark.parametrize('name', MAPS_2D + MAPS_3D)
def test_astar_reproduces_optimal_lengths(benchmarks, name):
    three_d = name in MAPS_3D
    path = os.path.join(benchmarks, '3d' if three_d else '2d',
                        name + ('.3dmap' if three_d else '.map'))
    world = load_any(path)
    graph = GridGraph(world)
    scen = load_scenarios(path + ('.3dscen' if three_d else '.scen'))
    for s in _sample(scen, 6 if three_d else 10):
        nodes, length, _ = astar(graph, graph.flat(s.start), graph.flat(s.goal))
        assert abs(length - s.optimal) < 1e-4, (name, s)
        assert graph.is_valid_path(nodes)
        assert abs(graph.path_length(nodes) - length) < 1e-6


def test_map_conventions(benchmarks):
    world = load_map(os.path.join(benchmarks, '2d', 'den201d.map'))
    assert world.shape == (37, 37)                     # (width, height): x column, y row
    assert world.occupied[0, 0]                        # '@' in the top-left corner
    assert world.is_free((11, 23)) and world.is_free((8, 23))
    assert world.cell_of([11, 23]) == (11, 23)         # coordinates are cell indices


def test_unknown_map_character(tmp_path):
    f = tmp_path / 'x.map'
    f.write_text('type octile\nheight 2\nwidth 3\nmap\n...\n.?.\n')
    with pytest.raises(WorldError, match=r"x.map:6: unknown map character '\?'"):
        load_map(str(f))


def test_malformed_map_header_and_rows(tmp_path):
    f = tmp_path / 'h.map'
    f.write_text('type octile\nheight two\nwidth 3\nmap\n...\n')
    with pytest.raises(WorldError, match='integer'):
        load_map(str(f))
    f.write_text('type octile\nheight 2\nwidth 3\nmap\n...\n..\n')
    with pytest.raises(WorldError, match='2 characters, expected 3'):
        load_map(str(f))


def test_malformed_scenarios(tmp_path):
    f = tmp_path / 'a.map.scen'
    f.write_text('version 1\n0\ta.map\t3\t2\t0\t0\tx\t1\t2.0\n')
    with pytest.raises(WorldError, match='a.map.scen:2: cannot parse'):
        load_scenarios(str(f))
    g = tmp_path / 'b.3dmap.3dscen'
    g.write_text('version 1\nb.3dmap\n1 2 3 4 5\n')
    with pytest.raises(WorldError, match='expected 8 fields'):
        load_scenarios(str(g))


def test_malformed_3dmap(tmp_path):
    f = tmp_path / 'c.3dmap'
    f.write_text('voxel 2 2 2\n0 0 5\n')
    with pytest.raises(WorldError, match='outside'):
        load_any(str(f))
    f.write_text('voxels 2 2\n')
    with pytest.raises(WorldError, match='voxel X Y Z'):
        load_any(str(f))
