#!/usr/bin/env python3
"""Memory and first-plan time on a Moving AI 3D map of ~7 x 10^7 voxels (issue 10, target 3).

The shared data has only Simple and Complex (7.8e6 voxels); the maps users plan on
(Warframe's) have 6-7e7. The bench input is Complex scaled by ``--scale`` per axis
(default 2: 492 x 308 x 410 = 6.2e7 voxels), every voxel a block of scale^3 voxels,
written as a ``.3dmap`` file (generated here, not committed: ``--cache``) and read
back with the CLI's loader. Its scenarios are Complex's (``--scenarios``, spread over
the buckets), the ends scaled. The reference length is our A* on the same graph: the
published optimum scaled is only an upper bound of the fine grid's optimum (finer
moves can cut a corner the coarse grid could not), shown for information.

Each method runs in its own forked child, so its peak resident memory is its own:
A*, then PFACO with every ``--presets``. Per child: load, the stages of
``Planner(world)`` (graph, components, collision checker), the potential field, the
first plan (field included), then the other scenarios; per plan the cell-path length
over A*'s. Plans have the node's budget (``max_planning_time`` 10 s), no smoothing
(Moving AI lengths are of cell paths).

Usage (from the repository root)::

    PYTHONPATH=. python3 bench/large3d.py                  # scale 2, 10 scenarios
    PYTHONPATH=. python3 bench/large3d.py --quick          # scale 1 (Complex), 3 scenarios
    PYTHONPATH=. python3 bench/large3d.py --cli            # also the CLI, --max-cells
    PYTHONPATH=. python3 bench/large3d.py --voxels 70000000 --scenarios 4   # 7e7 voxels

Writes ``--out-md`` (default docs/performance_large3d.md) with the machine described.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import List

import _machine as mc
import _planning as pl
import _tables as tb
import numpy as np
from pfaco_ros.core.movingai import load_any, load_scenarios
from pfaco_ros.core.pages import small_pages
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.settings import PRESETS
from pfaco_ros.core.warmup import warm_up

#: The node's default plan budget (parameter max_planning_time) [s].
NODE_BUDGET = 10.0
#: Targets of issue 10, target 3: peak RSS [MiB], first plan [s], median ratio [-].
TARGETS = (2048.0, 5.0, 1.01)
COMPLEX = pl.MOVINGAI_DIR / '3d' / 'Complex.3dmap'


def parse_args(argv=None) -> argparse.Namespace:
    p = tb.bench_parser(__doc__, argparse.RawDescriptionHelpFormatter)
    p.add_argument('--scale', type=int, default=2, help='voxels per Complex voxel and axis')
    p.add_argument('--scenarios', type=int, default=10, help='Complex scenarios, scaled')
    p.add_argument('--voxels', type=int, default=0,
                   help='extend the map along x with free voxels to at least N voxels '
                        '(e.g. 70000000, the largest maps of issue 10)')
    p.add_argument('--presets', default='default,paper_pfaco')
    p.add_argument('--cache', default=os.path.join(tempfile.gettempdir(), 'pfaco_large3d'),
                   help='folder of the generated map (kept between runs)')
    p.add_argument('--cli', action='store_true',
                   help='also plan the first scenario with the installed `pfaco_plan --map '
                        '... --max-cells N` (and once with the default limit)')
    p.add_argument('--huge-pages', action='store_true',
                   help="keep numpy's transparent huge pages (the executables turn them off)")
    tb.add_output_arguments(p, out_md='docs/performance_large3d.md',
                            quick='scale 1 (Complex itself), 3 scenarios')
    args = tb.output_targets(p.parse_args(argv))
    args.presets = [x for x in args.presets.split(',') if x]
    if args.quick:
        args.scale, args.scenarios = 1, 3
    return args


# ------------------------------------------------------------------- the map
def scaled_map(scale: int, folder: str, voxels: int = 0) -> str:
    """Write Complex scaled by ``scale`` per axis as a .3dmap file; return its path.

    With ``voxels``, axis 0 is extended with free voxels to at least that many in all.
    """
    base = load_any(str(COMPLEX))
    size = np.asarray(base.shape) * scale
    size[0] = max(size[0], -(-voxels // int(size[1] * size[2])))
    path = Path(folder) / f'Complex_x{scale}_{size[0]}.3dmap'
    if path.exists():
        return str(path)
    Path(folder).mkdir(parents=True, exist_ok=True)
    blocked = np.argwhere(base.raw)
    offsets = np.argwhere(np.ones((scale,) * 3, dtype=bool))
    fine = (blocked[:, None, :] * scale + offsets[None]).reshape(-1, 3)
    tmp = path.with_suffix('.tmp')
    with open(tmp, 'w', encoding='ascii') as stream:
        stream.write('voxel {} {} {}\n'.format(*size))
        np.savetxt(stream, fine, fmt='%d')
    tmp.rename(path)
    return str(path)


def scaled_scenarios(scale: int, n: int) -> list:
    """Return (start, goal, published optimum x scale) of ``n`` Complex scenarios, scaled."""
    scen = pl.select_scenarios(load_scenarios(str(COMPLEX) + '.3dscen'), n)
    return [(tuple(scale * v for v in s.start), tuple(scale * v for v in s.goal),
             scale * s.optimal) for s in scen]


# ------------------------------------------------------------------ children
def measure(path: str, method: str, scenarios: list, reference: List[float]) -> dict:
    """In a fresh child: load, prepare, field, first plan, the rest; times and memory."""
    settings = PRESETS['default'] if method == 'astar' else PRESETS[method]
    warm_up((settings.algorithm,), settings=settings)
    mc.reset_peak_rss()
    base = mc.rss_bytes('VmRSS')
    out = {'method': method, 'base_mib': base / 2 ** 20}
    t0 = time.perf_counter()
    world = load_any(path, max_cells=10 ** 9)
    out['load'] = time.perf_counter() - t0
    out['peak_load_mib'] = mc.rss_bytes('VmHWM') / 2 ** 20
    t1 = time.perf_counter()
    planner = Planner(world)
    out['prepare'] = time.perf_counter() - t1
    out['stages'] = dict(getattr(planner, 'setup_stages', {}))
    out['rss_prepared_mib'] = mc.rss_bytes('VmRSS') / 2 ** 20
    out['peak_prepared_mib'] = mc.rss_bytes('VmHWM') / 2 ** 20
    out['voxels'] = world.size
    out['shape'] = world.shape
    plans = []
    for k, (s, g, _) in enumerate(scenarios):
        a, b = world.point_of(s), world.point_of(g)
        t2 = time.perf_counter()
        if method == 'astar':
            r = planner.plan(a, b, planner='astar', time_budget=NODE_BUDGET)
        else:
            if k == 0:
                planner.repulsion(settings)          # the field, timed on its own
                out['field'] = time.perf_counter() - t2
            r = planner.plan(a, b, planner=settings.algorithm, settings=settings, seed=k,
                             time_budget=NODE_BUDGET)
        dt = time.perf_counter() - t2
        if k == 0:
            out['first'] = dt
            out['peak_first_mib'] = mc.rss_bytes('VmHWM') / 2 ** 20
        plans.append(dict(time=dt, length=r.cell_length, stop=r.stopped_by,
                          iterations=r.iterations))
        del r           # its warm start holds a pheromone per cell: one plan's memory
    out['plans'] = plans
    out['peak_mib'] = mc.rss_bytes('VmHWM') / 2 ** 20
    if reference:
        out['ratios'] = [p['length'] / ref for p, ref in zip(plans, reference)]
    return out


def cli_run(path: str, scenario, max_cells) -> dict:
    """Plan one scenario with the CLI in a new process; return its JSON and peak memory."""
    # The installed executable, as a user runs it: `python3 -m pfaco_ros.plan` from the
    # repository root imports the source tree instead, whose numba cache `make build` does
    # not fill (its first run compiled the kernels: 15.4 s for a refusal, 0.85 s after).
    from soak import installed_executable
    cmd = [installed_executable('pfaco_plan'), '--map', path, '--json',
           '--start', *map(str, scenario[0]), '--goal', *map(str, scenario[1])]
    if max_cells is not None:
        cmd += ['--max-cells', str(max_cells)]
    t0 = time.perf_counter()
    proc = subprocess.run(['/usr/bin/time', '-f', 'MAXRSS %M'] + cmd, capture_output=True,
                          text=True, timeout=300, check=False)
    wall = time.perf_counter() - t0
    peak = [ln for ln in proc.stderr.splitlines() if ln.startswith('MAXRSS')]
    try:
        doc = json.loads(proc.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        doc = {'success': False, 'error': 'NO_JSON', 'message': proc.stderr[-300:]}
    return {'cmd': ' '.join(['pfaco_plan'] + cmd[1:]), 'rc': proc.returncode, 'wall': wall,
            'json': doc,
            'peak_mib': int(peak[-1].split()[1]) / 1024 if peak else float('nan')}


# -------------------------------------------------------------------- tables
def result_table(results: List[dict], title: str) -> tb.Table:
    t = tb.Table(['method', 'voxels', 'load [s]', 'prepare [s] (graph / components / '
                  'checker)', 'field [s]', 'first plan [s]', 'first incl. load [s]',
                  'peak RSS [MiB]', 'RSS at start / prepared [MiB]', 'plan median / max [s]',
                  'ratio median', 'ratio max', 'cut short'], title=title)
    for r in results:
        st = r['stages']
        stages = ' / '.join(tb.fmt(st.get(k), 2) for k in ('graph', 'components', 'checker'))
        times = [p['time'] for p in r['plans']]
        ratios = r.get('ratios', [1.0] * len(times))
        t.add(r['method'], f'{r["voxels"]:.3g}', tb.fmt(r['load'], 2),
              f'{tb.fmt(r["prepare"], 2)} ({stages})', tb.fmt(r.get('field'), 2),
              tb.fmt(r['first'], 2), tb.fmt(r['load'] + r['prepare'] + r['first'], 2),
              f'{r["peak_mib"]:.0f}', f'{r["base_mib"]:.0f} / {r["rss_prepared_mib"]:.0f}',
              f'{tb.median(times):.2f} / {max(times):.2f}',
              tb.fmt(float(np.median(ratios)), 4), tb.fmt(float(np.max(ratios)), 4),
              sum(p['stop'] is not None for p in r['plans']))
    peak, first, ratio = TARGETS
    t.note(f'Targets (issue 10, target 3): peak RSS <= {peak:.0f} MiB, first plan (field '
           f'included) <= {first} s, ratio median <= {ratio}. Ratio: cell-path length over '
           "our A*'s on the same graph. Peak RSS is the child's whole process (Python, numpy, "
           'numba, the kernels) from its start, not only the planner.')
    return t


def main(argv=None) -> int:
    args = parse_args(argv)
    if not args.huge_pages:
        small_pages()                 # as pfaco_plan and planner_node do
    load = os.getloadavg()
    print(f'kernels compiled or loaded in {warm_up():.2f} s; load average '
          f'{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}')
    t_gen = time.perf_counter()
    path = (scaled_map(args.scale, args.cache, args.voxels)
            if args.scale > 1 or args.voxels else str(COMPLEX))
    print(f'map {path} ({time.perf_counter() - t_gen:.1f} s)')
    scen = scaled_scenarios(args.scale, args.scenarios)
    results: List[dict] = []
    astar = mc.run_in_child(measure, path, 'astar', scen, [], timeout=1800)
    reference = [p['length'] for p in astar['plans']]
    astar['ratios'] = [1.0] * len(reference)
    results.append(astar)
    published = [ref / s[2] for ref, s in zip(reference, scen)]
    print(f'astar: first {astar["first"]:.2f} s, peak {astar["peak_mib"]:.0f} MiB; '
          f'A* / published x{args.scale}: min {min(published):.4f} max {max(published):.4f}')
    for name in args.presets:
        r = mc.run_in_child(measure, path, name, scen, reference, timeout=1800)
        print(f'{name}: first {r["first"]:.2f} s, peak {r["peak_mib"]:.0f} MiB, ratio median '
              f'{np.median(r["ratios"]):.4f}')
        results.append(r)
    shape = 'x'.join(map(str, results[0]['shape']))
    tab = result_table(results, f'Complex x{args.scale}: {shape} voxels, '
                                f'{len(scen)} scenarios')
    tab.note(f'Our A* over the published optimum x{args.scale}: {min(published):.4f}-'
             f'{max(published):.4f} (the scaled optimum bounds the fine one from above).')
    tab.note(f'Load average (1, 5, 15 min) at start: {load[0]:.2f}, {load[1]:.2f}, '
             f'{load[2]:.2f}; the machine was shared with other jobs.')
    print('\n' + tab.text())
    sections = [tab.markdown(3)]
    if args.cli:
        cli = tb.Table(['command', 'exit', 'wall [s]', 'peak RSS [MiB]', 'result'],
                       title='The CLI on the same map')
        for limit in (None, int(results[0]['voxels'])):
            c = cli_run(path, scen[0], limit)
            doc = c['json']
            what = (f"length {doc['cell_length']:.3f}, setup_s (load + prepare) "
                    f"{doc['setup_s']:.2f}, time_s {doc['time_s']:.2f}"
                    if doc.get('success') else f"{doc.get('error')}: {doc.get('message')}")
            cli.add(f'`{c["cmd"]}`', c['rc'], tb.fmt(c['wall'], 2), f'{c["peak_mib"]:.0f}',
                    what)
        print('\n' + cli.text())
        sections.append(cli.markdown(3))
    if args.out_md:
        mc.write_report(args.out_md, 'A Moving AI 3D map of ~7e7 voxels (generated)',
                        'Presets: ' + '; '.join(f'{p}: {pl.settings_diff(PRESETS[p])}'
                                                for p in args.presets) + '.', sections)
    return 0


if __name__ == '__main__':
    sys.exit(main())
