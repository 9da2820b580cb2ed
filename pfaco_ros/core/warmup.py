"""Compile (or load from numba's cache) every kernel before the first real plan.

One tiny plan per planner on a 5 x 5 x 5 voxel world: the kernels' argument
types do not depend on the world's size or dimension, so this compiles exactly
what the first real plan would (a voxel world, so the smoother's grid test
too). The node calls it at start-up, the benchmarks before anything is timed,
and ``make build`` at install time, so that numba's cache of the installed
package is filled (see docs/performance.md).
"""

from __future__ import annotations

import time
from typing import Callable, Optional, Sequence

import numpy as np

from .planner import Planner, PLANNERS
from .settings import Settings
from .world import World


def warm_up(planners: Sequence[str] = PLANNERS, *, settings: Optional[Settings] = None,
            smooth: bool = True, cancel: Optional[Callable[[], bool]] = None) -> float:
    """Plan once with each of ``planners`` on a tiny world; return the wall time [s].

    ``settings`` (default ``Settings()``) is used with 2 ants x 2 iterations. A colony
    planner also replans once warm from a start off its path, as the flight loop does
    after a block, so that the plan repair's A* is ready too: the first repair of a
    node's life loaded it from numba's cache otherwise (37 ms on depot, measured while
    the machine was shared), inside the blocked -> new plan time.
    """
    t0 = time.perf_counter()
    tiny = (settings or Settings()).replace(ants=2, iterations=2, time_budget=0.0)
    # A voxel world (one obstacle voxel), so the smoother's grid test is compiled too.
    raw = np.zeros((5, 5, 5), dtype=bool)
    raw[2, 2, 2] = True
    world = World.from_voxels(raw, origin=[0.0, 0.0, 0.0], resolution=1.0)
    planner = Planner(world)
    for name in planners:
        result = planner.plan([0.5, 0.5, 0.5], [4.5, 4.5, 4.5], planner=name, settings=tiny,
                              seed=0, smooth=smooth, cancel=cancel)
        if name != 'astar' and result.warm is not None and tiny.warm_start:
            planner.plan([0.5, 4.5, 0.5], [4.5, 4.5, 4.5], planner=name, settings=tiny,
                         seed=0, smooth=smooth, cancel=cancel, warm=result.warm,
                         improved=lambda path, repaired: None)
    return time.perf_counter() - t0


def main() -> int:
    """Warm every kernel up (run by the build to fill numba's cache); print the time."""
    print(f'pfaco_ros: kernels compiled or loaded in {warm_up():.2f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
