#!/usr/bin/env python3
"""Performance and scale benchmarks of the planner (issue 6).

Sections (``--sections``, default all):

* ``paper``: PFACO at the paper budget (50 ants x 50 iterations) on paper_city: median
  colony wall time over ``--runs`` runs, time to the first complete path, ant-steps per
  second of planning time; ACO and A* on the same grid beside it.
* ``ompl``: time-to-equal-quality: the wall time A* (+ smoothing), OMPL BIT* and RRT* need
  to reach a path as short as PFACO's smoothed path, as a ratio to PFACO's time.
  OMPL is run at increasing time limits (``--ladder``), each run then simplified; its
  time is solve + simplification of the first limit that reaches the target. The raw
  (unsimplified) time is also measured by polling the planner's best cost.
* ``scaling``: random-box 3D worlds of ``--sizes`` cells (a tile of random boxes
  repeated, so the neighbourhood of the fixed start-goal pair is the same at every size):
  world build and preparation time (``Planner(world)``), peak memory (one forked process
  per size), colony time per iteration at a fixed path length; colony time against ants
  and iterations on paper_city. Prints the fitted log-log exponents.
* ``complex``: Moving AI 3D ``Complex`` (7.7 M free voxels): preparation time, peak memory
  and colony time for ``--complex-scenarios`` scenarios (spread over the buckets).
* ``threads``: PFACO at the paper budget with smoothing on paper_city (seed ``--seed0``),
  ``--thread-plans`` plans shared by 1, 2, ... (``--threads``) Python threads on one
  ``Planner``, as the node's planner threads share one: plans per second, wall per plan,
  CPU per plan (what a second thread adds shows how much of a plan holds the GIL).
* ``node``: message conversions of the ROS layer (``pfaco_ros.conversions``, imported
  lazily): a 1000 x 1000 OccupancyGrid and a 10^6-point PointCloud2 into a World, a
  1000-pose nav_msgs/Path built and published.

Usage (from the repository root)::

    python3 bench/perf.py                                   # everything (takes minutes)
    python3 bench/perf.py --quick                           # smoke run of every section
    python3 bench/perf.py --sections paper,ompl --runs 5 --ompl-seeds 5
    python3 bench/perf.py --sections scaling --sizes 1e4 1e5 1e6 1e7
    python3 bench/perf.py --sections threads --threads 1 2 --out-md ''

Writes ``--out-md`` (default docs/performance_tables.md) with the machine described.
Colony runs are seeded (``--seed0`` + k); timings depend on the machine's load, so the
tables quote medians.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import sys
import threading
import time
from typing import Dict, List

import _machine as mc
import _ompl as om
import _planning as pl
import _tables as tb
import numpy as np

from pfaco_ros.core.errors import PlanningError
from pfaco_ros.core.movingai import load_any, load_scenarios
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.settings import PAPER_ACO, Settings
from pfaco_ros.core.world import load_world_file, World

SECTIONS = ('paper', 'ompl', 'scaling', 'complex', 'threads', 'node')
MIB = 2.0 ** 20


def parse_args(argv=None) -> argparse.Namespace:
    p = tb.bench_parser(__doc__, argparse.RawDescriptionHelpFormatter)
    p.add_argument('--sections', default=','.join(SECTIONS),
                   help='comma list of %s (default: all)' % ', '.join(SECTIONS))
    p.add_argument('--world', default=str(pl.PAPER_WORLD), help='paper world file')
    p.add_argument('--runs', type=int, default=5, help='PFACO runs at the paper budget')
    p.add_argument('--ants', type=int, default=50, help='paper budget: ants (default 50)')
    p.add_argument('--iterations', type=int, default=50, help='paper budget: iterations')
    p.add_argument('--seed0', type=int, default=0, help='first seed')
    p.add_argument('--ompl-seeds', type=int, default=5, help='OMPL runs per planner')
    p.add_argument('--ompl-planners', default=','.join(om.OMPL_PLANNERS))
    p.add_argument('--ladder', type=float, nargs='+',
                   default=[0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0],
                   help='OMPL time limits tried in turn [s]')
    p.add_argument('--ompl-max-time', type=float, default=10.0,
                   help='give up on equal quality after this OMPL time limit [s]')
    p.add_argument('--quality-tol', type=float, default=0.0,
                   help='equal quality = length <= (1 + tol) x PFACO smoothed (default 0)')
    p.add_argument('--sizes', type=float, nargs='+', default=[1e4, 1e5, 1e6, 1e7],
                   help='world sizes [cells] for the scaling section')
    p.add_argument('--tile', type=int, default=16, help='edge of the random-box tile [cells]')
    p.add_argument('--density', type=float, default=0.15, help='box volume fraction of a tile')
    p.add_argument('--scale-ants', type=int, default=50, help='ants in the world-size scan')
    p.add_argument('--scale-iterations', type=int, default=20,
                   help='iterations in the world-size scan')
    p.add_argument('--ants-list', type=int, nargs='+', default=[10, 25, 50, 100, 200])
    p.add_argument('--iterations-list', type=int, nargs='+', default=[10, 25, 50, 100, 200])
    p.add_argument('--repeats', type=int, default=3, help='repeats per point of the ant and '
                   'iteration scans (median)')
    p.add_argument('--complex-map', default=str(pl.MOVINGAI_DIR / '3d' / 'Complex.3dmap'))
    p.add_argument('--complex-scenarios', type=int, default=5)
    p.add_argument('--complex-time-budget', type=float, default=None,
                   help='colony time budget per Complex scenario [s] (default: none)')
    p.add_argument('--node-repeats', type=int, default=5, help='repeats per conversion')
    p.add_argument('--threads', type=int, nargs='+', default=[1, 2],
                   help='threads sharing one Planner, one row each (section threads)')
    p.add_argument('--thread-plans', type=int, default=24,
                   help='plans per row of the threads section, split among its threads')
    tb.add_output_arguments(p, out_md='docs/performance_tables.md',
                            quick='smoke run of every section')
    args = tb.output_targets(p.parse_args(argv))
    args.sections = [s for s in args.sections.split(',') if s]
    for s in args.sections:
        if s not in SECTIONS:
            p.error(f'unknown section {s!r}; choose from {", ".join(SECTIONS)}')
    if tb.quick_caps(args, runs=2, iterations=10, ompl_seeds=1, ompl_max_time=0.5,
                     complex_scenarios=1):
        args.sizes = [s for s in args.sizes if s <= 1e5] or [1e4]
        args.scale_ants, args.scale_iterations = 10, 5
        args.ants_list, args.iterations_list = [10, 20], [5, 10]
        args.repeats = 1
        args.complex_time_budget = args.complex_time_budget or 1.0
        args.node_repeats = 1
        args.thread_plans = 4
    return args


def paper_settings(args) -> Settings:
    return Settings().replace(ants=args.ants, iterations=args.iterations)


# -------------------------------------------------------------------- paper
def section_paper(P: Planner, args, shared: dict) -> List[tb.Table]:
    """PFACO at the paper budget: colony time, first path, ant-steps/s; ACO and A* beside."""
    w = P.world
    start, goal = w.start, w.goal
    rec: Dict[str, list] = {k: [] for k in ('colony', 'first', 'plan', 'steps', 'rate',
                                            'setup', 'smooth_total', 'smooth_len', 'cell')}
    aco = {'colony': [], 'first': [], 'rate': []}
    bar = tb.progress(total=2 * args.runs, desc='paper budget')
    for k in range(args.runs):
        seed = args.seed0 + k
        r = P.plan(start, goal, planner='pfaco', settings=paper_settings(args), seed=seed)
        rec['colony'].append(pl.colony_time(r))
        rec['first'].append(r.first_path_time)
        rec['plan'].append(r.planning_time)
        rec['steps'].append(r.ant_steps)
        rec['rate'].append(r.ant_steps / r.planning_time)
        rec['setup'].append(r.planning_time - pl.colony_time(r))
        rec['cell'].append(r.cell_length)
        rs = P.plan(start, goal, planner='pfaco', settings=paper_settings(args), seed=seed,
                    smooth=True)
        rec['smooth_total'].append(rs.planning_time)
        rec['smooth_len'].append(rs.length)
        bar.update()
        ra = P.plan(start, goal, planner='aco',
                    settings=PAPER_ACO.replace(ants=args.ants, iterations=args.iterations),
                    seed=seed)
        aco['colony'].append(pl.colony_time(ra))
        aco['first'].append(ra.first_path_time)
        aco['rate'].append(ra.ant_steps / ra.planning_time)
        bar.update()
    bar.close()
    astar = [P.plan(start, goal, planner='astar') for _ in range(max(args.runs, 3))]
    shared['pfaco'] = rec
    t = tb.Table(['measure', 'median', 'min', 'max', 'target (issue 6)', 'verdict'],
                 title=f'PFACO at the paper budget on {w.name} ({args.ants} ants x '
                       f'{args.iterations} iterations, {args.runs} runs)')

    def row(name, values, scale=1.0, digits=3, target=None):
        a = tb.finite(values) * scale
        med = float(np.median(a)) if a.size else float('nan')
        verdict = '—' if target is None else ('PASS' if med <= target * scale else 'FAIL')
        t.add(name, tb.fmt(med, digits), tb.fmt(float(a.min()) if a.size else None, digits),
              tb.fmt(float(a.max()) if a.size else None, digits),
              '—' if target is None else f'≤ {target * scale:g}', verdict)

    row('colony wall time [s] (paper: 11.45 s)', rec['colony'], target=0.3)
    row('time to first complete path [ms]', rec['first'], 1e3, 1, target=0.020)
    row('planning time incl. field, no smoothing [s]', rec['plan'])
    row('field + setup (planning - colony) [ms]', rec['setup'], 1e3, 1)
    row('ant steps per run', rec['steps'], digits=0)
    row('ant steps per second of planning time [M/s]', rec['rate'], 1e-6, 2)
    row('planning time with smoothing [s]', rec['smooth_total'])
    row('cell-path length [m]', rec['cell'], digits=4)
    row('smoothed length [m]', rec['smooth_len'], digits=4)
    row('ACO (PAPER_ACO) colony wall time [s]', aco['colony'])
    row('ACO ant steps per second [M/s]', aco['rate'], 1e-6, 2)
    row('A* planning time on the same grid [ms]', [a.planning_time for a in astar], 1e3, 2)
    t.note("First complete path: wall time from the colony's start to the end of the first "
           'iteration in which an ant arrived (the core records it per iteration).')
    return [t]


# --------------------------------------------------------------------- ompl
def section_ompl(P: Planner, args, shared: dict) -> List[tb.Table]:
    """Time-to-equal-quality against PFACO's smoothed path."""
    if 'pfaco' not in shared:
        section_paper(P, args, shared)
    rec = shared['pfaco']
    target = tb.median(rec['smooth_len']) * (1.0 + args.quality_tol)
    t_pf = tb.median(rec['smooth_total'])
    w = P.world
    t = tb.Table(['method', 'runs reaching ≤ target', 'median time to equal quality [s]',
                  'ratio to PFACO', 'median first solution [s]', 'notes'],
                 title=f'Time to equal quality on {w.name}: a path ≤ {target:.4f} m '
                       "(PFACO's median smoothed length)")
    t.add('PFACO + smoothing', f'{len(rec["smooth_len"])}/{len(rec["smooth_len"])}',
          tb.fmt(t_pf, 3), '1.00', tb.fmt(tb.median(rec['first']), 4),
          f'{args.ants} ants x {args.iterations} iterations, planning time incl. smoothing')
    a = [P.plan(w.start, w.goal, planner='astar', smooth=True, seed=args.seed0)
         for _ in range(3)]
    a_time, a_len = tb.median([x.planning_time for x in a]), a[0].length
    reached = a_len <= target
    t.add('A* + smoothing', f'{int(reached)}/1', tb.fmt(a_time if reached else None, 3),
          tb.fmt(a_time / t_pf if reached else None, 2), tb.fmt(a_time, 4),
          f'smoothed length {a_len:.4f} m' + ('' if reached else ': never reaches the target'))
    note = om.ompl_available()
    if note:
        print(note)
        t.note(note)
        return [t]
    ladder = sorted(x for x in args.ladder if x <= args.ompl_max_time + 1e-12)
    planners = [x for x in args.ompl_planners.split(',') if x]
    bar = tb.progress(total=len(planners) * args.ompl_seeds * (len(ladder) + 1), desc='OMPL')
    for planner in planners:
        simp, raw, first = [], [], []
        for k in range(args.ompl_seeds):
            seed = args.seed0 + k + 1
            bar.set_postfix_str(f'{planner} seed {seed} raw')
            r = om.ompl_plan(P, w.start, w.goal, planner=planner, seed=seed,
                             time_limit=args.ompl_max_time, target=target, simplify=False,
                             poll=True)
            raw.append(r['time_to_target'])
            first.append(r['first_solution_time'])
            bar.update()
            found = float('nan')
            for limit in ladder:
                bar.set_postfix_str(f'{planner} seed {seed} {limit:g} s')
                r = om.ompl_plan(P, w.start, w.goal, planner=planner, seed=seed,
                                 time_limit=limit)
                bar.update()
                if r['success'] and r['length'] <= target:
                    found = r['solve_time'] + r['simplify_time']
                    bar.update(len(ladder) - ladder.index(limit) - 1)
                    break
            simp.append(found)
        n_s, n_r = len(tb.finite(simp)), len(tb.finite(raw))
        m_s, m_r = tb.median(simp), tb.median(raw)
        t.add(f'OMPL {planner} + simplify', f'{n_s}/{args.ompl_seeds}', tb.fmt(m_s, 3),
              tb.fmt(m_s / t_pf, 2), tb.fmt(tb.median(first), 4),
              f'first of the limits {", ".join(f"{x:g}" for x in ladder)} s whose simplified '
              'path reaches the target; time = solve + simplify')
        t.add(f'OMPL {planner} raw', f'{n_r}/{args.ompl_seeds}', tb.fmt(m_r, 3),
              tb.fmt(m_r / t_pf, 2), tb.fmt(tb.median(first), 4),
              f'best cost polled every planner iteration, up to {args.ompl_max_time:g} s')
    bar.close()
    t.note('Medians over the runs that reached the target. OMPL checks states and motions '
           'through Python callbacks into the same python-fcl checker (robot sphere, '
           f'radius {w.robot_radius} m, exact swept sphere for motions); each run is a forked '
           'process with its own seed. Ratio > 1: slower than PFACO.')
    return [t]


# ------------------------------------------------------------------ scaling
def tiled_box_world(cells: float, *, tile: int, density: float, seed: int):
    """Build a 3D world of about ``cells`` unit cells: one random-box tile repeated.

    Returns (world, start, goal): start and goal are fixed cells of the tile that holds
    the centre, so the path length and its neighbourhood are the same at every size.
    """
    n = max(tile, int(round(cells ** (1.0 / 3.0))))
    rng = np.random.default_rng(seed)
    s_loc = np.array([2, 2, 2])
    g_loc = np.array([tile - 3, tile - 3, max(2, tile // 2 - 2)])
    occ = np.zeros((tile,) * 3, dtype=bool)
    base = []
    attempts = 0
    while occ.mean() < density and attempts < 10000:
        attempts += 1
        ext = rng.integers(2, 6, size=3)
        lo = rng.integers(0, tile - ext + 1, size=3)
        hi = lo + ext
        if any(np.all((p >= lo - 1) & (p <= hi)) for p in (s_loc, g_loc)):
            continue
        base.append((lo, hi))
        occ[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
    base = np.array(base, dtype=float).reshape(-1, 2, 3)
    k = int(math.ceil(n / tile))
    offs = tile * np.stack(np.meshgrid(*(np.arange(k),) * 3, indexing='ij'), -1).reshape(-1, 3)
    boxes = (base[None, :, :, :] + offs[:, None, None, :]).reshape(-1, 2, 3)
    boxes = boxes[np.all(boxes[:, 0] < n, axis=1)]
    boxes[:, 1] = np.minimum(boxes[:, 1], n)
    world = World.from_boxes(bounds_min=[0.0] * 3, bounds_max=[float(n)] * 3, resolution=1.0,
                             boxes=boxes, name=f'random boxes {n}^3')
    t0 = (n // 2 // tile) * tile
    start = t0 + s_loc + 0.5
    goal = t0 + g_loc + 0.5
    if np.any(goal >= n):
        start, goal = s_loc + 0.5, g_loc + 0.5
    return world, start, goal


def _scaling_child(cells: float, args) -> dict:
    """One world size, measured in a fresh (forked) process."""
    with mc.PeakMemory() as mem:
        t0 = time.perf_counter()
        world, start, goal = tiled_box_world(cells, tile=args.tile, density=args.density,
                                             seed=args.seed0)
        build = time.perf_counter() - t0
        build_peak = mem.sample()
        t0 = time.perf_counter()
        P = Planner(world)
        prep = time.perf_counter() - t0
        prep_peak = mem.sample()
        s = Settings().replace(ants=args.scale_ants, iterations=args.scale_iterations)
        r = P.plan(start, goal, planner='pfaco', settings=s, seed=args.seed0)
        plan_peak = mem.sample()
    el = np.array([h.elapsed for h in r.history])
    per_it = np.diff(np.concatenate([[0.0], el]))
    return {'cells': world.size, 'shape': world.shape, 'boxes': len(world.boxes),
            'free': world.free_count, 'build': build, 'prep': prep, 'build_peak': build_peak,
            'prep_peak': prep_peak, 'plan_peak': plan_peak, 'reset': mem.reset,
            'setup': r.planning_time - pl.colony_time(r), 'colony': pl.colony_time(r),
            'first_iter': float(per_it[0]) if per_it.size else float('nan'),
            'median_iter': float(np.median(per_it[1:])) if per_it.size > 1 else float('nan'),
            'mean_iter': float(el[-1] / el.size) if el.size else float('nan'),
            'cell_length': r.cell_length, 'steps': r.ant_steps}


def section_scaling(P: Planner, args, shared: dict) -> List[tb.Table]:
    sizes = sorted(args.sizes)
    res = []
    for cells in tb.progress(sizes, desc='world sizes'):
        try:
            res.append(run_child(_scaling_child, cells, args))
        except RuntimeError as exc:
            print(f'scaling {cells:g} cells failed:\n{exc}')
    t = tb.Table(['cells', 'grid', 'boxes', 'World.from_boxes [s]', 'Planner(world) [s]',
                  'peak after build + prep [MiB]', 'peak after plan [MiB]', 'field + setup [s]',
                  'first iteration [ms]', 'median iteration [ms]', 'cell length'],
                 title=f'World size (random boxes, {args.density:.0%} of each '
                       f'{args.tile}^3 tile; PFACO {args.scale_ants} ants x '
                       f'{args.scale_iterations} iterations, fixed start-goal)')
    for r in res:
        t.add(f'{r["cells"]:.2e}', 'x'.join(map(str, r['shape'])), r['boxes'],
              tb.fmt(r['build'], 3), tb.fmt(r['prep'], 3), tb.fmt(r['prep_peak'] / MIB, 1),
              tb.fmt(r['plan_peak'] / MIB, 1), tb.fmt(r['setup'], 3),
              tb.fmt(r['first_iter'] * 1e3, 2), tb.fmt(r['median_iter'] * 1e3, 2),
              tb.fmt(r['cell_length'], 3))
    t.note("Peak memory: the resident set size reached above the forked process's size at "
           'the start of the measurement (VmHWM after a reset through /proc/self/clear_refs). '
           'field + setup: planning time minus colony time (snapping, potential field, '
           'pheromone arrays, final checks).')
    if res and not all(r['reset'] for r in res):
        t.note('WARNING: the peak could not be reset; memory figures include the parent.')
    tables = [t]
    cells = [r['cells'] for r in res]
    e = tb.Table(['quantity', 'exponent (log-log slope vs cells)', 'target (issue 6)'],
                 title='Measured exponents: world size')
    e.add('World.from_boxes time', tb.fmt(tb.log_slope(cells, [r['build'] for r in res]), 2),
          '—')
    e.add('Planner(world) time', tb.fmt(tb.log_slope(cells, [r['prep'] for r in res]), 2),
          '1 (linear); 10^7 cells ≤ 5 s')
    e.add('peak memory after prep', tb.fmt(tb.log_slope(cells, [r['prep_peak'] for r in res]),
                                           2), '10^7 cells ≤ 2 GiB')
    e.add('field + setup per plan', tb.fmt(tb.log_slope(cells, [r['setup'] for r in res]), 2),
          '—')
    e.add('median iteration time', tb.fmt(tb.log_slope(cells, [r['median_iter'] for r in res]),
                                          2), '0 (independent of size)')
    e.add('first iteration time', tb.fmt(tb.log_slope(cells, [r['first_iter'] for r in res]),
                                         2), '—')
    big = [r for r in res if r['cells'] >= 9.5e6]
    if big:
        r = big[-1]
        e.note(f'{r["cells"]:.2e} cells: Planner(world) {r["prep"]:.2f} s (target ≤ 5 s: '
               f'{"PASS" if r["prep"] <= 5 else "FAIL"}), peak {r["prep_peak"] / MIB:.0f} MiB '
               f'after prep, {r["plan_peak"] / MIB:.0f} MiB after a plan (target ≤ 2048 MiB: '
               f'{"PASS" if r["plan_peak"] <= 2 * 1024 * MIB else "FAIL"}).')
    tables.append(e)
    tables += scan_budget(P, args)
    return tables


def scan_budget(P: Planner, args) -> List[tb.Table]:
    """Colony time on paper_city against the number of ants and of iterations."""
    w = P.world
    points = [('ants', a, args.iterations) for a in args.ants_list]
    points += [('iterations', args.ants, n) for n in args.iterations_list]
    bar = tb.progress(total=len(points) * args.repeats, desc='ants / iterations')
    out = {'ants': [], 'iterations': []}
    for kind, ants, its in points:
        times, steps = [], []
        for k in range(args.repeats):
            r = P.plan(w.start, w.goal, planner='pfaco', seed=args.seed0 + k,
                       settings=Settings().replace(ants=ants, iterations=its))
            times.append(pl.colony_time(r))
            steps.append(r.ant_steps)
            bar.update()
        out[kind].append((ants, its, tb.median(times), tb.median(steps)))
    bar.close()
    t = tb.Table(['scan', 'ants', 'iterations', 'colony time [s] (median)',
                  'per ant-iteration [µs]', 'ant steps (median)'],
                 title=f'Colony time against ants and iterations ({w.name}, '
                       f'{args.repeats} seeds per point)')
    for kind in ('ants', 'iterations'):
        for ants, its, tm, st in out[kind]:
            t.add(kind, ants, its, tb.fmt(tm, 4), tb.fmt(tm / (ants * its) * 1e6, 1),
                  tb.fmt(st, 0))
    e = tb.Table(['quantity', 'exponent (log-log slope)'], title='Measured exponents: budget')
    e.add('colony time vs ants', tb.fmt(tb.log_slope([x[0] for x in out['ants']],
                                                     [x[2] for x in out['ants']]), 2))
    e.add('colony time vs iterations', tb.fmt(tb.log_slope([x[1] for x in out['iterations']],
                                                           [x[2] for x in out['iterations']]),
                                              2))
    e.add('ant steps vs ants', tb.fmt(tb.log_slope([x[0] for x in out['ants']],
                                                   [x[3] for x in out['ants']]), 2))
    e.add('ant steps vs iterations', tb.fmt(tb.log_slope([x[1] for x in out['iterations']],
                                                         [x[3] for x in out['iterations']]),
                                            2))
    return [t, e]


# ------------------------------------------------------------------ complex
def _complex_child(args) -> dict:
    scen_file = args.complex_map + '.3dscen'
    with mc.PeakMemory() as mem:
        t0 = time.perf_counter()
        world = load_any(args.complex_map)
        load = time.perf_counter() - t0
        t0 = time.perf_counter()
        P = Planner(world)
        prep = time.perf_counter() - t0
        prep_peak = mem.sample()
        chosen = pl.select_scenarios(load_scenarios(scen_file), args.complex_scenarios)
        rows = []
        for k, sc in enumerate(chosen):
            s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
            a = P.plan(s, g, planner='astar')
            row = {'bucket': sc.bucket, 'optimal': sc.optimal, 'astar_len': a.cell_length,
                   'astar_time': a.planning_time}
            try:
                r = P.plan(s, g, planner='pfaco', settings=paper_settings(args),
                           seed=args.seed0 + k, time_budget=args.complex_time_budget)
                row.update(length=r.cell_length, plan=r.planning_time,
                           colony=pl.colony_time(r), setup=r.planning_time - pl.colony_time(r),
                           first=r.first_path_time, iterations=r.iterations,
                           stopped=r.stopped_by, error=None, peak=mem.sample())
            except PlanningError as exc:
                row.update(length=float('nan'), plan=float('nan'), colony=float('nan'),
                           setup=float('nan'), first=float('nan'), iterations=0,
                           stopped=None, error=f'{type(exc).__name__}: {exc}',
                           peak=mem.sample())
            rows.append(row)
    return {'shape': world.shape, 'free': world.free_count, 'load': load, 'prep': prep,
            'prep_peak': prep_peak, 'peak': mem.peak, 'rows': rows,
            'boxes': P.checker.box_count}


def section_complex(P: Planner, args, shared: dict) -> List[tb.Table]:
    if not os.path.exists(args.complex_map):
        t = tb.Table(['skipped'], title='Moving AI Complex')
        t.add(f'{args.complex_map} not found')
        return [t]
    print(f'Complex: loading and running {args.complex_scenarios} scenarios in a child '
          'process ...')
    r = run_child(_complex_child, args)
    t = tb.Table(['measure', 'value'], title=f'Moving AI {os.path.basename(args.complex_map)}')
    t.add('grid', 'x'.join(map(str, r['shape'])))
    t.add('free voxels', r['free'])
    t.add('fcl boxes (merged voxel runs)', r['boxes'])
    t.add('load_3dmap [s]', tb.fmt(r['load'], 3))
    t.add('Planner(world) [s]', tb.fmt(r['prep'], 3))
    t.add('peak memory after load + prep [MiB]', tb.fmt(r['prep_peak'] / MIB, 1))
    t.add('peak memory incl. the plans [MiB]', tb.fmt(r['peak'] / MIB, 1))
    s = tb.Table(['#', 'bucket', 'optimal', 'A* [s]', 'PFACO length / optimal',
                  'field + setup [s]', 'colony [s]', 'first path [s]', 'iterations'],
                 title=f'Complex: PFACO {args.ants} ants x {args.iterations} iterations'
                       + (f', budget {args.complex_time_budget} s'
                          if args.complex_time_budget else ''))
    for k, x in enumerate(r['rows']):
        stop = f' ({x["stopped"]})' if x['stopped'] else ''
        s.add(k, x['bucket'], f'{x["optimal"]:.3f}', tb.fmt(x['astar_time'], 3),
              x['error'] or tb.fmt(x['length'] / x['optimal'], 4), tb.fmt(x['setup'], 3),
              tb.fmt(x['colony'], 3), tb.fmt(x['first'], 3), f'{x["iterations"]}{stop}')
    return [t, s]


# --------------------------------------------------------------------- node
def section_node(P: Planner, args, shared: dict) -> List[tb.Table]:
    t = tb.Table(['conversion', 'size', 'median [ms]', 'min [ms]', 'target', 'verdict'],
                 title='Node overhead: message conversions (pfaco_ros.conversions)')
    try:
        from pfaco_ros import conversions as conv
    except ImportError as exc:
        msg = f'skipped: pfaco_ros.conversions not available ({exc})'
        print(msg)
        t.add(msg, '—', '—', '—', '—', '—')
        return [t]
    rng = np.random.default_rng(args.seed0)
    reps = max(1, args.node_repeats)

    def timed(name, size, fn, target_ms=None):
        try:
            fn()  # warm
            times = []
            for _ in range(reps):
                t0 = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t0)
        except Exception as exc:  # noqa: B902 -- the API is young: report, do not abort
            t.add(name, size, f'failed: {type(exc).__name__}: {exc}'[:120], '—', '—', '—')
            return None
        med = tb.median(times) * 1e3
        verdict = '—' if target_ms is None else ('PASS' if med <= target_ms else 'FAIL')
        t.add(name, size, tb.fmt(med, 2), tb.fmt(min(times) * 1e3, 2),
              '—' if target_ms is None else f'≤ {target_ms:g} ms', verdict)
        return med

    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import PointCloud2, PointField

    grid = OccupancyGrid()
    grid.header.frame_id = 'map'
    grid.info.width = grid.info.height = 1000
    grid.info.resolution = 0.1
    grid.info.origin.orientation.w = 1.0
    values = np.where(rng.random(10 ** 6) < 0.1, 100, 0).astype(np.int8)
    values[rng.random(10 ** 6) < 0.05] = -1
    grid.data = values.tobytes()
    timed('OccupancyGrid -> World (grid_to_world)', '1000 x 1000',
          lambda: conv.grid_to_world(grid), 50)
    world2d = conv.grid_to_world(grid) if hasattr(conv, 'grid_to_world') else None
    if world2d is not None:
        timed('  then Planner(world) on it', '1000 x 1000', lambda: Planner(world2d))

    n = 10 ** 6
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([100.0, 100.0, 20.0])
    pts = (lo + rng.random((n, 3)) * (hi - lo)).astype(np.float32)
    cloud = PointCloud2()
    cloud.header.frame_id = 'map'
    cloud.height, cloud.width = 1, n
    cloud.fields = [PointField(name=c, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                    for i, c in enumerate('xyz')]
    cloud.point_step, cloud.row_step = 12, 12 * n
    cloud.is_dense = True
    cloud.data = pts.tobytes()
    timed('PointCloud2 -> World (cloud_to_world, 0.5 m voxels)', '10^6 points, 200x200x40',
          lambda: conv.cloud_to_world(cloud, bounds_min=lo, bounds_max=hi, resolution=0.5),
          50)

    path = np.cumsum(rng.normal(0.0, 0.1, size=(1000, 3)), axis=0)
    try:
        from builtin_interfaces.msg import Time
        stamp = Time()
    except ImportError:
        stamp = None
    timed('numpy path -> nav_msgs/Path (path_to_msg)', '1000 poses',
          lambda: conv.path_to_msg(path, frame_id='map', stamp=stamp))
    _publish_path(conv, path, stamp, t, reps)
    return [t]


def _publish_path(conv, path, stamp, t: tb.Table, reps: int) -> None:
    """Time rclpy's publish() of a 1000-pose Path (RELIABLE, TRANSIENT_LOCAL, depth 1)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    try:
        import rclpy
        from rclpy.context import Context
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from nav_msgs.msg import Path
    except ImportError as exc:
        t.add(f'publish skipped: {exc}', '—', '—', '—', '—', '—')
        return
    ctx = Context()
    node = None
    try:
        rclpy.init(context=ctx)
        node = rclpy.create_node('pfaco_perf_bench', context=ctx)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        pub = node.create_publisher(Path, '~/bench_plan', qos)
        msg = conv.path_to_msg(path, frame_id='map', stamp=stamp)
        pub.publish(msg)
        times = []
        for _ in range(max(reps, 5)):
            t0 = time.perf_counter()
            pub.publish(msg)
            times.append(time.perf_counter() - t0)
        t.add('publish nav_msgs/Path (rclpy, no subscriber)', '1000 poses',
              tb.fmt(tb.median(times) * 1e3, 2), tb.fmt(min(times) * 1e3, 2), '—', '—')
    except Exception as exc:  # noqa: B902 -- DDS may be unavailable here: report it
        t.add(f'publish failed: {type(exc).__name__}: {exc}'[:120], '—', '—', '—', '—', '—')
    finally:
        if node is not None:
            node.destroy_node()
        try:
            ctx.try_shutdown()
        except Exception:  # noqa: B902
            pass


# --------------------------------------------------------------------- main
def run_child(fn, *args):
    """Run a measurement in a forked process (own peak memory); collect garbage first."""
    gc.collect()
    return mc.run_in_child(fn, *args, timeout=3600)


# ------------------------------------------------------------------ threads
def section_threads(P: Planner, args, shared: dict) -> List[tb.Table]:
    """Smoothed paper-budget plans shared by 1, 2, ... threads on one Planner."""
    w = P.world
    settings = paper_settings(args)
    for _ in range(3):                   # the smoother's test and the field, once
        P.plan(w.start, w.goal, settings=settings, seed=args.seed0, smooth=True)
    t = tb.Table(['threads', 'plans/s', 'wall per plan, median [ms]', 'CPU per plan [ms]',
                  'load average at start / end'],
                 title=f'{args.thread_plans} smoothed plans on {w.name} ({args.ants} ants x '
                       f'{args.iterations} iterations, seed {args.seed0}) on 1 Planner')

    def run(count: int, walls: list) -> None:
        for _ in range(count):
            t0 = time.perf_counter()
            P.plan(w.start, w.goal, settings=settings, seed=args.seed0, smooth=True)
            walls.append(time.perf_counter() - t0)
    for k in args.threads:
        walls: List[list] = [[] for _ in range(k)]
        each = [args.thread_plans // k + (i < args.thread_plans % k) for i in range(k)]
        workers = [threading.Thread(target=run, args=(each[i], walls[i])) for i in range(k)]
        load = os.getloadavg()[0]
        c0, t0 = time.process_time(), time.perf_counter()
        for th in workers:
            th.start()
        for th in workers:
            th.join()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        t.add(k, f'{args.thread_plans / wall:.2f}',
              f'{1e3 * float(np.median(sum(walls, []))):.0f}',
              f'{1e3 * cpu / args.thread_plans:.0f}', f'{load:.2f} / {os.getloadavg()[0]:.2f}')
    return [t]


def main(argv=None) -> int:
    args = parse_args(argv)
    world = load_world_file(args.world)
    P = Planner(world)
    pl.warm_up(P)
    print(f'sections: {", ".join(args.sections)}; PFACO settings: '
          f'{pl.settings_diff(paper_settings(args))}')
    shared: dict = {}
    funcs = {'paper': section_paper, 'ompl': section_ompl, 'scaling': section_scaling,
             'complex': section_complex, 'threads': section_threads, 'node': section_node}
    md: List[str] = []
    t_start = time.perf_counter()
    for name in args.sections:
        t0 = time.perf_counter()
        tables = funcs[name](P, args, shared)
        print(f'\n== {name} ({time.perf_counter() - t0:.1f} s)')
        for tab in tables:
            print()
            print(tab.text())
        md.append(f'## {name}\n\n' + '\n\n'.join(tab.markdown(3) for tab in tables))
    print(f'\ntotal {time.perf_counter() - t_start:.1f} s')
    if args.out_md:
        mc.write_report(args.out_md, 'Performance (generated)',
                        f'PFACO settings: `{pl.settings_summary(paper_settings(args))}`.', md)
    return 0


if __name__ == '__main__':
    sys.exit(main())
