"""fcl collision checks: the robot's sphere swept along segments."""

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
