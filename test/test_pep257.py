"""Docstring style: ament_pep257 with the numpy convention (numpydoc in the core)."""

import os

from ament_pep257.main import main
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATHS = [os.path.join(REPO, p) for p in ('pfaco_ros', 'test', 'bench', 'setup.py')]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    # A missing docstring (D1xx) is not an error; a present one must be well formed.
    options = ['--convention', 'numpy', '--add-ignore', 'D100', 'D101', 'D102', 'D103',
               'D104', 'D105', 'D106', 'D107', '--']
    rc = main(argv=options + [p for p in PATHS if os.path.exists(p)])
    assert rc == 0, 'Found code style errors / warnings'
