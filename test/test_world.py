"""World files, the discretisation rule and conversions."""

import numpy as np
from numpy.testing import assert_allclose

from pfaco_ros.core.errors import (GoalOutsideMapError, InvalidPoseError, StartOutsideMapError,
                                   WorldError, WorldTooLargeError)
from pfaco_ros.core.world import load_world_file, World, world_from_dict
import pytest


def test_paper_city_grid(paper_city):
    w = paper_city
    assert w.shape == (24, 52, 12)            # ceil(12/0.5), ceil(26/0.5), ceil(6/0.5)
    assert w.frame_id == 'map'
    assert w.robot_radius == 0.3
    assert_allclose(w.start, [1, -4, 1])
    assert_allclose(w.goal, [5, 17, 3])
    assert len(w.boxes) == 5


def test_cell_centres_and_snapping(paper_city):
    w = paper_city
    assert_allclose(w.point_of((0, 0, 0)), [-1.75, -5.75, 0.25])
    assert w.cell_of([-2.0, -6.0, 0.0]) == (0, 0, 0)
    assert w.cell_of([1.0, -4.0, 1.0]) == (6, 4, 2)        # on a face: the upper cell
    assert w.cell_of([10.0, 20.0, 6.0]) == (23, 51, 11)    # the upper bound: last cell
    with pytest.raises(WorldError):
        w.cell_of([10.01, 0, 0])


def test_inflation_rule_closed_intervals():
    # One box [2, 3] on x, radius 0.25, resolution 0.5: grown box [1.75, 3.25];
    # centres 0.25, 0.75, ..., 1.75 (inside, closed), 2.25, 2.75, 3.25 (inside), 3.75.
    w = World.from_boxes(bounds_min=[0, 0], bounds_max=[5, 1], resolution=0.5,
                         boxes=[([2.0, 0.0], [3.0, 1.0])], robot_radius=0.25)
    occ_x = w.occupied[:, 0]
    centres = 0.25 + 0.5 * np.arange(10)
    expect = (centres >= 1.75) & (centres <= 3.25)
    assert occ_x.tolist() == expect.tolist()
    assert occ_x.sum() == 4


def test_partial_last_cell():
    w = World.from_boxes(bounds_min=[0, 0], bounds_max=[1.2, 1.0], resolution=0.5)
    assert w.shape == (3, 2)


def test_voxel_inflation_matches_box_rule():
    raw = np.zeros((9, 9), bool)
    raw[4, 4] = True
    boxes = World.from_boxes(bounds_min=[0, 0], bounds_max=[9, 9], resolution=1.0,
                             boxes=[([4, 4], [5, 5])], robot_radius=0.6)
    vox = World.from_voxels(raw, origin=[0, 0], resolution=1.0, robot_radius=0.6)
    assert vox.occupied.tolist() == boxes.occupied.tolist()
    assert vox.occupied.sum() == 9


def test_endpoint_errors(paper_city):
    with pytest.raises(StartOutsideMapError):
        paper_city.endpoint_cell([100, 0, 0], is_goal=False)
    with pytest.raises(GoalOutsideMapError):
        paper_city.endpoint_cell([0, 0, -1], is_goal=True)
    with pytest.raises(InvalidPoseError):
        paper_city.endpoint_cell([np.nan, 0, 0], is_goal=True)
    with pytest.raises(InvalidPoseError):
        paper_city.endpoint_cell([1, 2], is_goal=True)


GOOD = {'resolution': 0.5, 'bounds': {'min': [0, 0, 0], 'max': [4, 4, 2]},
        'robot_radius': 0.1, 'boxes': [{'min': [1, 1, 0], 'max': [2, 2, 2]}]}


@pytest.mark.parametrize('change, needle', [
    ({'resolution': None}, "missing key 'resolution'"),
    ({'resolution': -1}, 'positive'),
    ({'resolution': 'fine'}, 'must be a number'),
    ({'bounds': {'min': [0, 0, 0]}}, "'min' and 'max'"),
    ({'bounds': {'min': [0, 0], 'max': [4, 4, 2]}}, 'coordinates'),
    ({'bounds': {'min': [0, 0, 0], 'max': [0, 4, 2]}}, 'must exceed'),
    ({'boxes': [{'min': [2, 2, 2], 'max': [1, 1, 1]}]}, 'greater than max'),
    ({'boxes': [{'min': [1, 1], 'max': [2, 2]}]}, 'coordinates per corner'),
    ({'boxes': [{'low': [1, 1, 1]}]}, "keys 'min' and 'max'"),
    ({'boxes': 'none'}, 'must be a list'),
    ({'robot_radius': -0.1}, 'must not be negative'),
    ({'frame_id': 7}, 'frame_id'),
    ({'start': [1, 2]}, 'coordinates'),
])
def test_malformed_world_dicts(change, needle):
    doc = dict(GOOD)
    for key, value in change.items():
        if value is None:
            doc.pop(key)
        else:
            doc[key] = value
    with pytest.raises(WorldError, match=needle):
        world_from_dict(doc)


def test_malformed_world_files(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('resolution: [unclosed\n')
    with pytest.raises(WorldError, match='bad.yaml: not valid YAML'):
        load_world_file(str(bad))
    scalar = tmp_path / 'scalar.yaml'
    scalar.write_text('42\n')
    with pytest.raises(WorldError, match='mapping'):
        load_world_file(str(scalar))
    with pytest.raises(WorldError, match='cannot read'):
        load_world_file(str(tmp_path / 'missing.yaml'))


def test_max_cells_refused_before_allocating():
    with pytest.raises(WorldTooLargeError, match='limit'):
        World.from_boxes(bounds_min=[0, 0, 0], bounds_max=[1e4, 1e4, 1e4], resolution=0.01)


def test_obstacle_boxes_of_voxels():
    raw = np.zeros((5, 3), bool)
    raw[1:4, 1] = True
    raw[0, 0] = True
    w = World.from_voxels(raw, origin=[0, 0], resolution=1.0)
    boxes = w.obstacle_boxes()
    assert len(boxes) == 2
    assert sorted(map(tuple, boxes.reshape(-1, 4).tolist())) == [
        (0.0, 0.0, 1.0, 1.0), (1.0, 1.0, 4.0, 2.0)]
