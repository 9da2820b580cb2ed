#!/usr/bin/env python3
"""Moving AI benchmark: A* against the published optima, PFACO (and ACO) against A*.

For every shared 2D map, ``--n2d`` scenarios (default 20), and for every 3D map
``--n3d`` (default 10), chosen deterministically and spread evenly over the difficulty
buckets (the first scenario of each chosen bucket; a bucket chosen twice gives its next
one). A* must reproduce every published optimum within ``--tolerance`` (the script exits
1 if it does not); the colony planners are measured by success rate and by the ratio of
their cell-path length to the optimum. Prints per-map tables and writes them, with every
scenario, as markdown.

Usage (from the repository root)::

    python3 bench/movingai.py                              # all maps, 20 / 10 scenarios
    python3 bench/movingai.py --quick                      # smoke run (small colony)
    python3 bench/movingai.py --maps den201d den312d --planners pfaco,aco --time-budget 5

Worlds follow the Moving AI conventions (pfaco_ros.core.movingai): cell i's centre is at
coordinate i, the resolution is 1, the robot is a point, moves are 8- or 26-connected
without corner cutting. Colony run k of a map uses seed ``seed0 + k``.
"""

from __future__ import annotations

import argparse
import gc
import math
from pathlib import Path
import sys
import time
import traceback
from typing import List

import _machine as mc
import _planning as pl
import _tables as tb
import numpy as np

from pfaco_ros.core.errors import PlanningError
from pfaco_ros.core.movingai import load_any, load_scenarios
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.settings import PRESETS
from pfaco_ros.core.warmup import warm_up

PLANNER_NAMES = {'pfaco': 'PFACO', 'aco': 'ACO', 'astar': 'A*'}


def parse_args(argv=None) -> argparse.Namespace:
    p = tb.bench_parser(__doc__, argparse.RawDescriptionHelpFormatter)
    p.add_argument('--data-dir', default=str(pl.MOVINGAI_DIR),
                   help='folder with 2d/ and 3d/ (default: %(default)s)')
    p.add_argument('--maps', nargs='*', default=None,
                   help='only maps whose file name contains one of these (default: all)')
    p.add_argument('--n2d', type=int, default=20, help='scenarios per 2D map (default 20)')
    p.add_argument('--n3d', type=int, default=10, help='scenarios per 3D map (default 10)')
    p.add_argument('--planners', default='pfaco',
                   help='comma list of colony planners: pfaco, aco (default: pfaco)')
    p.add_argument('--preset', choices=sorted(PRESETS), default='default',
                   help='PFACO settings preset (default: Settings()); ACO uses paper_aco')
    p.add_argument('--ants', type=int, default=None, help='ants per iteration (preset)')
    p.add_argument('--iterations', type=int, default=None, help='iterations (preset)')
    p.add_argument('--time-budget', type=float, default=None,
                   help='per-scenario colony time budget [s] (default: none)')
    p.add_argument('--seed0', type=int, default=0, help='first seed (default 0)')
    p.add_argument('--tolerance', type=float, default=1e-4,
                   help='A* vs published optimum tolerance (default 1e-4)')
    tb.add_output_arguments(p, out_md='docs/movingai_table.md',
                            quick='smoke run: 2 / 1 scenarios, 10 ants x 5 iterations, 2 s '
                            'budget')
    args = tb.output_targets(p.parse_args(argv))
    if tb.quick_caps(args, n2d=2, n3d=1):
        args.ants = args.ants or 10
        args.iterations = args.iterations or 5
        args.time_budget = args.time_budget or 2.0
    return args


def find_maps(data_dir: str, patterns) -> List[tuple]:
    """Return (map file, scenario file, dims) for every map, 2D first."""
    root = Path(data_dir)
    found = [(m, Path(str(m) + '.scen'), 2) for m in sorted((root / '2d').glob('*.map'))]
    found += [(m, Path(str(m) + '.3dscen'), 3) for m in sorted((root / '3d').glob('*.3dmap'))]
    found = [f for f in found if f[1].exists()]
    if patterns:
        found = [f for f in found if any(p in f[0].name for p in patterns)]
    return found


def colony_settings(args, planner: str):
    s = PRESETS['paper_aco'] if planner == 'aco' else PRESETS[args.preset]
    changes = {k: v for k, v in (('ants', args.ants), ('iterations', args.iterations))
               if v is not None}
    return s.replace(**changes)


def run_map(map_file, scen_file, dims, args, planners, bar) -> dict:
    """Run A* and the colony planners on the selected scenarios of one map."""
    t0 = time.perf_counter()
    world = load_any(str(map_file))
    P = Planner(world)
    prep = time.perf_counter() - t0
    count = args.n2d if dims == 2 else args.n3d
    chosen = pl.select_scenarios(load_scenarios(str(scen_file)), count)
    rows = []
    for k, sc in enumerate(chosen):
        start = np.asarray(sc.start, dtype=float)
        goal = np.asarray(sc.goal, dtype=float)
        row = {'index': k, 'bucket': sc.bucket, 'start': sc.start, 'goal': sc.goal,
               'optimal': sc.optimal}
        bar.set_postfix_str(f'{map_file.name} #{k} A*')
        try:
            r = P.plan(start, goal, planner='astar')
            row['astar'] = {'length': r.cell_length, 'time': r.planning_time, 'error': None}
        except PlanningError as exc:
            row['astar'] = {'length': float('nan'), 'time': float('nan'),
                            'error': f'{type(exc).__name__}: {exc}'}
        row['astar_ok'] = bool(abs(row['astar']['length'] - sc.optimal) <= args.tolerance)
        for planner in planners:
            bar.set_postfix_str(f'{map_file.name} #{k} {PLANNER_NAMES[planner]}')
            settings = colony_settings(args, planner)
            try:
                r = P.plan(start, goal, planner=planner, settings=settings,
                           seed=args.seed0 + k, time_budget=args.time_budget)
                row[planner] = {'length': r.cell_length, 'time': r.planning_time,
                                'colony': pl.colony_time(r), 'iterations': r.iterations,
                                'stopped_by': r.stopped_by, 'error': None}
            except Exception as exc:  # noqa: B902 -- a crash is a result here, not an abort
                kind = '' if isinstance(exc, PlanningError) else 'CRASH '
                row[planner] = {'length': float('nan'), 'time': float('nan'),
                                'colony': float('nan'), 'iterations': 0, 'stopped_by': None,
                                'error': f'{kind}{type(exc).__name__}: {exc}'}
                if kind:
                    row[planner]['traceback'] = traceback.format_exc()
            opt = sc.optimal
            length = row[planner]['length']
            row[planner]['ratio'] = (length / opt if opt > 0 else
                                     (1.0 if length == 0 else float('inf'))) \
                if math.isfinite(length) else float('nan')
        rows.append(row)
        bar.update()
    info = {'map': map_file.name, 'dims': dims, 'shape': world.shape,
            'free': world.free_count, 'prep': prep, 'rows': rows}
    del P, world
    gc.collect()
    return info


def summary_table(results, planners, args) -> tb.Table:
    t = tb.Table(['map', 'size', 'free cells', 'planner', 'scenarios', 'success',
                  'median length / optimal', 'max length / optimal', 'median time [s]',
                  'max time [s]'], title='Per map (length = cell-path length, time = planning '
                                         'time incl. field)')
    pooled = {p: [] for p in ['astar'] + planners}
    for res in results:
        rows = res['rows']
        size = 'x'.join(str(n) for n in res['shape'])
        a_len = [r['astar']['length'] / r['optimal'] if r['optimal'] > 0 else 1.0 for r in rows]
        ok = sum(r['astar_ok'] for r in rows)
        t.add(res['map'], size, res['free'], f'A* (= optimal: {ok}/{len(rows)})', len(rows),
              f'{sum(r["astar"]["error"] is None for r in rows)}/{len(rows)}',
              tb.fmt(tb.median(a_len), 4), tb.fmt(max(tb.finite(a_len), default=float('nan')), 4),
              tb.fmt(tb.median([r['astar']['time'] for r in rows]), 4),
              tb.fmt(max(tb.finite([r['astar']['time'] for r in rows]), default=float('nan')),
                     4))
        pooled['astar'].extend(rows)
        for p in planners:
            succ = sum(r[p]['error'] is None for r in rows)
            ratios = [r[p]['ratio'] for r in rows]
            times = [r[p]['time'] for r in rows]
            t.add('', '', '', PLANNER_NAMES[p], len(rows), f'{succ}/{len(rows)}',
                  tb.fmt(tb.median(ratios), 4),
                  tb.fmt(max(tb.finite(ratios), default=float('nan')), 4),
                  tb.fmt(tb.median(times), 3),
                  tb.fmt(max(tb.finite(times), default=float('nan')), 3))
            pooled[p].extend(rows)
    for p in planners:
        rows = pooled[p]
        ratios = [r[p]['ratio'] for r in rows]
        succ = sum(r[p]['error'] is None for r in rows)
        t.add('all maps', '', '', PLANNER_NAMES[p], len(rows), f'{succ}/{len(rows)}',
              tb.fmt(tb.median(ratios), 4),
              tb.fmt(max(tb.finite(ratios), default=float('nan')), 4),
              tb.fmt(tb.median([r[p]['time'] for r in rows]), 3),
              tb.fmt(max(tb.finite([r[p]['time'] for r in rows]), default=float('nan')), 3))
    t.note('Target (issue 3): PFACO 100% success and median length / optimal ≤ 1.05.')
    return t


def detail_table(results, planners) -> tb.Table:
    heads = ['map', '#', 'bucket', 'start', 'goal', 'optimal', 'A*']
    for p in planners:
        heads += [f'{PLANNER_NAMES[p]} length', f'{PLANNER_NAMES[p]} ratio',
                  f'{PLANNER_NAMES[p]} time [s]', f'{PLANNER_NAMES[p]} iterations']
    t = tb.Table(heads, title='Every scenario')
    for res in results:
        for r in res['rows']:
            cells = [res['map'], r['index'], r['bucket'], str(tuple(r['start'])),
                     str(tuple(r['goal'])), f'{r["optimal"]:.4f}',
                     'ok' if r['astar_ok'] else f'MISMATCH {r["astar"]["length"]:.6f}']
            for p in planners:
                d = r[p]
                if d['error']:
                    cells += [d['error'][:60], '—', '—', '—']
                else:
                    stop = f' ({d["stopped_by"]})' if d['stopped_by'] else ''
                    cells += [f'{d["length"]:.4f}', f'{d["ratio"]:.4f}', f'{d["time"]:.3f}',
                              f'{d["iterations"]}{stop}']
            t.add(*cells)
    return t


def main(argv=None) -> int:
    args = parse_args(argv)
    planners = [p for p in args.planners.split(',') if p]
    for p in planners:
        if p not in ('pfaco', 'aco'):
            raise SystemExit(f'unknown planner {p!r}: choose pfaco and/or aco')
    maps = find_maps(args.data_dir, args.maps)
    if not maps:
        raise SystemExit(f'no Moving AI maps found under {args.data_dir}')
    total = sum(args.n2d if d == 2 else args.n3d for _, _, d in maps)
    # Compile the kernels first, so the first timed scenario is fair.
    warm_up()
    print(f'{len(maps)} maps, {total} scenarios; planners A* + {", ".join(planners)}; '
          + '; '.join(f'{PLANNER_NAMES[p]}: {pl.settings_diff(colony_settings(args, p))}'
                      for p in planners)
          + (f'; time budget {args.time_budget} s' if args.time_budget else ''))
    bar = tb.progress(total=total, desc='scenarios')
    results = []
    for map_file, scen_file, dims in maps:
        results.append(run_map(map_file, scen_file, dims, args, planners, bar))
    bar.close()
    summary = summary_table(results, planners, args)
    detail = detail_table(results, planners)
    print(summary.text())
    mismatches = [(res['map'], r) for res in results for r in res['rows'] if not r['astar_ok']]
    crashes = [(res['map'], r, p) for res in results for r in res['rows'] for p in planners
               if r[p].get('traceback')]
    for name, r, p in crashes:
        print(f'{PLANNER_NAMES[p]} CRASHED on {name} #{r["index"]} {r["start"]}->{r["goal"]}:\n'
              f'{r[p]["traceback"]}')
    for name, r in mismatches:
        print(f'A* MISMATCH {name} #{r["index"]} {r["start"]}->{r["goal"]}: '
              f'{r["astar"]["length"]!r} vs optimal {r["optimal"]!r} '
              f'({r["astar"]["error"] or "length differs"})')
    if args.out_md:
        sets = '\n'.join(f'- {PLANNER_NAMES[p]}: `{pl.settings_summary(colony_settings(args, p))}`'
                         for p in planners)
        prep = tb.Table(['map', 'size', 'free cells', 'load + Planner(world) [s]'],
                        title='Preparation')
        for res in results:
            prep.add(res['map'], 'x'.join(str(n) for n in res['shape']), res['free'],
                     f'{res["prep"]:.3f}')
        sections = [
            f'Scenarios: {args.n2d} per 2D map, {args.n3d} per 3D map, spread evenly over the '
            'difficulty buckets (first unused scenario of each chosen bucket). Lengths are '
            'cell-path lengths in cells; the optimum is the published one. Time budget per '
            f'colony run: {args.time_budget or "none"}. Seeds: seed0 + scenario index '
            f'(seed0 = {args.seed0}).',
            summary.markdown(2), prep.markdown(2), '## Settings\n\n' + sets,
            '<details><summary>Every scenario</summary>\n\n' + detail.markdown(2)
            + '\n\n</details>']
        mc.write_report(args.out_md, 'Moving AI benchmark (generated)', '', sections)
    if mismatches:
        print(f'FAILED: A* differs from the published optimum in {len(mismatches)} scenarios')
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
