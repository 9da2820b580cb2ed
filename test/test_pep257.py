"""Docstring style: ament_pep257."""

from ament_pep257.main import main
import pytest


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    # numpydoc in the core (STYLE.md); a missing docstring is not an error.
    rc = main(argv=['--convention', 'numpy', '--add-ignore', 'D100', 'D101', 'D102', 'D103',
                    'D104', 'D105', 'D106', 'D107', '--', '.', 'test'])
    assert rc == 0, 'Found code style errors / warnings'
