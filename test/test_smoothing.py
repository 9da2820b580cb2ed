"""The smoother's compiled random-shortcut pass against its Python loop, through the public API.

``smooth_path_within`` runs the compiled pass when it is given a :class:`GridTest` of a
voxel world, and the Python loop otherwise. Here the Python loop gets a checker whose
segment test is that same ``GridTest`` (:class:`_GridChecker`), so both pipelines test
every segment alike (string pulling and vertex reduction included) and only the random
pass differs in how it runs.
"""

import numpy as np
from pfaco_ros.core import smoothing
from pfaco_ros.core.errors import PlanningError
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.smoothing import GridTest, smooth_path_within
from pfaco_ros.core.world import World
import pytest

TRIES = 300        # random shortcut tries per path [-]


def _posts(ndim: int, seed: int) -> World:
    """Return a voxel world of random posts and a wall with a gap (2D or 3D)."""
    rng = np.random.default_rng(seed)
    shape = (60, 50) if ndim == 2 else (30, 25, 12)
    raw = np.zeros(shape, dtype=bool)
    raw[tuple(rng.integers(0, n, 15 * ndim) for n in shape)] = True
    raw[shape[0] // 2, 5:] = True
    res = 0.1 if ndim == 2 else 0.2
    return World.from_voxels(raw, origin=[0.0] * ndim, resolution=res,
                             robot_radius=1.5 * res + 0.1)


def _astar_paths(p: Planner, rng, n: int) -> list:
    """Return up to ``n`` A* paths [m] between random free cells of ``p``'s world."""
    world = p.world
    free = np.argwhere(~world.occupied)
    paths = []
    for _ in range(10 * n):
        a, b = (world.point_of(free[k]) for k in rng.integers(len(free), size=2))
        try:
            paths.append(p.plan(a, b, planner='astar', smooth=False).path)
        except PlanningError:   # an end in another free region: another pair
            continue
        if len(paths) == n:
            break
    return paths


class _GridChecker:
    """A checker whose segment test is a ``GridTest``'s: the Python loop on the grid."""

    def __init__(self, grid: GridTest):
        self._grid = grid

    def segment_free(self, a, b, margin: float = 0.0) -> bool:
        known = self._grid.settle(np.asarray(a, float), np.asarray(b, float))
        assert known is not None, 'a voxel world: the grid decides every segment'
        return known


def _both(path: np.ndarray, p: Planner, grid: GridTest, seed: int, tries: int = TRIES):
    """Return (compiled, Python loop) smoothings of ``path`` with the same draws."""
    compiled, done = smooth_path_within(path, p.checker, rng=np.random.default_rng(seed),
                                        shortcuts=tries, grid=grid)
    python, done_too = smooth_path_within(path, _GridChecker(grid),
                                          rng=np.random.default_rng(seed), shortcuts=tries)
    assert done and done_too
    return compiled, python


@pytest.mark.parametrize('ndim', [2, 3])
def test_compiled_shortcuts_equal_the_python_loop(ndim):
    """Same draws, same path, on A* paths of random worlds (many tries take a shortcut)."""
    taken = 0
    for seed in range(6):
        world = _posts(ndim, seed)
        p = Planner(world)
        grid = GridTest(world)
        rng = np.random.default_rng(seed)
        for k, path in enumerate(_astar_paths(p, rng, 4)):
            compiled, python = _both(path, p, grid, 100 * seed + k)
            assert np.array_equal(compiled, python), seed
            pulled, _ = smooth_path_within(path, p.checker, shortcuts=0, grid=grid)
            taken += not np.array_equal(compiled, pulled)   # the random pass changed it
    assert taken >= 10


def test_a_try_too_close_to_call_is_decided_as_the_python_loop_does(monkeypatch):
    """Every length test handed back (margin huge): the path is still the Python one."""
    world = _posts(2, 0)
    p = Planner(world)
    grid = GridTest(world)
    path = max(_astar_paths(p, np.random.default_rng(0), 4), key=len)
    asked = []
    monkeypatch.setattr(smoothing, 'random_shortcuts',
                        _asking(smoothing.random_shortcuts, asked))
    compiled, python = _both(path, p, grid, 1, tries=200)
    assert np.array_equal(compiled, python) and len(asked) > 10


def _asking(kernel, asked: list):
    """Return the kernel, made to hand every try back (as if each were too close to call)."""
    def wrapped(pts, draws, start, stop, *args):
        if pts.shape[0] < 3:
            return kernel(pts, draws, start, stop, *args)
        asked.append(start)
        return pts, start, smoothing.SHORTCUTS_ASK
    return wrapped
