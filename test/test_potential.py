"""Artificial potential field, eqs. (5)-(6), and the heuristic, eqs. (7)-(9)."""

import numpy as np
from numpy.testing import assert_allclose

from pfaco_ros.core.heuristic import (field_weight, pfaco_heuristic, transition_probabilities,
                                      transition_weights)
from pfaco_ros.core.potential import (attractive_potential, compute_field,
                                      repulsive_force_magnitude, repulsive_potential)
from pfaco_ros.core.world import World


def test_attractive_potential_eq5():
    # U_att = 1/2 * xi * rho_g^2: distance 5 (3-4-5), xi = 2 -> 25.
    assert_allclose(attractive_potential([3.0, 4.0], [0.0, 0.0], 2.0), 25.0)


def test_repulsive_potential_eq6():
    # U_rep = 1/2 * eta * (1/rho - 1/rho0)^2 inside rho0: eta=2, rho=0.5, rho0=1 -> 1.
    assert_allclose(repulsive_potential([0.5, 1.0, 2.0], 2.0, 1.0), [1.0, 0.0, 0.0])
    # |F| = eta (1/rho - 1/rho0) / rho^2 = 2 * 1 / 0.25 = 8.
    assert_allclose(repulsive_force_magnitude([0.5, 2.0], 2.0, 1.0), [8.0, 0.0])


def test_field_points_to_goal_in_free_space_and_away_from_walls():
    w = World.from_boxes(bounds_min=[0, 0], bounds_max=[10, 10], resolution=1.0,
                         boxes=[([0, 0], [10, 1])])
    goal = np.array([9.5, 5.5])
    f = compute_field(w, goal, xi_att=1.0, eta_rep=0.0, repulsion_range=1.0)
    d = f.direction[1, 5]                                  # centre (1.5, 5.5): goal is +x
    assert_allclose(d, [1.0, 0.0], atol=1e-6)
    strong = compute_field(w, goal, xi_att=0.01, eta_rep=10.0, repulsion_range=3.0)
    near_wall = strong.direction[5, 2]                     # centre (5.5, 2.5), wall below
    assert near_wall[1] > 0.9                              # pushed away from the wall (+y)
    assert_allclose(strong.clearance[5, 2], 2.0)           # to the occupied row's centres


def test_pfaco_heuristic_eq9_by_hand():
    d = np.array([1.0, 1.0])
    L = np.array([3.0, 5.0])
    cos = np.array([1.0, 0.0])
    # sum = 4 + 6 = 10; [1 - 4/10] * 100 e = 60 e; [1 - 6/10] * 100 * 1 = 40.
    assert_allclose(pfaco_heuristic(d, L, cos, 100.0), [60 * np.e, 40.0])
    assert_allclose(field_weight([0.0, 1.0], 100.0, contrast=0.5), [100.0, 100 * np.e ** 0.5])
    w = transition_weights([4.0, 1.0], [9.0, 1.0], 0.5, 0.5)
    assert_allclose(w, [6.0, 1.0])
    assert_allclose(transition_probabilities(w), [6 / 7, 1 / 7])
