"""The smoother's compiled segment tests and shortcut pass against fcl and its Python loop.

``smooth_path_within`` runs the compiled pass when it is given a :class:`SegmentTest`,
and the Python loop otherwise. Here the Python loop gets a checker whose
segment test is that same ``SegmentTest`` (:class:`_GridChecker`), so both pipelines test
every segment alike (string pulling and vertex reduction included) and only the random
pass differs in how it runs.
"""

import numpy as np
from pfaco_ros.core import smoothing
from pfaco_ros.core.collision import CollisionChecker
from pfaco_ros.core.errors import PlanningError
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.settings import PAPER_PFACO, Settings
from pfaco_ros.core.smoothing import SegmentTest, smooth_path_within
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
    """A checker whose segment test is a ``SegmentTest``'s: the Python loop on the grid."""

    def __init__(self, grid: SegmentTest):
        self._grid = grid

    def segment_free(self, a, b, margin: float = 0.0) -> bool:
        known = self._grid.settle(np.asarray(a, float), np.asarray(b, float))
        assert known is not None, 'a voxel world: the grid decides every segment'
        return known


def _both(path: np.ndarray, p: Planner, grid: SegmentTest, seed: int, tries: int = TRIES):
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
        grid = SegmentTest(world)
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
    grid = SegmentTest(world)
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


def _box_world(ndim: int, seed: int) -> World:
    """Return a box world of 12 random boxes (2D: 20 x 20 m, 3D: 20 x 20 x 8 m), r = 0.3 m."""
    rng = np.random.default_rng(seed)
    upper = np.array([20.0, 20.0, 8.0][:ndim])
    boxes = []
    for _ in range(12):
        lo = rng.uniform(0.0, upper - 1.0)
        boxes.append([lo.tolist(), np.minimum(lo + rng.uniform(0.2, 3.0, ndim), upper).tolist()])
    return World.from_boxes(bounds_min=[0.0] * ndim, bounds_max=upper.tolist(),
                            resolution=0.5, boxes=boxes, robot_radius=0.3)


def _grazing(world: World, rng, gap: float):
    """Return a segment passing ``gap`` [m] beyond the smoother's reach of a box's side.

    A corner, an edge or a face: from a point that far out along the outward normal
    there, across that normal.
    """
    ndim = world.ndim
    lo, hi = world.boxes[rng.integers(len(world.boxes))]
    side = rng.integers(0, 3, ndim)                  # per axis: below, within, above
    if not side.any() or (side == 1).all():
        side[rng.integers(ndim)] = 2
    point = np.where(side == 0, lo, np.where(side == 2, hi, rng.uniform(lo, hi)))
    normal = np.where(side == 0, -1.0, np.where(side == 2, 1.0, 0.0))
    normal /= np.linalg.norm(normal)
    reach = world.robot_radius + smoothing.MARGIN + gap
    across = rng.normal(size=ndim)
    across -= across.dot(normal) * normal            # along the tangent plane there
    across *= rng.uniform(0.0, 2.0) / max(np.linalg.norm(across), 1e-12)
    centre = point + reach * normal
    return centre - across * rng.uniform(0.0, 1.0), centre + across


def _segments(world: World, rng, count: int) -> list:
    """Return random segments of ``world`` of every kind the smoother meets, and some not.

    Each as (a, b, whether it is built to pass within the box test's unsure band).
    """
    lower, upper = world.origin, world.origin + np.asarray(world.shape) * world.resolution
    out = []
    for k in range(count):
        kind = k % 5
        if kind == 0:                                # anywhere, any length
            a = rng.uniform(lower, upper)
            b = np.clip(a + rng.normal(0.0, 3.0, world.ndim), lower, upper)
        elif kind == 1:                              # zero length
            a = rng.uniform(lower, upper)
            b = a.copy()
        elif kind == 2:                              # an end outside, or on, the bounds
            a = rng.uniform(lower, upper)
            b = a.copy()
            axis = rng.integers(world.ndim)
            offset = rng.choice([-1e-3, -1e-10, 1e-10, 1e-3])     # out, in the slack
            b[axis] = rng.choice([lower[axis], upper[axis]]) + offset
        else:                                        # grazing a corner, an edge or a face
            gap = rng.choice([-1e-3, -1e-4, -2e-6, 2e-6, 1e-4, 1e-3])
            a, b = _grazing(world, rng, gap)
            out.append((a, b, abs(gap) < SegmentTest.BOX_TOLERANCE))
            continue
        out.append((a, b, False))
    return out


@pytest.mark.parametrize('ndim', [2, 3])
def test_the_box_test_agrees_with_fcl_where_it_decides_and_decides_nearly_all(ndim):
    """Random, zero-length, out-of-bounds and grazing segments in random box worlds."""
    counts = {(band, known): 0 for band in (False, True) for known in (True, False, None)}
    for seed in range(4):
        world = _box_world(ndim, seed)
        test = SegmentTest(world)
        checker = CollisionChecker(world)
        for a, b, band in _segments(world, np.random.default_rng(seed), 1500):
            known, exact = test.settle(a, b), checker.segment_free(a, b, smoothing.MARGIN)
            # Never free where fcl collides; and where it decides, fcl's answer: the
            # smoother takes the same shortcuts as with fcl alone.
            assert known is None or known == exact, (seed, a.tolist(), b.tolist(), exact)
            counts[band, known] += 1
    # Undecided: the segments within 10 um of touching (those built 2 um from it), and
    # almost no other.
    assert counts[False, None] <= 2 and counts[True, None] > 100, counts
    assert counts[False, True] > 1500 and counts[False, False] > 1500, counts


def _box_pair(p: Planner, seed: int):
    """Return a (start, goal) pair [m] of random free cells of ``p``'s world in one region."""
    world = p.world
    free = np.argwhere(~world.occupied)
    rng = np.random.default_rng(seed)
    while True:
        a, b = (world.point_of(free[k]) for k in rng.integers(len(free), size=2))
        if p.connected(p.snap(a, is_goal=False), p.snap(b, is_goal=True)):
            return a, b


@pytest.mark.parametrize('preset', ['default', 'paper_pfaco'])
def test_box_worlds_smooth_to_the_same_path_as_with_fcl_alone(paper_city, preset):
    """paper_city and a 2D box world: the compiled test gives fcl's path, seed for seed."""
    settings = Settings(ants=20, iterations=20) if preset == 'default' else PAPER_PFACO.replace(
        ants=20, iterations=20)
    city, flat = Planner(paper_city), Planner(_box_world(2, 7))
    cases = [(city, paper_city.start, paper_city.goal, seed) for seed in range(3)]
    cases += [(flat, *_box_pair(flat, seed), seed) for seed in range(3)]
    for p, start, goal, seed in cases:
        grid = p.plan(start, goal, settings=settings, seed=seed).grid_path
        test = SegmentTest(p.world)
        fast, done = _smooth(grid, p.checker, seed, test)
        slow, _ = _smooth(grid, p.checker, seed, None)
        assert done and np.array_equal(fast, slow), (p.world.ndim, seed)
        assert p.checker.path_free(fast, sure_free=test.settle)


def _smooth(grid: np.ndarray, checker, seed: int, test):
    """Smooth ``grid`` with seed ``seed``: with the compiled ``test``, or fcl alone (None)."""
    return smooth_path_within(grid, checker, rng=np.random.default_rng(seed), grid=test)


def test_fcl_checks_only_what_the_box_test_leaves_open(paper_city, monkeypatch):
    """A smoothed plan on paper_city queries fcl once per segment the test is unsure of."""
    p = Planner(paper_city)
    settings = Settings(ants=10, iterations=10)
    p.plan(paper_city.start, paper_city.goal, settings=settings, seed=0, smooth=True)
    unsure, queries = [], []
    settle, segment_free = SegmentTest.settle, CollisionChecker.segment_free

    def spy_settle(self, a, b):
        known = settle(self, a, b)
        unsure.extend([None] if known is None else [])
        return known

    def spy_fcl(self, *args, **kwargs):
        queries.append(args)
        return segment_free(self, *args, **kwargs)
    monkeypatch.setattr(SegmentTest, 'settle', spy_settle)
    monkeypatch.setattr(CollisionChecker, 'segment_free', spy_fcl)
    results = [p.plan(paper_city.start, paper_city.goal, settings=settings, seed=seed,
                      smooth=True) for seed in range(3)]
    assert len(queries) == len(unsure), (len(queries), len(unsure))
    monkeypatch.undo()
    assert all(r.length < r.grid_length and p.checker.path_free(r.path) for r in results)
