"""The smoother's compiled random-shortcut pass against its Python loop."""

import numpy as np
from pfaco_ros.core import smoothing
from pfaco_ros.core.errors import PlanningError
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.world import World
import pytest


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


def _never() -> smoothing._Deadline:
    return smoothing._Deadline(None)


@pytest.mark.parametrize('ndim', [2, 3])
def test_compiled_shortcuts_equal_the_python_loop(ndim):
    """Same draws, same path, on A* paths of random worlds (many tries take a shortcut)."""
    taken = 0
    for seed in range(6):
        world = _posts(ndim, seed)
        p = Planner(world)
        grid = smoothing.SegmentTest(world)
        rng = np.random.default_rng(seed)
        for path in _astar_paths(p, rng, 4):
            draws = rng.random((300, 4))
            ref = smoothing._python_shortcuts(path, p.checker, grid, draws, _never())
            out = smoothing._compiled_shortcuts(path, p.checker, grid, draws, _never())
            assert np.array_equal(out, ref), seed
            taken += len(ref) != len(path) or not np.array_equal(ref, path)
    assert taken >= 10


def test_a_try_too_close_to_call_is_decided_as_the_python_loop_does(monkeypatch):
    """Every length test handed back (margin huge): the path is still the Python one."""
    world = _posts(2, 0)
    p = Planner(world)
    grid = smoothing.SegmentTest(world)
    path = max(_astar_paths(p, np.random.default_rng(0), 4), key=len)
    draws = np.random.default_rng(1).random((200, 4))
    ref = smoothing._python_shortcuts(path, p.checker, grid, draws, _never())
    asked = []
    real = smoothing._try_shortcut

    def spy(*args):
        asked.append(args)
        return real(*args)
    monkeypatch.setattr(smoothing, '_try_shortcut', spy)
    monkeypatch.setattr(smoothing, 'random_shortcuts', _asking(smoothing.random_shortcuts))
    out = smoothing._compiled_shortcuts(path, p.checker, grid, draws, _never())
    assert np.array_equal(out, ref) and len(asked) > 10


def _asking(kernel):
    """Return the kernel, made to hand every try back (as if each were too close to call)."""
    def wrapped(pts, draws, start, stop, *args):
        if pts.shape[0] < 3:
            return kernel(pts, draws, start, stop, *args)
        return pts, start, smoothing.SHORTCUTS_ASK
    return wrapped
