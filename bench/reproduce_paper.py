#!/usr/bin/env python3
"""Reproduce the paper's Table I and Figures 2-3 on paper_city (issue 3).

Runs classic ACO (``PAPER_ACO``) and PFACO (the default ``Settings()`` and, if it
differs, ``PAPER_PFACO``) for N seeds each at the same budget, beside A* (the optimum of
the same grid, raw and smoothed) and OMPL's RRT* and BIT* (continuous, same world and
clearance, simplified) at PFACO's median colony time and at 2 s. Prints a table shaped
like the paper's Table I, the quality targets of issue 3, and writes the table as
markdown plus two figures: the convergence curves (mean and spread over seeds) and a 3D
view of the paths with the boxes.

Usage (from the repository root)::

    python3 bench/reproduce_paper.py                      # 20 seeds, 50 ants x 50 iterations
    python3 bench/reproduce_paper.py --quick              # smoke run: 2 seeds, 10 iterations
    python3 bench/reproduce_paper.py --seeds 20 --ants 50 --iterations 50 --ompl-seeds 5
    python3 bench/reproduce_paper.py --ompl-time auto 0.5 2 --out-md docs/reproduction_table.md

OMPL is optional (``pip install -r bench/requirements.txt``); without it the OMPL rows
are skipped with a message. Every colony run is seeded (seed0 + k), so the lengths and
iterations are reproducible; the times are not (they depend on the machine's load).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Dict, List
import warnings

import _machine as mc
import _ompl as om
import _planning as pl
import _tables as tb
import numpy as np

from pfaco_ros.core.errors import PlanningError
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.settings import ACO_GOAL, PAPER_ACO, PAPER_PFACO, Settings
from pfaco_ros.core.world import load_world_file


def parse_args(argv=None) -> argparse.Namespace:
    p = tb.bench_parser(__doc__, argparse.RawDescriptionHelpFormatter)
    p.add_argument('--world', default=str(pl.PAPER_WORLD),
                   help='world file (default: %(default)s)')
    p.add_argument('--seeds', type=int, default=20, help='colony runs per variant (default 20)')
    p.add_argument('--seed0', type=int, default=0, help='first seed (runs use seed0 .. seed0+N-1)')
    p.add_argument('--ants', type=int, default=50, help='ants per iteration (default 50)')
    p.add_argument('--iterations', type=int, default=50, help='iterations (default 50)')
    p.add_argument('--variants', default='aco,aco_goal,pfaco,paper_pfaco',
                   help='comma list of aco, pfaco (Settings()), paper_pfaco (PAPER_PFACO, '
                        'run only if it differs from Settings()); default %(default)s')
    p.add_argument('--no-smooth', action='store_true', help='skip smoothing the colony paths')
    p.add_argument('--astar-repeats', type=int, default=5, help='A* timing repeats (median)')
    p.add_argument('--ompl-time', nargs='+', default=['auto', '2'],
                   help="OMPL time limits [s]; 'auto' = PFACO's median colony time "
                        '(default: auto 2)')
    p.add_argument('--ompl-seeds', type=int, default=5, help='OMPL runs per planner and time')
    p.add_argument('--ompl-planners', default=','.join(om.OMPL_PLANNERS),
                   help='comma list of OMPL geometric planners (default %(default)s)')
    p.add_argument('--no-ompl', action='store_true', help='skip the OMPL rows')
    p.add_argument('--near', type=float, default=1.05,
                   help='report the first iteration within this factor of A* (default 1.05)')
    p.add_argument('--cost-eta', type=float, default=1.0, help='η of the cost [m] (default 1)')
    p.add_argument('--cost-rho0', type=float, default=1.0, help='ρ0 of the cost [m] (default 1)')
    tb.add_output_arguments(p, out_md='docs/reproduction_table.md', figures='docs',
                            quick='smoke run: 2 seeds, 10 iterations, 1 OMPL seed, OMPL at '
                            'auto and 0.5 s')
    args = tb.output_targets(p.parse_args(argv))
    if tb.quick_caps(args, seeds=2, iterations=10, ompl_seeds=1, astar_repeats=2):
        args.ompl_time = ['auto', '0.5']
    if args.seeds < 1:
        p.error('--seeds must be at least 1')
    return args


def variants(names: List[str], ants: int, iterations: int) -> List[tuple]:
    """Return (label, algorithm, settings) for each requested colony variant."""
    out = []
    for name in names:
        if name == 'aco':
            out.append(('ACO (PAPER_ACO)', 'aco', PAPER_ACO))
        elif name == 'aco_goal':
            out.append(('ACO (ACO_GOAL)', 'aco', ACO_GOAL))
        elif name == 'pfaco':
            out.append(('PFACO (Settings())', 'pfaco', Settings()))
        elif name == 'paper_pfaco':
            if PAPER_PFACO != Settings():
                out.append(('PFACO (PAPER_PFACO)', 'pfaco', PAPER_PFACO))
        else:
            raise SystemExit(f'unknown variant {name!r}')
    return [(label, algo, s.replace(ants=ants, iterations=iterations))
            for label, algo, s in out]


def run_colonies(P: Planner, start, goal, runs: List[tuple], args) -> Dict[str, dict]:
    """Run every variant for every seed; return per-variant lists of measurements."""
    boxes = P.world.obstacle_boxes()
    out = {}
    bar = tb.progress(total=len(runs) * args.seeds, desc='colonies')
    for label, algo, settings in runs:
        rec = {k: [] for k in ('cell', 'grid', 'smooth', 'cost_grid', 'cost_smooth', 'conv',
                               'colony', 'total', 'first', 'steps', 'curve', 'iter_best',
                               'grid_path', 'path', 'seed')}
        rec.update(settings=settings, algo=algo, failures=[])
        for k in range(args.seeds):
            seed = args.seed0 + k
            bar.set_postfix_str(f'{label} seed {seed}')
            try:
                r = P.plan(start, goal, planner=algo, settings=settings, seed=seed,
                           smooth=not args.no_smooth)
            except PlanningError as exc:
                rec['failures'].append(f'seed {seed}: {type(exc).__name__}: {exc}')
                bar.update()
                continue
            rec['seed'].append(seed)
            rec['cell'].append(r.cell_length)
            rec['grid'].append(r.grid_length)
            rec['smooth'].append(r.length if not args.no_smooth else float('nan'))
            rec['cost_grid'].append(pl.path_cost(r.grid_path, boxes, eta=args.cost_eta,
                                                 rho0=args.cost_rho0))
            rec['cost_smooth'].append(pl.path_cost(r.path, boxes, eta=args.cost_eta,
                                                   rho0=args.cost_rho0)
                                      if not args.no_smooth else float('nan'))
            rec['conv'].append(r.convergence_iteration(0.01))
            rec['colony'].append(pl.colony_time(r))
            rec['total'].append(r.planning_time)
            rec['first'].append(r.first_path_time)
            rec['steps'].append(r.ant_steps)
            rec['curve'].append(_curve([h.best_length for h in r.history], settings.iterations))
            rec['iter_best'].append(_curve([h.iteration_best for h in r.history],
                                           settings.iterations))
            rec['grid_path'].append(r.grid_path)
            rec['path'].append(r.path)
            bar.update()
        out[label] = rec
    bar.close()
    return out


def _curve(values: List[float], n: int) -> np.ndarray:
    """Per-iteration values as an array of length ``n`` (inf -> nan, padded with the last)."""
    a = np.full(n, np.nan)
    v = np.asarray(values, dtype=float)[:n]
    v[~np.isfinite(v)] = np.nan
    a[:v.size] = v
    if 0 < v.size < n:
        a[v.size:] = v[-1]
    return a


def near_iteration(curve: np.ndarray, threshold: float) -> float:
    """Return the first (1-based) iteration whose best length is ≤ ``threshold``, or nan."""
    hit = np.nonzero(np.asarray(curve) <= threshold)[0]
    return float(hit[0] + 1) if hit.size else float('nan')


def run_astar(P: Planner, start, goal, args) -> dict:
    """Run A* on the same grid (raw and smoothed), timed as the median of repeats."""
    boxes = P.world.obstacle_boxes()
    raw = [P.plan(start, goal, planner='astar') for _ in range(args.astar_repeats)]
    smooth = [P.plan(start, goal, planner='astar', smooth=True, seed=args.seed0)
              for _ in range(args.astar_repeats)]
    r, s = raw[0], smooth[0]
    return {'cell': r.cell_length, 'grid': r.grid_length, 'smooth': s.length,
            'cost_grid': pl.path_cost(r.grid_path, boxes, eta=args.cost_eta,
                                      rho0=args.cost_rho0),
            'cost_smooth': pl.path_cost(s.path, boxes, eta=args.cost_eta, rho0=args.cost_rho0),
            'time': tb.median([x.planning_time for x in raw]),
            'time_smooth': tb.median([x.planning_time for x in smooth]),
            'grid_path': r.grid_path, 'path': s.path}


def run_ompl(P: Planner, start, goal, times: List[float], args) -> List[dict]:
    """OMPL runs: one dict per (planner, time limit) with the list of run results."""
    planners = [x for x in args.ompl_planners.split(',') if x]
    rows = []
    bar = tb.progress(total=len(planners) * len(times) * args.ompl_seeds, desc='OMPL')
    for planner in planners:
        for t in times:
            runs = []
            for k in range(args.ompl_seeds):
                bar.set_postfix_str(f'{planner} {t:.3g} s seed {args.seed0 + k}')
                runs.append(om.ompl_plan(P, start, goal, planner=planner, time_limit=t,
                                         seed=args.seed0 + k + 1))
                bar.update()
            rows.append({'planner': planner, 'time': t, 'runs': runs})
    bar.close()
    return rows


def build_table(colonies, astar, ompl_rows, args, boxes) -> tb.Table:
    t = tb.Table(['method', 'success', 'cell length [m]', 'unsmoothed length [m]',
                  'smoothed length [m]', 'cost (unsmoothed)', 'cost (smoothed)',
                  'convergence iteration', f'iteration to ≤ {args.near:g} × A* (runs)',
                  'duration [s]'],
                 title=f'Table I, reproduced: paper_city, {args.ants} ants x '
                       f'{args.iterations} iterations, {args.seeds} seeds (mean ± sd)')
    for label, rec in colonies.items():
        near = [near_iteration(c, args.near * astar['cell']) for c in rec['curve']]
        t.add(label, f'{len(rec["cell"])}/{args.seeds}', tb.mean_sd(rec['cell']),
              tb.mean_sd(rec['grid']), tb.mean_sd(rec['smooth']),
              tb.mean_sd(rec['cost_grid'], 2), tb.mean_sd(rec['cost_smooth'], 2),
              tb.mean_sd(rec['conv'], 1),
              f'{tb.mean_sd(near, 1)} ({len(tb.finite(near))}/{len(near)})',
              tb.mean_sd(rec['colony'], 3))
    t.add('A* (grid optimum)', '1/1', tb.fmt(astar['cell']), tb.fmt(astar['grid']), '—',
          tb.fmt(astar['cost_grid'], 2), '—', '—', '—', tb.fmt(astar['time'], 4))
    t.add('A* + smoothing', '1/1', tb.fmt(astar['cell']), tb.fmt(astar['grid']),
          tb.fmt(astar['smooth']), tb.fmt(astar['cost_grid'], 2),
          tb.fmt(astar['cost_smooth'], 2), '—', '—', tb.fmt(astar['time_smooth'], 4))
    for row in ompl_rows:
        runs = row['runs']
        ok = [r for r in runs if r['success']]
        costs = [pl.path_cost(r['path'], boxes, eta=args.cost_eta, rho0=args.cost_rho0)
                 for r in ok]
        t.add(f'OMPL {row["planner"]} @ {row["time"]:.3g} s', f'{len(ok)}/{len(runs)}', '—',
              tb.mean_sd([r['raw_length'] for r in ok]), tb.mean_sd([r['length'] for r in ok]),
              '—', tb.mean_sd(costs, 2), '—', '—',
              tb.mean_sd([r['solve_time'] for r in runs], 3))
    t.note('cell length: the path through cell centres (comparable to A* and the Moving AI '
           'optima); unsmoothed: the grid path with the exact start and goal joined (for OMPL: '
           'the raw solution); smoothed: after fcl-checked shortcutting (OMPL: '
           'simplifySolution()). Convergence iteration: first iteration whose best-so-far '
           "cell length is within 1% of the run's final best (a run that never improves "
           'converges at 1: read it with the length); iteration to ≤ f × A*: first '
           'iteration whose best cell length is within that factor of the grid optimum, '
           "mean over the runs that reach it (their count in brackets). Duration: the colony's "
           'wall '
           'time (history[-1].elapsed; A*: its planning time; OMPL: solve time, simplification '
           'not included).')
    return t


def build_timing_table(colonies, astar, ompl_rows) -> tb.Table:
    t = tb.Table(['method', 'colony / solve [s] (median)', 'total incl. field + smoothing [s]',
                  'first complete path [ms]', 'ant steps (median)'],
                 title='Timing (medians; noisy on a shared machine)')
    for label, rec in colonies.items():
        t.add(label, tb.fmt(tb.median(rec['colony']), 3), tb.fmt(tb.median(rec['total']), 3),
              tb.fmt(tb.median(rec['first']) * 1e3, 1), tb.fmt(tb.median(rec['steps']), 0))
    t.add('A*', tb.fmt(astar['time'], 4), tb.fmt(astar['time_smooth'], 4), '—', '—')
    for row in ompl_rows:
        runs = row['runs']
        t.add(f'OMPL {row["planner"]} @ {row["time"]:.3g} s',
              tb.fmt(tb.median([r['solve_time'] for r in runs]), 3),
              tb.fmt(tb.median([r['solve_time'] + r['simplify_time'] for r in runs]), 3),
              '—', '—')
    return t


def paper_table() -> tb.Table:
    t = tb.Table(['method', 'path length', 'cost', 'duration [s]'],
                 title="The paper's Table I (MATLAB R2016a, Core i7; its cost is undefined)")
    for name, (length, cost, dur) in pl.PAPER_TABLE_I.items():
        t.add(name, f'{length:.3f}', f'{cost:.3f}', f'{dur:.2f}')
    return t


def targets(colonies, astar, ompl_rows, args) -> tb.Table:
    """Evaluate the quality targets of issue 3 on this run."""
    t = tb.Table(['target (issue 3)', 'measured', 'verdict'], title='Quality targets')
    opt = astar['cell']
    aco = next((r for k, r in colonies.items() if r['algo'] == 'aco'), None)
    pf_label = next((k for k in colonies if k.startswith('PFACO (Settings')), None)
    pf = colonies.get(pf_label) if pf_label else None

    def verdict(ok) -> str:
        return '—' if ok is None else ('PASS' if ok else 'FAIL')

    if pf is None or not pf['cell']:
        t.add('PFACO targets', 'no PFACO (Settings()) runs', '—')
        return t
    m_cell = float(np.mean(pf['cell']))
    m_grid = float(np.mean(pf['grid']))
    t.add(f'PFACO mean grid length ≤ 1.03 × grid optimum ({opt:.4f} m)',
          f'cell {m_cell:.4f} m = {m_cell / opt:.4f} ×; with endpoints {m_grid:.4f} m = '
          f'{m_grid / astar["grid"]:.4f} × A* {astar["grid"]:.4f}', verdict(m_cell <= 1.03 * opt))
    t.add('PFACO: every seed succeeds', f'{len(pf["cell"])}/{args.seeds}',
          verdict(len(pf['cell']) == args.seeds))
    if aco is not None and aco['cell']:
        gain = 1.0 - m_cell / float(np.mean(aco['cell']))
        t.add('PFACO mean length ≥ 10% shorter than ACO (paper: 17%)', f'{gain * 100:.1f}%',
              verdict(gain >= 0.10))
        c_aco, c_pf = float(np.mean(aco['conv'])), float(np.mean(pf['conv']))
        early = 1.0 - c_pf / c_aco if c_aco > 0 else float('nan')
        t.add('PFACO convergence iteration ≥ 30% earlier than ACO (paper: ~40%)',
              f'{c_pf:.1f} vs {c_aco:.1f}: {early * 100:.1f}% earlier',
              verdict(early >= 0.30 if math.isfinite(early) else None))
    sm = tb.finite(pf['smooth'])
    if sm.size:
        m_s = float(np.mean(sm))
        t.add('smoothed PFACO no longer than the grid optimum', f'{m_s:.4f} vs {opt:.4f} m',
              verdict(m_s <= opt))
        longest = sorted(ompl_rows, key=lambda r: -r['time'])[:1]
        two = [r for r in ompl_rows if abs(r['time'] - 2.0) < 1e-9] or longest
        best = [(float(np.mean(tb.finite([x['length'] for x in r['runs']]))), r)
                for r in two if tb.finite([x['length'] for x in r['runs']]).size]
        if best:
            b, row = min(best, key=lambda x: x[0])
            when = f'{row["time"]:.3g}'
            t.add(f"smoothed PFACO within 3% of OMPL's best {when} s path",
                  f'{m_s:.4f} m vs {row["planner"]} {b:.4f} m: {m_s / b:.4f} ×',
                  verdict(m_s <= 1.03 * b))
        else:
            t.add("smoothed PFACO within 3% of OMPL's best 2 s path", 'no OMPL result', '—')
    return t


def comparisons(colonies) -> tb.Table:
    """Every PFACO variant against every ACO variant: length gain and earlier convergence."""
    t = tb.Table(['PFACO variant', 'ACO variant', 'mean cell length', 'shorter by',
                  'convergence iteration', 'earlier by'],
                 title='PFACO against each ACO baseline (same budget)')
    for pn, pf in colonies.items():
        if pf['algo'] != 'pfaco' or not pf['cell']:
            continue
        for al, ac in colonies.items():
            if ac['algo'] != 'aco' or not ac['cell']:
                continue
            lp, la = float(np.mean(pf['cell'])), float(np.mean(ac['cell']))
            cp, ca = float(np.mean(pf['conv'])), float(np.mean(ac['conv']))
            t.add(pn, al, f'{lp:.2f} vs {la:.2f} m', f'{(1 - lp / la) * 100:.1f}%',
                  f'{cp:.1f} vs {ca:.1f}', f'{(1 - cp / ca) * 100:.1f}%' if ca > 0 else '—')
    return t


# ------------------------------------------------------------------ figures
def plot_convergence(colonies, astar, path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    colors = ['tab:red', 'tab:blue', 'tab:green', 'tab:purple']
    for k, (label, rec) in enumerate(colonies.items()):
        if not rec['curve']:
            continue
        for ax, key in zip(axes, ('curve', 'iter_best')):
            c = np.vstack(rec[key])
            it = np.arange(1, c.shape[1] + 1)
            with warnings.catch_warnings():
                warnings.simplefilter('ignore', RuntimeWarning)  # all-nan iterations
                mean, sd = np.nanmean(c, axis=0), np.nanstd(c, axis=0)
                lo, hi = np.nanmin(c, axis=0), np.nanmax(c, axis=0)
            col = colors[k % len(colors)]
            ax.plot(it, mean, color=col, lw=2, label=f'{label}: mean of {c.shape[0]} seeds')
            ax.fill_between(it, mean - sd, mean + sd, color=col, alpha=0.2, lw=0)
            ax.plot(it, lo, color=col, lw=0.7, ls=':')
            ax.plot(it, hi, color=col, lw=0.7, ls=':')
    for ax, title in zip(axes, ('best path so far', 'best path of each iteration')):
        ax.axhline(astar['cell'], color='k', ls='--', lw=1,
                   label=f'A* grid optimum {astar["cell"]:.2f} m')
        ax.set_xlabel('iteration')
        ax.set_title(f'{title} (band: ± sd, dotted: min / max)')
        ax.grid(alpha=0.3)
    axes[0].set_ylabel('cell-path length [m]')
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_paths(world, colonies, astar, ompl_rows, path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.patches import Rectangle
    import matplotlib.pyplot as plt

    from pfaco_ros.plotting import draw_world

    paths, labels = [astar['grid_path']], [f'A* grid {astar["grid"]:.2f} m']
    for label, rec in colonies.items():
        if rec['grid']:
            i = int(np.argsort(rec['grid'])[len(rec['grid']) // 2])
            paths.append(rec['grid_path'][i])
            labels.append(f'{label} grid, median seed {rec["grid"][i]:.2f} m')
            if label.startswith('PFACO (Settings') and np.isfinite(rec['smooth'][i]):
                paths.append(rec['path'][i])
                labels.append(f'{label} smoothed {rec["smooth"][i]:.2f} m')
    bit = [r for r in ompl_rows if r['planner'] == 'BITstar']
    if bit:
        runs = [r for r in max(bit, key=lambda r: r['time'])['runs'] if r['success']]
        if runs:
            r = sorted(runs, key=lambda r: r['length'])[len(runs) // 2]
            paths.append(r['path'])
            labels.append(f'BIT* {r["time_limit"]:.3g} s simplified {r["length"]:.2f} m')
    paths, labels = paths[:5], labels[:5]
    colors = ['tab:red', 'tab:blue', 'tab:green', 'tab:orange', 'tab:purple']
    fig = plt.figure(figsize=(14, 6.5))
    grid = fig.add_gridspec(1, 2, width_ratios=[1.5, 1])
    ax = fig.add_subplot(grid[0], projection='3d')
    draw_world(ax, world, paths, labels, colors)
    ax.view_init(elev=28, azim=-60)
    ax.set_title(f'{world.name}: paths with the obstacle boxes')
    top = fig.add_subplot(grid[1])
    zmax = float(world.upper[-1]) if world.ndim == 3 else 1.0
    for lo, hi in world.obstacle_boxes():
        height = float(hi[-1]) if world.ndim == 3 else zmax
        top.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1],
                                facecolor=str(0.85 - 0.5 * height / zmax), edgecolor='0.3'))
        if world.ndim == 3:
            top.text((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, f'h {height:g} m',
                     ha='center', va='center', fontsize=7)
    for k, p in enumerate(paths):
        p = np.asarray(p)
        top.plot(p[:, 0], p[:, 1], color=colors[k % len(colors)], lw=1.8)
    top.plot(*np.asarray(paths[0])[0, :2], 'o', color='green')
    top.plot(*np.asarray(paths[0])[-1, :2], 'o', color='black')
    top.set_xlim(world.origin[0], world.upper[0])
    top.set_ylim(world.origin[1], world.upper[1])
    top.set_aspect('equal')
    top.set_xlabel('x [m]')
    top.set_ylabel('y [m]')
    top.set_title('top view (darker = taller)')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --------------------------------------------------------------------- main
def main(argv=None) -> int:
    args = parse_args(argv)
    world = load_world_file(args.world)
    if world.start is None or world.goal is None:
        raise SystemExit(f'{args.world} has no start/goal')
    start, goal = world.start, world.goal
    P = Planner(world)
    boxes = world.obstacle_boxes()
    print(f'world {world.name}: {world.shape} cells of {world.resolution} m, '
          f'{world.free_count} free, robot_radius {world.robot_radius} m, '
          f'start {start.tolist()} goal {goal.tolist()}; prepared in {P.setup_time:.3f} s')
    pl.warm_up(P)
    runs = variants([v for v in args.variants.split(',') if v], args.ants, args.iterations)
    colonies = run_colonies(P, start, goal, runs, args)
    astar = run_astar(P, start, goal, args)

    ompl_rows, ompl_note = [], None
    if args.no_ompl:
        ompl_note = 'OMPL rows skipped (--no-ompl).'
    else:
        ompl_note = om.ompl_available()
    if ompl_note is None:
        pf = next((r for k, r in colonies.items() if k.startswith('PFACO (Settings')), None)
        auto = tb.median(pf['colony']) if pf else float('nan')
        times = []
        for x in args.ompl_time:
            v = auto if x == 'auto' else float(x)
            if math.isfinite(v) and v > 0 and all(abs(v - t) > 1e-9 for t in times):
                times.append(v)
        ompl_rows = run_ompl(P, start, goal, times, args)
    else:
        print(ompl_note)

    table = build_table(colonies, astar, ompl_rows, args, boxes)
    timing = build_timing_table(colonies, astar, ompl_rows)
    goals = targets(colonies, astar, ompl_rows, args)
    pairs = comparisons(colonies)
    ptab = paper_table()
    for tab in (table, timing, ptab, goals, pairs):
        print()
        print(tab.text())
    print()
    print(pl.cost_definition(args.cost_eta, args.cost_rho0))
    failures = [f'{label}: {f}' for label, rec in colonies.items() for f in rec['failures']]
    for f in failures:
        print('FAILED run:', f)

    figs = []
    if args.fig_dir:
        os.makedirs(args.fig_dir, exist_ok=True)
        conv = os.path.join(args.fig_dir, 'convergence.png')
        paths = os.path.join(args.fig_dir, 'paths.png')
        plot_convergence(colonies, astar, conv)
        plot_paths(world, colonies, astar, ompl_rows, paths)
        figs = [conv, paths]
        print('figures:', ', '.join(figs))
    if args.out_md:
        md_dir = os.path.dirname(os.path.abspath(args.out_md))
        settings_lines = '\n'.join(f'- {label}: `{pl.settings_summary(rec["settings"])}`'
                                   for label, rec in colonies.items())
        ompl_md = ('OMPL: ' + ompl_note) if ompl_note else (
            'OMPL 2.0.1 (Python bindings): `RealVectorStateSpace` on the world bounds, '
            'state validity `P.checker.point_free` (robot sphere vs boxes), motion validity '
            '`P.checker.segment_free` (exact swept sphere, python-fcl) through a '
            '`MotionValidator` subclass, `PathLengthOptimizationObjective`, '
            '`SimpleSetup.solve(t)` then `simplifySolution()`; one forked process per run '
            f'with `RNG.setSeed(seed)`; {args.ompl_seeds} seeds per planner and time. Its '
            'collision checks are Python callbacks, which slows OMPL compared with C++.')
        sections = [
            f'World `{world.name}`: {world.shape} cells of {world.resolution} m, '
            f'robot_radius {world.robot_radius} m, start {start.tolist()}, goal '
            f'{goal.tolist()}. Seeds {args.seed0}..{args.seed0 + args.seeds - 1}.',
            table.markdown(2), timing.markdown(2), ptab.markdown(2), goals.markdown(2),
            pairs.markdown(2),
            '## Definitions\n\n' + pl.cost_definition(args.cost_eta, args.cost_rho0) + '\n\n'
            + ompl_md,
            '## Settings\n\n' + settings_lines,
        ]
        if failures:
            sections.append('## Failed runs\n\n' + '\n'.join(f'- {f}' for f in failures))
        if figs:
            sections.append('## Figures\n\n' + '\n\n'.join(
                f'![{os.path.basename(f)}]({os.path.relpath(f, md_dir)})' for f in figs))
        mc.write_report(args.out_md, 'Reproduction of the paper (generated)', '', sections)
    return 0


if __name__ == '__main__':
    sys.exit(main())
