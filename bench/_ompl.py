"""OMPL as a peer: plans in the same world with the same clearance as the grid planners.

Each plan runs in a forked child (:func:`_machine.run_in_child`) so that OMPL's
process-wide random seed is set per run.
"""

from __future__ import annotations

import math
import time
from typing import Any, Dict, Optional

from _machine import run_in_child
import numpy as np


def ompl_available() -> Optional[str]:
    """Return None if the OMPL Python bindings import, else the reason they do not."""
    try:
        import ompl.base  # noqa: F401
        import ompl.geometric  # noqa: F401
        import ompl.util  # noqa: F401
    except ImportError as exc:
        return (f'OMPL rows skipped: the ompl Python bindings are not importable ({exc}); '
                'install them with `pip install -r bench/requirements.txt`')
    return None


OMPL_PLANNERS = ('BITstar', 'RRTstar')


def _ompl_solve_here(checker, lower, upper, start, goal, planner: str, time_limit: float,
                     seed: int, target: Optional[float], simplify: bool,
                     poll: bool) -> Dict[str, Any]:
    """Plan once with OMPL in this process (call it in a child: it seeds OMPL's RNG)."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    from pfaco_ros.core.polyline import path_length as polyline_length

    ou.setLogLevel(ou.LogLevel.LOG_ERROR)
    ou.RNG.setSeed(int(seed))
    ndim = len(start)

    class SweptSphereValidator(ob.MotionValidator):
        """Exact motion check: the robot's sphere swept along the segment (python-fcl)."""

        def checkMotion(self, a, b):  # noqa: N802 -- OMPL's name
            return checker.segment_free(np.array([a[i] for i in range(ndim)]),
                                        np.array([b[i] for i in range(ndim)]))

    space = ob.RealVectorStateSpace(ndim)
    bounds = ob.RealVectorBounds(ndim)
    for i in range(ndim):
        bounds.setLow(i, float(lower[i]))
        bounds.setHigh(i, float(upper[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(
        lambda s: checker.point_free(np.array([s[i] for i in range(ndim)])))
    si.setMotionValidator(SweptSphereValidator(si))
    si.setup()
    ss = og.SimpleSetup(si)
    s_state, g_state = si.allocState(), si.allocState()
    for i in range(ndim):
        s_state[i] = float(start[i])
        g_state[i] = float(goal[i])
    ss.setStartAndGoalStates(s_state, g_state)
    ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    algo = getattr(og, planner)(si)
    ss.setPlanner(algo)
    ss.setup()
    first = [float('nan')]
    reached = [float('nan')]
    t0 = time.perf_counter()
    if poll:
        # Poll the planner's best cost every planner iteration: the first time it is
        # finite (first solution) and the first time it reaches ``target``.
        def done() -> bool:
            now = time.perf_counter() - t0
            cost = algo.bestCost().value()
            if math.isfinite(cost) and math.isnan(first[0]):
                first[0] = now
            if target is not None and cost <= target:
                reached[0] = now
                return True
            return now >= time_limit

        status = ss.solve(ob.PlannerTerminationCondition(done))
    else:
        status = ss.solve(float(time_limit))
    solve_time = time.perf_counter() - t0
    out = {'planner': planner, 'seed': int(seed), 'time_limit': float(time_limit),
           'status': status.asString(), 'success': bool(ss.haveExactSolutionPath()),
           'solve_time': solve_time, 'first_solution_time': first[0],
           'time_to_target': reached[0], 'raw_length': float('nan'),
           'length': float('nan'), 'simplify_time': 0.0, 'path': None}
    if not out['success']:
        return out
    out['raw_length'] = float(ss.getSolutionPath().length())
    if simplify:
        t1 = time.perf_counter()
        ss.simplifySolution()
        out['simplify_time'] = time.perf_counter() - t1
    path = ss.getSolutionPath()
    pts = np.array([[st[i] for i in range(ndim)] for st in path.getStates()], dtype=float)
    out['path'] = pts
    out['length'] = polyline_length(pts)
    out['valid'] = bool(checker.path_free(pts))
    return out


def ompl_plan(planner_obj, start, goal, *, planner: str = 'BITstar', time_limit: float = 1.0,
              seed: int = 0, target: Optional[float] = None, simplify: bool = True,
              poll: bool = False, timeout: Optional[float] = None) -> Dict[str, Any]:
    """Plan with OMPL in the world of a :class:`pfaco_ros.core.planner.Planner`.

    Runs in a forked child so that each run has its own OMPL seed. The state space is
    the world's bounds; a state is valid when ``planner_obj.checker.point_free`` (the
    robot's sphere, radius = robot_radius, touches no obstacle box) and a motion when
    ``segment_free`` (the swept sphere, exact): the same world and clearance as the grid
    planners. The objective is path length; with ``simplify`` the solution goes through
    OMPL's ``simplifySolution()`` (shortcutting, as ours).

    Returns a dict: success, raw_length (before simplification), length (after),
    solve_time, simplify_time, first_solution_time and time_to_target (only with
    ``poll``: the planner's best cost is read every iteration and the solve stops at
    ``target``), path (N, d) and valid (fcl re-check of the final path).
    """
    w = planner_obj.world
    limit = timeout if timeout is not None else 60.0 + 3.0 * time_limit
    return run_in_child(_ompl_solve_here, planner_obj.checker, w.origin, w.upper,
                        np.asarray(start, float), np.asarray(goal, float), planner,
                        float(time_limit), int(seed), target, simplify, poll, timeout=limit)
