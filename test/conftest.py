"""Shared fixtures: the paper world and the Moving AI benchmark data."""

import os

from pfaco_ros.core.world import load_world_file
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
PAPER_CITY = os.path.join(REPO, 'config', 'worlds', 'paper_city.yaml')


@pytest.fixture(scope='session')
def paper_city():
    """Load the embedded default world."""
    return load_world_file(PAPER_CITY)


@pytest.fixture(scope='session')
def benchmarks():
    """Return the path of the Moving AI maps shipped with the tests (test/data/movingai)."""
    return os.path.join(HERE, 'data', 'movingai')


@pytest.fixture
def harness():
    """Return a factory of running planner harnesses, closed when the test ends.

    ``harness(overrides=None, args=None)`` opens one with :func:`open_harness` (its own
    rclpy context, loopback DDS on this process's domain).
    """
    from planner_harness import close_harness, open_harness
    made = []

    def factory(overrides=None, args=None):
        h = open_harness(overrides, args)
        made.append(h)
        return h

    yield factory
    for h in made:
        close_harness(h)
