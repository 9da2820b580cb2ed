"""Domain errors of the planner core.

Every failure the core can report is one of these exceptions. Each carries a
``code`` that matches Nav2's error names, so the ROS layer can map it to a
response and a diagnostic without parsing messages.
"""

from __future__ import annotations


class PlanningError(Exception):
    """Base class of every error the core raises on purpose."""

    code = 'UNKNOWN'


class WorldError(PlanningError, ValueError):
    """A world description (file, message or array) is malformed."""

    code = 'INVALID_WORLD'


class WorldTooLargeError(WorldError):
    """A world would need more cells than the configured limit."""

    code = 'WORLD_TOO_LARGE'


class SettingsError(PlanningError, ValueError):
    """A planner setting is out of range or inconsistent with another."""

    code = 'INVALID_SETTINGS'


class StartOutsideMapError(PlanningError):
    """The start position lies outside the world bounds."""

    code = 'START_OUTSIDE_MAP'


class GoalOutsideMapError(PlanningError):
    """The goal position lies outside the world bounds."""

    code = 'GOAL_OUTSIDE_MAP'


class StartOccupiedError(PlanningError):
    """The start position is inside an (inflated) obstacle."""

    code = 'START_OCCUPIED'


class GoalOccupiedError(PlanningError):
    """The goal position is inside an (inflated) obstacle."""

    code = 'GOAL_OCCUPIED'


class NoPathError(PlanningError):
    """No collision-free path connects start and goal."""

    code = 'NO_VALID_PATH'


class PlanningTimeoutError(PlanningError):
    """The time budget ran out before any path was found."""

    code = 'TIMEOUT'


class PlanningCancelledError(PlanningError):
    """The run was cancelled before any path was found."""

    code = 'CANCELLED'


class InvalidPoseError(PlanningError, ValueError):
    """A start or goal is not a finite point of the world's dimension."""

    code = 'INVALID_POSE'


class NoMapError(PlanningError):
    """There is no world to plan in yet (or it could not be prepared)."""

    code = 'NO_MAP'
