"""Shared fixtures: the paper world, tiny worlds, the shared benchmark data."""

import os


from pfaco_ros.core.world import load_world_file
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
PAPER_CITY = os.path.join(REPO, 'config', 'worlds', 'paper_city.yaml')


def shared_dir():
    """Return the shared/ folder beside the repo (the CI layout), or None."""
    for cand in (os.path.join(REPO, '..', 'shared'), os.environ.get('PFACO_SHARED', '')):
        if cand and os.path.isdir(os.path.join(cand, 'benchmarks')):
            return os.path.abspath(cand)
    return None


@pytest.fixture(scope='session')
def paper_city():
    """Load the embedded default world."""
    return load_world_file(PAPER_CITY)


@pytest.fixture(scope='session')
def benchmarks():
    """Path of shared/benchmarks/movingai."""
    root = shared_dir()
    if root is None:
        pytest.fail('shared/benchmarks not found beside the repo (set PFACO_SHARED)')
    return os.path.join(root, 'benchmarks', 'movingai')
