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
