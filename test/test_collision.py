"""fcl collision checks: the robot's sphere swept along segments."""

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
    rng = np.random.default_rng(4)
    a = rng.uniform([0, 0, 0], [6, 6, 3], size=(400, 3))
    b = np.clip(a + rng.normal(0.0, 2.0, (400, 3)), 0.0, [6, 6, 3])
    alone = [three_boxes.segment_free(p, q) for p, q in zip(a, b)]
    results = {}

    def worker(i):
        results[i] = [three_boxes.segment_free(p, q) for p, q in zip(a, b)]

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(results[i] == alone for i in range(4))
