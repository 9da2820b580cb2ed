#!/usr/bin/env python3
"""Speed and route quality on real maps (issue 10): PFACO vs the grid optimum (A*).

Maps (``--maps``, default all):

* ``depot``, ``tb3_sandbox``: Nav2's map_server maps (test/data/nav2), 2D,
  ``robot_radius`` 0.2 m; pairs of mutually reachable known-free cells >= 5 m apart.
* ``warehouse``: a synthetic 1000 x 1700-cell warehouse at 0.03 m (racks, aisles, cross
  aisles, pillars; :func:`warehouse_grid`), the same rules.
* ``geb079``: the OctoMap scan of a building corridor (test/data/octomap), its
  occupied leaves sent as a cloud of 0.08 m cell centres through
  ``conversions.cloud_to_world`` (the node's path), ``robot_radius`` 0.25 m; pairs of
  observed-free cells > 10 m apart.
* ``simple``, ``complex``: Moving AI 3D maps (test/data/movingai/3d) with their
  scenarios' published optima.

Per map and method (PFACO with the default and the paper presets, A* for reference):
success, median / max plan wall time (``Planner.plan``, node defaults: smoothing on,
``max_planning_time`` 10 s), median / max ratio of the smoothed and of the raw grid
length to the grid optimum (A* on the same graph, endpoints joined the same way).

With ``--node`` the installed ``planner_node`` (its defaults) answers the same pairs on
``plan_path``, timed from outside, from the call to the response, the returned path's
length over the same optimum: on the 2D maps with ``world_file:=`` the map; on geb079
with the cloud published once on ``obstacles`` by a reliable publisher (the node's
bounds and resolution those of the scan, ``robot_radius:=0.25``), once with
``smooth:=true`` and once with ``smooth:=false`` (the grid path).

Usage (from the repository root)::

    python3 bench/realmaps.py                 # everything (minutes)
    python3 bench/realmaps.py --maps geb079,depot,tb3_sandbox,warehouse --node --domain 161
    python3 bench/realmaps.py --quick         # 4 pairs per map, the small maps
    python3 bench/realmaps.py --maps depot,warehouse --pairs 20
    python3 bench/realmaps.py --maps depot,tb3_sandbox,warehouse --seeds 6
                                              # route sweep: 6 seeds per pair, no file

Writes ``--out-md`` (default docs/performance_realmaps.md) with the machine described.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
import tempfile
import time
from typing import Dict, List, Tuple

import _machine as mc
import _planning as pl
import _tables as tb
import numpy as np
from pfaco_ros.core.errors import PlanningError
from pfaco_ros.core.movingai import load_any, load_scenarios
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.polyline import path_length
from pfaco_ros.core.settings import PRESETS
from pfaco_ros.core.warmup import warm_up
from pfaco_ros.core.world import load_world_file, World
from scipy import ndimage

#: The repository's copies of the shared benchmarks (same layout: nav2/, octomap/, movingai/).
DATA = mc.REPO / 'test' / 'data'
MAPS = ('depot', 'tb3_sandbox', 'warehouse', 'geb079', 'simple', 'complex')
#: robot_radius of the 2D maps [m] (issue 10: a small robot on a Nav2 map).
ROBOT_RADIUS_2D = 0.2
#: robot_radius on the OctoMap geb079 [m] (issue 10: a small UAV in a corridor).
OCTOMAP_RADIUS = 0.25
#: The node's default plan budget (parameter max_planning_time) [s].
NODE_BUDGET = 10.0
#: Targets of issue 10 per map kind: median / max wall time [s], smoothed max ratio,
#: raw median and max ratio.
TARGETS = {'2d': (0.25, 1.0, 1.03, 1.01, 1.05), 'octomap': (0.5, 2.0, 1.03, 1.01, 1.05),
           'movingai': (None, 5.0, None, 1.01, None)}


def parse_args(argv=None) -> argparse.Namespace:
    p = tb.bench_parser(__doc__, argparse.RawDescriptionHelpFormatter)
    p.add_argument('--maps', default=','.join(MAPS), help='comma list of %s' % ', '.join(MAPS))
    p.add_argument('--pairs', type=int, default=20, help='pairs per 2D map (default 20)')
    p.add_argument('--octomap-pairs', type=int, default=10)
    p.add_argument('--scenarios', type=int, default=10, help='Moving AI scenarios per map')
    p.add_argument('--presets', default='default,paper_pfaco')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--seeds', type=int, default=0,
                   help='route sweep instead of the tables: every pair with N seeds '
                        '(PFACO default, smoothing off), per map the median and max of '
                        'grid / opt and the runs over the grid target, each named')
    p.add_argument('--data', default=str(DATA),
                   help='benchmark folder (default: test/data, the copies in this repository)')
    tb.add_output_arguments(p, out_md='docs/performance_realmaps.md',
                            quick='4 pairs per map, small maps only')
    p.add_argument('--node', action='store_true',
                   help='also time plan_path through the installed node: on the 2D maps '
                        'with world_file:=the map, robot_radius:=0.2; on geb079 with the '
                        'cloud published once on obstacles, robot_radius:=0.25, smooth:=true '
                        'and false (needs `make build` and install/setup.bash sourced)')
    p.add_argument('--domain', type=int, default=None,
                   help='ROS_DOMAIN_ID of the --node runs (default 200 + pid %% 30)')
    args = p.parse_args(argv)
    if args.seeds > 0 and args.out_md is None:
        args.out_md = ''                  # a sweep writes no tables unless asked to
    args = tb.output_targets(args)
    args.maps = [m for m in args.maps.split(',') if m]
    for m in args.maps:
        if m not in MAPS:
            p.error(f'unknown map {m!r}; choose from {", ".join(MAPS)}')
    args.presets = [x for x in args.presets.split(',') if x]
    if args.quick:
        args.pairs = args.octomap_pairs = args.scenarios = 4
        args.maps = [m for m in args.maps if m != 'complex']
    return args


# ------------------------------------------------------------------ loading
def _map_server(yaml_path: str, robot_radius: float) -> Tuple[World, np.ndarray]:
    """Load a map_server map as the node does (unknown planned through) and its free cells."""
    world = load_world_file(yaml_path, robot_radius=robot_radius)
    known = load_world_file(yaml_path, allow_unknown=False)      # unknown = obstacle
    return world, ~known.raw


def warehouse_grid(seed: int = 0, shape=(1000, 1700)) -> np.ndarray:
    """Return a synthetic warehouse at 0.03 m: walls, rack rows, aisles, cross aisles, pillars.

    Racks run along y, 1.2 m deep, in back-to-back pairs; aisles 1.5-2.1 m wide;
    cross aisles at both ends and two in between; a few pallets in the aisles.
    True = obstacle, shape (nx, ny).
    """
    rng = np.random.default_rng(seed)
    nx, ny = shape
    occ = np.zeros(shape, dtype=bool)
    occ[:4, :] = occ[-4:, :] = occ[:, :4] = occ[:, -4:] = True
    rack = 40                                       # 1.2 m
    cross = sorted([70, ny - 70 - 90] + list(rng.choice(np.arange(400, ny - 400), 2,
                                                        replace=False)))
    x = 80
    while x + 2 * rack < nx - 80:
        aisle = int(rng.integers(50, 71))            # 1.5-2.1 m
        occ[x:x + 2 * rack, 160:ny - 160] = True
        for c in cross[1:-1]:
            occ[x:x + 2 * rack, c:c + 90] = False    # cross aisles, 2.7 m
        x += 2 * rack + aisle
    for _ in range(12):                              # pallets in the aisles, 0.9 m
        px, py = int(rng.integers(80, nx - 110)), int(rng.integers(160, ny - 190))
        occ[px:px + 30, py:py + 30] = True
    for px in range(100, nx - 100, 300):             # pillars along the end aisles
        for py in (100, ny - 110):
            occ[px:px + 12, py:py + 12] = True
    return occ


def warehouse_files(folder: str) -> str:
    """Write the warehouse as a map_server map (PGM + YAML) into ``folder``; return the YAML."""
    from PIL import Image

    occ = warehouse_grid()
    img = np.where(occ.T[::-1], 0, 254).astype(np.uint8)     # row 0 at the top
    Image.fromarray(img).save(str(Path(folder) / 'warehouse.pgm'))
    path = Path(folder) / 'warehouse.yaml'
    path.write_text('image: warehouse.pgm\nmode: trinary\nresolution: 0.03\n'
                    'origin: [0.0, 0.0, 0]\nnegate: 0\noccupied_thresh: 0.65\n'
                    'free_thresh: 0.25\n', encoding='utf-8')
    return str(path)


def _octomap(path: str, robot_radius: float):
    """geb079 through the node's cloud path: occupied voxel centres as a PointCloud2.

    The file is read by the core's OctoMap loader (0.08 m voxels, the tree's); its
    occupied voxels' centres become the cloud that ``conversions.cloud_to_world``
    turns into the world, with unknown space free (a cloud says only what is
    occupied). Returns the world, the observed-free voxels and the cloud.
    """
    from pfaco_ros import conversions as conv

    scan = load_world_file(path, allow_unknown_3d=True)
    closed = load_world_file(path, allow_unknown_3d=False)     # unknown = obstacle
    pts = scan.points_of(np.argwhere(scan.raw))
    cloud = _cloud_msg(pts)
    world, _ = conv.cloud_to_world(cloud, bounds_min=scan.origin, bounds_max=scan.upper,
                                   resolution=scan.resolution, robot_radius=robot_radius)
    return world, ~closed.raw, cloud


def _cloud_msg(points: np.ndarray):
    """Return a PointCloud2 of float32 x, y, z in frame 'map'."""
    from sensor_msgs.msg import PointCloud2, PointField

    pts = np.ascontiguousarray(points, dtype=np.float32)
    msg = PointCloud2()
    msg.header.frame_id = 'map'
    msg.height, msg.width = 1, len(pts)
    msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, n in enumerate('xyz')]
    msg.is_bigendian, msg.point_step, msg.row_step = False, 12, 12 * len(pts)
    msg.is_dense = True
    msg.data = pts.tobytes()
    return msg


# -------------------------------------------------------------------- pairs
def free_pairs(planner: Planner, candidates: np.ndarray, n: int, min_dist: float,
               rng) -> List[Tuple[np.ndarray, np.ndarray]]:
    """``n`` random pairs of cell centres: free, in one component, > ``min_dist`` apart.

    Both ends also lie in ``candidates`` (known free) and in the largest component.
    """
    w = planner.world
    ok = candidates & ~w.occupied & (planner.labels > 0)
    sizes = np.bincount(planner.labels[ok])
    sizes[0] = 0
    cells = np.argwhere(ok & (planner.labels == int(np.argmax(sizes))))
    pairs = []
    for _ in range(200 * n):
        if len(pairs) == n:
            break
        a, b = cells[rng.integers(len(cells), size=2)]
        pa, pb = w.point_of(a), w.point_of(b)
        if np.linalg.norm(pb - pa) <= min_dist:
            continue
        try:
            planner.snap(pa, is_goal=False)
            planner.snap(pb, is_goal=True)
        except PlanningError:
            continue
        pairs.append((pa, pb))
    return pairs


# ------------------------------------------------------------------ running
def sweep_pairs(planner: Planner, pairs, seeds: int, seed: int, limit: float) -> tb.Table:
    """Plan every pair with ``seeds`` seeds (PFACO default, not smoothed): grid / opt.

    Pair k's seeds are ``seed + k + 1000 s``, s < ``seeds`` (s = 0: the tables' own
    seed). Returns a one-row table (runs, median, max, runs over ``limit``) whose note
    names every run over ``limit`` (pair, its ends, seed, ratio) and every invalid path.
    """
    ratios, bad = [], []
    bar = tb.progress(total=len(pairs) * seeds, desc=planner.world.name)
    for k, (a, b) in enumerate(pairs):
        opt = planner.plan(a, b, planner='astar').grid_length
        for s in range(seeds):
            r = planner.plan(a, b, settings=PRESETS['default'], seed=seed + k + 1000 * s,
                             time_budget=NODE_BUDGET)
            ratio = r.grid_length / opt
            if not planner.checker.path_free(r.grid_path):
                ratio = np.inf                     # counted, and named, as over the limit
            ratios.append(ratio)
            if ratio > limit:
                bad.append(f'pair {k} {np.round(a, 2).tolist()} -> {np.round(b, 2).tolist()} '
                           f'seed {seed + k + 1000 * s}: {ratio:.4f}')
            bar.update()
    bar.close()
    t = tb.Table(['runs', 'grid / opt median', 'grid / opt max', f'runs > {limit}'],
                 title=f'{planner.world.name}: {len(pairs)} pairs x {seeds} seeds, '
                       'PFACO default, smoothing off')
    t.add(len(ratios), tb.fmt(float(np.median(ratios)), 4), tb.fmt(float(np.max(ratios)), 4),
          len(bad))
    t.note('Over the limit (inf: an invalid path): ' + ('; '.join(bad) or 'none') + '.')
    return t


def run_pairs(planner: Planner, pairs, presets, seed: int) -> Dict[str, list]:
    """Plan every pair with A* and each preset; return per-method records."""
    out: Dict[str, list] = {'astar': []}
    out.update({p: [] for p in presets})
    bar = tb.progress(total=len(pairs) * (1 + len(presets)), desc=planner.world.name)
    for k, (a, b) in enumerate(pairs):
        ref = planner.plan(a, b, planner='astar', smooth=True, time_budget=NODE_BUDGET)
        opt = ref.grid_length
        out['astar'].append(dict(ok=True, time=ref.planning_time, smooth=ref.length / opt,
                                 raw=1.0, stop=ref.stopped_by, opt=opt))
        bar.update()
        for name in presets:
            settings = PRESETS[name]
            t0 = time.perf_counter()
            try:
                r = planner.plan(a, b, planner=settings.algorithm, settings=settings,
                                 seed=seed + k, smooth=True, time_budget=NODE_BUDGET)
            except PlanningError as exc:
                out[name].append(dict(ok=False, time=time.perf_counter() - t0, smooth=np.nan,
                                      raw=np.nan, stop=type(exc).__name__))
            else:
                ok = bool(planner.checker.path_free(r.path))
                out[name].append(dict(ok=ok, time=time.perf_counter() - t0,
                                      smooth=r.length / opt, raw=r.grid_length / opt,
                                      stop=r.stopped_by))
            bar.update()
    bar.close()
    return out


def node_pairs(node_args: List[str], pairs, opts, args, cloud=None) -> list:
    """Time ``plan_path`` through the installed node, from outside; lengths over ``opts``.

    ``node_args`` are the node's parameters beside its defaults (PFACO default preset,
    budget 10 s); ``cloud``, a PointCloud2, is published once on ``obstacles`` by a
    reliable publisher (the node's QoS) once the node subscribes, and the calls wait
    for its world. One call before the timed ones prepares the world (the field, the
    grid test), as a node running for a while has; its time is the list's ``first``.
    Each record: wall time from the call to the response, the returned path's length
    over the pair's grid optimum (smoothed, or the grid path with ``smooth:=false``).
    ``args.domain`` is the ROS_DOMAIN_ID (default 200 + pid % 30). A pair without a
    plan counts as cut short, with the node's diagnostics errors printed.
    """
    import rclpy
    import soak

    domain = 200 + os.getpid() % 30 if args.domain is None else args.domain
    mc.loopback_dds(domain)
    node, ctx, client = soak.start_session(
        soak.node_executable(None), ['--ros-args', '-p', f'seed:={args.seed}'] + node_args,
        soak.Client, domain=domain)
    out = []
    smooth = '-p smooth:=false' not in ' '.join(node_args)
    try:
        if not client.client.wait_for_service(timeout_sec=60.0):
            raise SystemExit('plan_path did not appear within 60 s')
        if cloud is not None:
            _publish_once(client, cloud)
        # The world is loaded and prepared once a first plan succeeds: until then the
        # node answers at once with no plan (NoMapError), which is not a plan's time.
        deadline = time.monotonic() + 60.0
        while True:
            t0 = time.perf_counter()
            planned = _planned(client.call(pairs[0][0], pairs[0][1], 60.0))
            first = time.perf_counter() - t0
            if planned:
                break
            if time.monotonic() > deadline:
                raise SystemExit(f'the node planned nothing within 60 s: {client.errors[-3:]}')
            time.sleep(0.2)
        for (a, b), opt in zip(pairs, opts):
            seen = len(client.errors)
            t0 = time.perf_counter()
            path = client.call(a, b, 60.0)
            dt = time.perf_counter() - t0
            ok = _planned(path)
            why = None if ok else ('; '.join(client.errors[seen:]) or 'no plan')
            if why:
                print(f'node: no plan {a.tolist()} -> {b.tolist()}: {why}', file=sys.stderr)
            ratio = path_length(path) / opt if ok else np.nan
            out.append(dict(ok=ok, time=dt, smooth=ratio if smooth else np.nan,
                            raw=np.nan if smooth else ratio, stop=why, first=first))
    finally:
        client.close()
        rclpy.try_shutdown(context=ctx)
        node.stop()
    return out


def _publish_once(client, cloud) -> None:
    """Publish ``cloud`` once on ``obstacles`` (reliable, depth 1); wait for its world."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2

    pub = client.node.create_publisher(
        PointCloud2, '/obstacles', QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
    if not client.wait(lambda: pub.get_subscription_count() > 0, 60.0):
        raise SystemExit('the node did not subscribe to obstacles within 60 s')
    pub.publish(cloud)
    if not client.wait(lambda: bool(client.worlds), 120.0):
        raise SystemExit('the node prepared no world from the cloud within 120 s')


def _planned(path) -> bool:
    """Return True if ``plan_path`` answered with a plan (None: no answer in time)."""
    return path is not None and len(path) > 1


def run_movingai(name: str, args) -> Tuple[dict, dict]:
    """Plan Moving AI 3D scenarios: first plan (field included), ratio to the optimum."""
    path = pl.MOVINGAI_DIR / '3d' / f'{name.capitalize()}.3dmap'
    t0 = time.perf_counter()
    world = load_any(str(path))
    planner = Planner(world)
    prep = time.perf_counter() - t0
    scen = pl.select_scenarios(load_scenarios(str(path) + '.3dscen'), args.scenarios)
    out: Dict[str, list] = {'astar': []}
    out.update({p: [] for p in args.presets})
    first = {}
    for k, s in enumerate(scen):
        a, b = world.point_of(s.start), world.point_of(s.goal)
        opt = s.optimal * world.resolution
        r = planner.plan(a, b, planner='astar', time_budget=NODE_BUDGET)
        out['astar'].append(dict(ok=True, time=r.planning_time, smooth=np.nan,
                                 raw=r.cell_length / opt, stop=None))
        for name_p in args.presets:
            settings = PRESETS[name_p]
            r = planner.plan(a, b, planner=settings.algorithm, settings=settings, seed=k,
                             time_budget=NODE_BUDGET)
            first.setdefault(name_p, prep + r.planning_time)
            out[name_p].append(dict(ok=True, time=r.planning_time, smooth=np.nan,
                                    raw=r.cell_length / opt, stop=r.stopped_by))
    info = {'cells': world.size, 'prep': prep, 'first': first,
            'peak_mib': mc.rss_bytes('VmHWM') / 2 ** 20}
    return out, info


def _ratio(vals, fn) -> str:
    v = tb.finite(vals)
    return tb.fmt(float(fn(v)), 4) if v.size else '—'


def table(name: str, kind: str, world: World, records: Dict[str, list], extra: str = ''
          ) -> tb.Table:
    t_med, t_max, s_max, r_med, r_max = TARGETS[kind]
    t = tb.Table(['method', 'success', 'time median [s]', 'time max [s]', 'smoothed / opt '
                  'median', 'smoothed / opt max', 'grid / opt median', 'grid / opt max',
                  'cut short'],
                 title=f'{name}: {"x".join(map(str, world.shape))} cells at '
                       f'{world.resolution} m, robot_radius {world.robot_radius} m{extra}')
    for method, recs in records.items():
        if not recs:
            continue
        times = [r['time'] for r in recs]
        ok = sum(r['ok'] for r in recs)
        t.add(method, f'{ok}/{len(recs)}', tb.fmt(tb.median(times), 3),
              tb.fmt(max(times), 3), _ratio([r['smooth'] for r in recs], np.median),
              _ratio([r['smooth'] for r in recs], np.max),
              _ratio([r['raw'] for r in recs], np.median),
              _ratio([r['raw'] for r in recs], np.max),
              sum(r['stop'] is not None for r in recs))
    targets = [f'time median <= {t_med} s' if t_med else '', f'max <= {t_max} s',
               f'smoothed / opt <= {s_max}' if s_max else '',
               f'grid / opt median <= {r_med}' if r_med else '',
               f'max <= {r_max}' if r_max else '']
    t.note('Targets (issue 10, PFACO default): ' + ', '.join(x for x in targets if x) + '.')
    return t


def main(argv=None) -> int:
    args = parse_args(argv)
    print(f'kernels compiled or loaded in {warm_up():.2f} s')
    rng = np.random.default_rng(args.seed)
    tables: List[tb.Table] = []
    tmp = tempfile.mkdtemp(prefix='realmaps-')
    t_start = time.perf_counter()
    for name in args.maps:
        t0 = time.perf_counter()
        if name in ('simple', 'complex'):
            records, info = run_movingai(name, args)
            world = load_any(str(pl.MOVINGAI_DIR / '3d' / f'{name.capitalize()}.3dmap'))
            first = ', '.join(f'{k} {v:.2f} s' for k, v in info['first'].items())
            tab = table(name, 'movingai', world, records,
                        f'; load + prepare {info["prep"]:.2f} s; first plan incl. load: '
                        f'{first}; peak RSS so far {info["peak_mib"]:.0f} MiB')
            tab.note('Moving AI: ratios are the cell-path length to the published optimum.')
        else:
            if name == 'geb079':
                world, free, cloud = _octomap(str(Path(args.data) / 'octomap' / 'geb079.bt'),
                                              OCTOMAP_RADIUS)
                kind, n, dist = 'octomap', args.octomap_pairs, 10.0
                # Corridor pairs: both ends well inside the observed free space.
                free = ndimage.binary_erosion(free, iterations=1)
            else:
                yaml_path = (warehouse_files(tmp) if name == 'warehouse' else
                             str(Path(args.data) / 'nav2' / f'{name}.yaml'))
                world, free = _map_server(yaml_path, ROBOT_RADIUS_2D)
                kind, n, dist = '2d', args.pairs, 5.0
            t1 = time.perf_counter()
            planner = Planner(world)
            prep = time.perf_counter() - t1
            pairs = free_pairs(planner, free, n, dist, rng)
            if not pairs:
                # A map smaller than the rule (tb3_sandbox's free area is ~4 m wide):
                # half of its free extent instead, said in the table's title.
                cells = np.argwhere(free & ~world.occupied)
                dist = 0.5 * float(np.linalg.norm(np.ptp(cells, axis=0))) * world.resolution
                pairs = free_pairs(planner, free, n, dist, rng)
            if args.seeds > 0:
                tab = sweep_pairs(planner, pairs, args.seeds, args.seed, TARGETS[kind][4])
                print(f'\n== {name} ({time.perf_counter() - t0:.1f} s)\n')
                print(tab.text())
                tables.append(tab)
                continue
            records = run_pairs(planner, pairs, args.presets, args.seed)
            opts = [r['opt'] for r in records['astar']]
            firsts = []
            if args.node and kind == '2d':
                records['node default'] = node_pairs(
                    ['-p', f'world_file:={yaml_path}', '-p', f'robot_radius:={ROBOT_RADIUS_2D}'],
                    pairs, opts, args)
                firsts.append(records['node default'][0]['first'])
            elif args.node:
                cloud_args = ['-p', "world_file:=''", '-p', f'robot_radius:={OCTOMAP_RADIUS}',
                              '-p', f'resolution:={world.resolution}',
                              '-p', f'bounds_min:={list(map(float, world.origin))}',
                              '-p', f'bounds_max:={list(map(float, world.upper))}']
                for smooth in ('true', 'false'):
                    recs = node_pairs(cloud_args + ['-p', f'smooth:={smooth}'], pairs, opts,
                                      args, cloud=cloud)
                    records[f'node default, smooth:={smooth}'] = recs
                    firsts.append(recs[0]['first'])
            first = ('; node: first call (world prepared, field and grid test with it) '
                     + ' / '.join(f'{x:.2f} s' for x in firsts) if firsts else '')
            tab = table(name, kind, world, records, f'; Planner(world) {prep:.2f} s; '
                        f'{len(pairs)} pairs > {dist:.2f} m apart{first}')
        print(f'\n== {name} ({time.perf_counter() - t0:.1f} s)\n')
        print(tab.text())
        tables.append(tab)
    print(f'\ntotal {time.perf_counter() - t_start:.1f} s')
    if args.out_md:
        intro = (f'Wall time of `Planner.plan` (smoothing on, budget {NODE_BUDGET} s, as the '
                 "node's defaults); opt = A* grid length on the same graph. Presets: "
                 + '; '.join(f'{p}: {pl.settings_diff(PRESETS[p])}' for p in args.presets)
                 + '.')
        mc.write_report(args.out_md, 'Real maps (generated)', intro,
                        [tab.markdown(3) for tab in tables])
    return 0


if __name__ == '__main__':
    sys.exit(main())
