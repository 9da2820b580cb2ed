"""Planning CLI, usable without ROS running: ``pfaco_plan`` / ``python3 -m pfaco_ros.plan``.

Examples
--------
pfaco_plan                                   # PFACO on the embedded paper_city world
pfaco_plan --world my.yaml --planner astar --json
pfaco_plan --world test/data/nav2/depot.yaml --robot-radius 0.2 --start 2 2 --goal 28 13
pfaco_plan --world test/data/octomap/geb079.bt --resolution 0.16 --robot-radius 0.1 \
    --start -6.16 -0.72 1.84 --goal 27.6 -1.04 0.72 --planner astar
pfaco_plan --map den201d.map --start 11 23 --goal 8 23 --planner pfaco
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import List, Optional

import numpy as np

from .core.errors import PlanningError, WorldError
from .core.movingai import load_any
from .core.pages import small_pages
from .core.planner import Planner, PLANNERS
from .core.settings import PRESETS
from .core.warmup import warm_up
from .core.world import DEFAULT_MAX_CELLS, load_world_file


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``pfaco_plan``."""
    p = argparse.ArgumentParser(
        prog='pfaco_plan',
        description='Plan a path with A*, classic ACO or PFACO on a world file '
                    '(default: the embedded paper_city world) or a Moving AI map.')
    src = p.add_mutually_exclusive_group()
    src.add_argument('--world', metavar='FILE',
                     help='world file: YAML world, map_server map (.yaml + image) or OctoMap '
                          '(.bt, .ot); see docs/world_format.md')
    src.add_argument('--map', metavar='FILE', help='Moving AI .map or .3dmap (cell indices)')
    p.add_argument('--max-cells', type=int, default=DEFAULT_MAX_CELLS, metavar='N',
                   help=f'refuse a world of more than N cells (default {DEFAULT_MAX_CELLS})')
    p.add_argument('--robot-radius', type=float, metavar='R',
                   help='clearance [m] for map_server and OctoMap worlds, which carry none '
                        '(default 0; a YAML world file sets its own)')
    p.add_argument('--allow-unknown', action=argparse.BooleanOptionalAction,
                   help='plan through unknown map cells / OctoMap voxels (default: yes for '
                        'map_server maps, as the map topic; no for OctoMap files)')
    p.add_argument('--occupied-threshold', type=int, default=65, metavar='T',
                   help='map_server maps: a cell is an obstacle when its value is at least '
                        'T, 1..100 (default 65)')
    p.add_argument('--resolution', type=float, metavar='M',
                   help='OctoMap files: voxel edge [m], rounded down to the tree resolution '
                        'x 2^k (default the tree resolution)')
    p.add_argument('--start', type=float, nargs='+', metavar='X', help='start X Y [Z]')
    p.add_argument('--goal', type=float, nargs='+', metavar='X', help='goal X Y [Z]')
    p.add_argument('--planner', choices=PLANNERS, default='pfaco')
    p.add_argument('--preset', choices=sorted(PRESETS), default='default',
                   help='colony settings preset (default: the tuned PFACO defaults)')
    p.add_argument('--ants', type=int, help='ants per iteration')
    p.add_argument('--iterations', type=int, help='iterations')
    p.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    p.add_argument('--time-budget', type=float, help='stop the colony after this many seconds')
    p.add_argument('--smooth', action='store_true', help='shortcut the grid path (fcl-checked)')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--plot', metavar='FILE.png', help='write a figure of the plan')
    return p


def _output(args, payload: dict) -> None:
    if args.json:
        print(json.dumps(payload))
        return
    if not payload['success']:
        print(f"{payload['planner']}: FAILED {payload['error']}: {payload['message']}")
        return
    print(f"{payload['planner']}: length {payload['length']:.3f} "
          f"(grid {payload['grid_length']:.3f}, cells {payload['cell_length']:.3f}), "
          f"{len(payload['path'])} waypoints, {payload['iterations']} iterations, "
          f"convergence iteration {payload['convergence_iteration']}, "
          f"setup {payload['setup_s']:.3f} s, planning {payload['time_s']:.3f} s")


def _finite(x: float) -> Optional[float]:
    return x if math.isfinite(x) else None


def main(argv: Optional[List[str]] = None) -> int:
    """Run the CLI; return the exit code (0 planned, 1 no plan, 2 bad arguments)."""
    args = build_parser().parse_args(argv)
    small_pages()                      # fresh arrays of a large map fault in faster
    payload = {'planner': args.planner, 'success': False, 'error': None, 'message': '',
               'length': None, 'grid_length': None, 'cell_length': None, 'path': [],
               'iterations': 0, 'convergence': [], 'convergence_iteration': 0,
               'setup_s': 0.0, 'time_s': 0.0}
    try:
        settings = PRESETS[args.preset]
        changes = {k: v for k, v in (('ants', args.ants), ('iterations', args.iterations),
                                     ('time_budget', args.time_budget)) if v is not None}
        settings = settings.replace(**changes)
        # Load the compiled kernels (from the cache the build filled) before the clock
        # starts, as the node does at start-up: time_s is the plan, not the process start.
        warm_up((args.planner,), settings=settings, smooth=args.smooth)
        t0 = time.perf_counter()
        if args.map:
            world = load_any(args.map, max_cells=args.max_cells)
        else:
            if args.world:
                path = args.world
            else:
                from .resources import default_world_path
                path = default_world_path()
            unknown = {} if args.allow_unknown is None else {
                'allow_unknown': args.allow_unknown, 'allow_unknown_3d': args.allow_unknown}
            world = load_world_file(path, max_cells=args.max_cells,
                                    robot_radius=args.robot_radius or 0.0,
                                    occupied_threshold=args.occupied_threshold,
                                    resolution=args.resolution, **unknown)
            if args.robot_radius is not None and world.boxes is not None:
                raise WorldError(f'{path}: --robot-radius applies to map_server and OctoMap '
                                 'worlds; this YAML world file sets its own robot_radius')
        start = args.start if args.start is not None else world.start
        goal = args.goal if args.goal is not None else world.goal
        if start is None or goal is None:
            raise PlanningError('this world has no default start/goal: pass --start and --goal')
        planner = Planner(world)
        payload['setup_s'] = time.perf_counter() - t0
        result = planner.plan(start, goal, planner=args.planner, settings=settings,
                              seed=args.seed, smooth=args.smooth)
    except (PlanningError, FileNotFoundError) as exc:
        payload['error'] = getattr(exc, 'code', 'INVALID_INPUT')
        payload['message'] = str(exc)
        _output(args, payload)
        return 1
    payload.update(
        success=True, length=result.length, grid_length=result.grid_length,
        cell_length=result.cell_length, path=np.round(result.path, 6).tolist(),
        iterations=result.iterations, convergence=[_finite(x) for x in result.convergence],
        convergence_iteration=result.convergence_iteration(), time_s=result.planning_time,
        first_path_s=_finite(result.first_path_time), stopped_by=result.stopped_by)
    if args.plot:
        from .plotting import plot_plan
        plot_plan(world, result, args.plot)
    _output(args, payload)
    return 0


if __name__ == '__main__':
    sys.exit(main())
