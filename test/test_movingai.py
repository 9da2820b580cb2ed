"""Moving AI maps: the A* reference reproduces the published optimal lengths."""

import os

import numpy as np

from pfaco_ros.core.astar import astar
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


# Malformed map, scenario and 3dmap files: test_bad_input.py (one table of cases).
