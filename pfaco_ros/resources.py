"""Installed data files (config and worlds), found through the ament index."""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

PACKAGE = 'pfaco_ros'


def share_directory() -> str:
    """Return the package's installed share directory.

    Raises
    ------
    FileNotFoundError
        If the package is not in the ament index (not built, or the install space
        not sourced).
    """
    try:
        return get_package_share_directory(PACKAGE)
    except (PackageNotFoundError, OSError, LookupError) as exc:
        raise FileNotFoundError(
            f'{PACKAGE} is not installed in the ament index: run `colcon build` and '
            '`source install/setup.bash` (or use `make demo`), or pass a file explicitly'
        ) from exc


def default_world_path() -> str:
    """Return the path of the embedded default world, ``paper_city.yaml``."""
    return os.path.join(share_directory(), 'config', 'worlds', 'paper_city.yaml')


def default_params_path() -> str:
    """Return the path of the node's default parameter file."""
    return os.path.join(share_directory(), 'config', 'planner.yaml')
