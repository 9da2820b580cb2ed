"""Results of a planning run."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List, Optional

import numpy as np


@dataclass(frozen=True)
class IterationStats:
    """Progress after one colony iteration.

    Lengths are [m]; ``inf`` where no ant has arrived yet.
    """

    iteration: int
    """1-based iteration number."""
    best_length: float
    """Best length found so far [m]."""
    iteration_best: float
    """Best length of this iteration [m]."""
    mean_length: float
    """Mean length of this iteration's arrived ants [m]."""
    worst_length: float
    """Worst length of this iteration's arrived ants [m]."""
    arrived: int
    """Ants of this iteration that reached the goal."""
    rho: float
    """Evaporation rate used in this iteration's global update [-]."""
    elapsed: float
    """Wall time since the colony started [s]."""


@dataclass(frozen=True)
class PlanResult:
    """A planned path and how it was found.

    Attributes
    ----------
    path : ndarray, shape (N, ndim)
        Waypoints [m] from the exact start to the exact goal (smoothed if asked).
    length : float
        Length of ``path`` [m].
    grid_path : ndarray, shape (K, ndim)
        The path through cell centres before smoothing, with the exact endpoints [m].
    grid_length : float
        Length of ``grid_path`` [m].
    cell_length : float
        Length of the path through cell centres alone, as A* and the Moving AI
        optima measure it [m].
    history : list of IterationStats
        One entry per completed iteration (empty for A*).
    """

    planner: str
    path: np.ndarray
    length: float
    grid_path: np.ndarray
    grid_length: float
    cell_length: float = 0.0
    history: List[IterationStats] = field(default_factory=list)
    setup_time: float = 0.0
    planning_time: float = 0.0
    stopped_by: Optional[str] = None
    """None if the run completed its iterations, else 'timeout' or 'cancel'."""
    first_path_time: float = float('nan')
    """Wall time until the first complete path [s]."""
    ant_steps: int = 0
    """Ant moves (advances and backtracks) over the run."""
    warm: Optional[Any] = None
    """The colony's :class:`~pfaco_ros.core.colony.WarmStart` at the end (None for A*)."""

    @property
    def iterations(self) -> int:
        """Completed iterations."""
        return len(self.history)

    @property
    def convergence(self) -> List[float]:
        """Best length after each iteration [m]."""
        return [h.best_length for h in self.history]

    def convergence_iteration(self, tolerance: float = 0.01) -> int:
        """First iteration whose best length is within ``tolerance`` of the final best."""
        final = self.history[-1].best_length if self.history else float('nan')
        for h in self.history:
            if h.best_length <= final * (1.0 + tolerance):
                return h.iteration
        return 0
