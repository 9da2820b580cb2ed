"""fcl collision checks: the robot's sphere swept along segments."""

import ctypes
import gc
import sys
import threading

import numpy as np

from pfaco_ros.core.collision import CollisionChecker
from pfaco_ros.core.world import World
import pytest


@pytest.fixture(scope='module')
def box3d():
    world = World.from_boxes(bounds_min=[-5, -5, -5], bounds_max=[5, 5, 5], resolution=0.5,
                             boxes=[([0, 0, -5], [1, 1, 5])], robot_radius=0.3)
    return CollisionChecker(world)


def test_segment_grazing_a_box_corner(box3d):
    # The box edge at (0, 0) runs along z. The segment on the line x + y = -2c
    # passes at sqrt(2)·c from that edge: 0.283 m (touches) and 0.311 m (free).
    for offset, free in ((0.20, False), (0.22, True)):
        a = np.array([-3.0, 3.0, 0.0]) - offset
        b = np.array([3.0, -3.0, 0.0]) - offset
        assert box3d.segment_free(a, b) is free, offset


def test_segment_along_a_face(box3d):
    assert not box3d.segment_free([-2, 1.29, 0], [3, 1.29, 0])   # 0.29 m < radius
    assert box3d.segment_free([-2, 1.31, 0], [3, 1.31, 0])


def test_segment_through_a_gap():
    world = World.from_boxes(bounds_min=[0, 0, 0], bounds_max=[10, 10, 4], resolution=0.5,
                             boxes=[([4, 0, 0], [5, 4, 4]), ([4, 5, 0], [5, 10, 4])],
                             robot_radius=0.3)
    checker = CollisionChecker(world)
    assert checker.segment_free([1, 4.5, 2], [9, 4.5, 2])        # 0.5 m clearance each side
    assert not checker.segment_free([1, 4.75, 2], [9, 4.75, 2])  # 0.25 m from the upper box
    assert not checker.segment_free([1, 2, 2], [9, 2, 2])        # through a box


def test_2d_world_and_bounds():
    world = World.from_boxes(bounds_min=[0, 0], bounds_max=[4, 4], resolution=0.5,
                             boxes=[([1, 1], [3, 3])], robot_radius=0.2)
    checker = CollisionChecker(world)
    assert checker.segment_free([0.5, 0.5], [3.5, 0.5])
    assert not checker.segment_free([0.5, 0.5], [3.5, 3.5])
    assert not checker.segment_free([0.5, 0.5], [5.0, 0.5])      # leaves the bounds
    assert checker.point_free([0.5, 0.5]) and not checker.point_free([1.1, 2.0])
    path = np.array([[0.5, 0.5], [3.5, 0.5], [3.5, 3.5]])
    assert checker.path_free(path)
    assert checker.first_collision(np.array([[0.5, 0.5], [2.0, 2.0]])) == 0


def test_voxel_world_checks_voxels():
    raw = np.zeros((6, 6), bool)
    raw[2:4, :5] = True
    world = World.from_voxels(raw, origin=[0, 0], resolution=1.0)
    checker = CollisionChecker(world)
    assert checker.box_count == 1          # runs merged along x, then along y
    assert not checker.segment_free([0.5, 0.5], [5.5, 0.5])
    assert checker.segment_free([0.5, 5.5], [5.5, 5.5])


def _sampled_clearance(a, b, boxes, samples=2001):
    """Smallest distance [m] from points along a-b to any box: an oracle free of fcl."""
    t = np.linspace(0.0, 1.0, samples)[:, None]
    pts = a + t * (b - a)
    best = np.inf
    for lo, hi in boxes:
        gap = np.maximum(np.maximum(lo - pts, pts - hi), 0.0)
        best = min(best, float(np.sqrt((gap ** 2).sum(axis=1)).min()))
    return best


_BOXES = [(np.array([1.0, 1.0, 0.0]), np.array([2.0, 2.0, 3.0])),
          (np.array([3.0, 0.5, 0.5]), np.array([4.0, 5.0, 1.5])),
          (np.array([4.5, 4.0, 0.0]), np.array([5.5, 5.5, 2.5]))]


@pytest.fixture(scope='module')
def three_boxes():
    world = World.from_boxes(bounds_min=[0, 0, 0], bounds_max=[6, 6, 3], resolution=0.5,
                             boxes=[(lo.tolist(), hi.tolist()) for lo, hi in _BOXES],
                             robot_radius=0.3)
    return CollisionChecker(world)


def test_reused_query_objects_agree_with_an_independent_oracle(three_boxes):
    # The checker moves and resizes one capsule and one sphere for every query; a stale
    # length, radius, rotation or bounding box would show up here as a wrong answer.
    rng = np.random.default_rng(3)
    checked = {True: 0, False: 0}
    for k in range(3000):
        a = rng.uniform([0, 0, 0], [6, 6, 3])
        b = a if k % 5 == 0 else np.clip(a + rng.normal(0.0, 2.0, 3), 0.0, [6, 6, 3])
        margin = (0.0, 1e-3, 0.25)[k % 3]
        radius = three_boxes.radius + margin
        clearance = _sampled_clearance(a, b, _BOXES)
        if abs(clearance - radius) < 0.02:          # too close to call by sampling
            continue
        free = three_boxes.segment_free(a, b, margin)
        assert free == (clearance > radius), (a, b, margin, clearance)
        checked[free] += 1
        if k % 5 == 0 and abs(clearance - three_boxes.radius) > 0.02:     # a point
            assert three_boxes.point_free(a) == (clearance > three_boxes.radius)
    assert min(checked.values()) > 500              # both answers well exercised


def test_checker_shared_by_threads_answers_each_query_as_alone(three_boxes):
    # Points, segments and margins mixed: the sphere and the capsule are both shared. A
    # short switch interval makes the interpreter change threads inside a query often.
    rng = np.random.default_rng(4)
    a = rng.uniform([0, 0, 0], [6, 6, 3], size=(400, 3))
    b = np.clip(a + rng.normal(0.0, 2.0, (400, 3)), 0.0, [6, 6, 3])
    b[::4] = a[::4]
    margins = np.array([0.0, 1e-3, 0.25, 0.0])[np.arange(400) % 4]

    def answers():
        return [(three_boxes.segment_free(p, q, m), three_boxes.point_free(q))
                for p, q, m in zip(a, b, margins)]

    alone = answers()
    results = {}

    def worker(i):
        results[i] = answers()

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)
    try:
        threads = [threading.Thread(target=worker, args=(i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(old)
    assert all(results[i] == alone for i in range(4))


# ------------------------------------------------------- memory (python-fcl leak)
class _Mallinfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        'arena', 'ordblks', 'smblks', 'hblks', 'hblkhd', 'usmblks', 'fsmblks', 'uordblks',
        'fordblks', 'keepcost')]


def _heap_bytes():
    """C heap in use (glibc mallinfo2): where python-fcl's C++ objects live."""
    libc = ctypes.CDLL(None)
    libc.mallinfo2.restype = _Mallinfo2
    info = libc.mallinfo2()
    return info.uordblks + info.hblkhd


def _noisy_world(side=120, seed=0):
    raw = np.random.default_rng(seed).random((side, side)) < 0.1
    return World.from_voxels(raw, origin=[0.0, 0.0], resolution=0.1)


def test_collision_queries_do_not_grow_the_heap():
    # Was a core bug: every query built a new fcl.CollisionObject, and python-fcl
    # 0.7.0.11 frees those with free() instead of delete, leaking the shared_ptr control
    # block (32 B) each time: ~30 KB per smoothed plan, +20.9 % VmRSS over the soak.
    # 60,000 queries of each kind would leak ~3.8 MB.
    world = World.from_boxes(bounds_min=[0.0, 0.0, 0.0], bounds_max=[4.0, 4.0, 2.0],
                             resolution=0.5, boxes=[([1.0, 1.0, 0.0], [2.0, 2.0, 2.0])],
                             robot_radius=0.3)
    checker = CollisionChecker(world)
    points = np.random.default_rng(0).uniform([0, 0, 0], [4, 4, 2], size=(1000, 3))
    for k, p in enumerate(points):
        checker.point_free(p)
        checker.segment_free(p, points[k - 1], 1e-3)
    gc.collect()
    before = _heap_bytes()
    for k in range(60_000):
        checker.point_free(points[k % 1000])
        checker.segment_free(points[k % 1000], points[(7 * k) % 1000], 1e-3)
    gc.collect()
    assert _heap_bytes() - before < 500_000


def test_rebuilt_checkers_do_not_grow_the_heap():
    # A node builds a new checker for every map; with new fcl objects each time the
    # heap would grow by 32 B per box per rebuild (here 100 x ~1,300 boxes: ~4 MB).
    world = _noisy_world()
    for _ in range(3):
        CollisionChecker(world)
    gc.collect()
    before = _heap_bytes()
    for _ in range(100):
        checker = CollisionChecker(world)
        assert not checker.point_free(world.points_of(np.argwhere(world.occupied)[:1])[0])
        del checker
    gc.collect()
    assert CollisionChecker(world).box_count > 1000
    assert _heap_bytes() - before < 500_000


def test_rebuilt_checkers_answer_like_the_first(three_boxes):
    # Reused fcl boxes are resized and moved: a checker built after others were dropped
    # must see exactly its own world, and a checker still alive keeps its own boxes.
    rng = np.random.default_rng(5)
    a = rng.uniform(0.0, 12.0, size=(300, 2))
    b = np.clip(a + rng.normal(0.0, 1.0, (300, 2)), 0.0, 12.0)
    a3 = rng.uniform([0, 0, 0], [6, 6, 3], size=(300, 3))
    b3 = np.clip(a3 + rng.normal(0.0, 2.0, (300, 3)), 0.0, [6, 6, 3])
    alive = [three_boxes.segment_free(p, q) for p, q in zip(a3, b3)]
    noisy = _noisy_world(seed=1)
    first = CollisionChecker(noisy)
    expected = [first.segment_free(p, q) for p, q in zip(a, b)]
    assert 50 < sum(expected) < 250                  # both answers occur
    del first
    for seed in (2, 3):
        CollisionChecker(_noisy_world(seed=seed))
    gc.collect()
    again = CollisionChecker(noisy)
    assert [again.segment_free(p, q) for p, q in zip(a, b)] == expected
    assert [three_boxes.segment_free(p, q) for p, q in zip(a3, b3)] == alive


def test_pool_take_survives_a_finalizer_giving_back_inside_it():
    # The garbage collector may run a dropped checker's finalizer (which gives its
    # objects back) at any point of a take() on the same thread, e.g. while take()
    # makes a new object; with a lock around take() that was a deadlock (seen on
    # Python 3.13). Here the first new object made runs what a finalizer would.
    from pfaco_ros.core.collision import Pool

    returned = [object() for _ in range(5)]
    gave = []

    def make():
        if not gave:
            gave.append(True)
            pool.give(returned)               # what a finalizer would do here
        return object()

    pool = Pool(make)
    pool.give([object() for _ in range(3)])
    got = {}
    worker = threading.Thread(target=lambda: got.update(items=pool.take(6)), daemon=True)
    worker.start()
    worker.join(5.0)
    assert not worker.is_alive(), 'take() blocked on a give() inside it'
    # 3 pooled, 1 made (it gave 5 back), 2 of those: 3 left.
    assert len(got['items']) == 6 and pool.available == 3 and pool.created == 1


def test_a_checker_that_fails_to_build_returns_its_objects(monkeypatch):
    from pfaco_ros.core import collision

    world = _noisy_world(side=40, seed=7)
    gc.collect()
    CollisionChecker(world)
    gc.collect()
    boxes, made = collision.BOXES.available, collision.BOXES.created

    class Boom(Exception):
        pass

    real = collision.fcl.DynamicAABBTreeCollisionManager

    class FailingManager:
        def __init__(self):
            self._m = real()

        def registerObjects(self, objects):
            raise Boom()

        def clear(self):
            self._m.clear()

    monkeypatch.setattr(collision.fcl, 'DynamicAABBTreeCollisionManager', FailingManager)
    with pytest.raises(Boom):
        CollisionChecker(world)
    gc.collect()
    assert collision.BOXES.available == boxes and collision.BOXES.created == made
