"""The local search (_kernels.straighten) against a plain reference without its shortcuts."""

import numpy as np
from pfaco_ros.core import _kernels as kn
from pfaco_ros.core.colony import Colony, kernel_arrays, LS_WINDOW
from pfaco_ros.core.graph import GridGraph
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.settings import Settings
from pfaco_ros.core.world import World
import pytest


def _reference(graph: GridGraph, path: np.ndarray, window: int):
    """Straighten as documented, every line traced move by move, no bound, no early test."""
    cells = graph.cells(path)
    moves = [tuple(v) for v in graph.move_vecs]
    steps = [graph.costs[moves.index(tuple(b - a))] for a, b in zip(cells[:-1], cells[1:])]
    prefix = np.zeros(len(path))
    for i in range(1, len(path)):                   # arc length at each node, summed in order
        prefix[i] = prefix[i - 1] + steps[i - 1]

    def line(i, k):
        a, b = cells[i], cells[k]
        n = int(np.abs(b - a).max())
        prev, flat, cost, out = a.copy(), int(path[i]), 0.0, []
        for t in range(1, n + 1):
            nxt = a + np.floor((b - a) * t / n + 0.5).astype(np.int64)
            m = moves.index(tuple(nxt - prev))
            if not (int(graph.mask[flat]) >> m) & 1:
                return None, np.inf
            cost += graph.costs[m]
            flat += int(graph.deltas[m])
            out.append(flat)
            prev = nxt
        return out, cost

    out, total, i = [int(path[0])], 0.0, 0
    while i < len(path) - 1:
        jump, jump_cost, cells_to = i + 1, prefix[i + 1] - prefix[i], [int(path[i + 1])]
        for k in range(min(len(path) - 1, i + window), i + 1, -1):
            old = prefix[k] - prefix[i]
            got, c = line(i, k)
            if got is not None and c < old - 1e-9:
                jump, jump_cost, cells_to = k, c, got
                break
        out += cells_to
        total += jump_cost
        i = jump
    return np.array(out), total


def _ant_paths(world: World, count: int, seed: int):
    """Loop-free, unstraightened ant paths between random free cells of one region."""
    planner = Planner(world)
    g = planner.graph
    rng = np.random.default_rng(seed)
    free = np.argwhere(~world.occupied & (planner.labels == np.bincount(
        planner.labels[planner.labels > 0]).argmax()))
    paths = []
    while len(paths) < count:
        a, b = free[rng.integers(len(free), size=2)]
        if np.abs(a - b).max() < 6:
            continue
        c = Colony(g, g.flat(tuple(a)), g.flat(tuple(b)),
                   Settings(local_search=False, ants=1, iterations=1, coarse_cell=0.0),
                   seed=int(rng.integers(1 << 30)))
        c.run()
        paths.append(c.best_path)
    return g, paths


@pytest.mark.parametrize('shape,density', [((40, 36), 0.12), ((40, 36), 0.0),
                                           ((14, 12, 10), 0.1)])
def test_straighten_equals_the_reference(shape, density):
    raw = np.random.default_rng(len(shape)).random(shape) < density
    world = World.from_voxels(raw, origin=np.zeros(len(shape)), resolution=0.25)
    g, paths = _ant_paths(world, 4, seed=len(shape))
    stop = np.zeros(1, dtype=np.uint8)
    for path in paths:
        for window in (LS_WINDOW, 7):
            got, length = kn.straighten(kernel_arrays(g), path, window, stop)
            want, want_length = _reference(g, path, window)
            assert got.tolist() == want.tolist()
            assert length == want_length
