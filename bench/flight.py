#!/usr/bin/env python3
"""The flight loop, simulated: a vehicle flies the node's plan while obstacles drop on it.

Starts the installed ``planner_node`` (config/planner.yaml: 50 ants x 50 iterations,
smoothing on; ``anytime:=true``) and flies a simulated vehicle at ``--speed`` m/s along
the newest plan on ``plan``, publishing its position on ``start_pose`` at 20 Hz, back and
forth between the world's start and goal. At random times (fixed seed) an obstacle is
dropped on the route 2-4 m ahead of the vehicle and the world republished
(paper_city: ``obstacle_markers``; the Nav2 depot map: ``map``). Tables:

1. blocked -> new plan: from publishing a world in which the rest of the plan is blocked
   to receiving a plan on ``plan`` that is free in it (over DDS), median / p99 / max;
2. plan changes while the vehicle hovers with an active goal: the same world republished
   100 times, then 20 small changes away from the route (expected: 0 and 0);
3. warm vs cold (in process, no DDS): after each of ``--changes`` obstacles dropped on the
   route, a cold replan and a warm one (same seed) from the vehicle; the warm run's time
   to reach the cold run's final length as a fraction of the cold run's time, both from
   the call (the warm run's repair of the previous path included; the field, computed
   once per world, before both);
4. anytime: from publishing a goal to the first path on ``plan``, with ``anytime`` true
   and false (the first path is then the final plan).

A figure (``--figure``) shows the paper_city flight from above: the track, each plan
received, the obstacles. Timings are wall times on this machine: noisy when it is shared.

Usage (after ``make build``; loopback DDS only)::

    source .venv/bin/activate && source install/setup.bash
    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=74
    python3 bench/flight.py --figure docs/flight.png --markdown docs/flight_tables.md
"""

from __future__ import annotations

import os
import sys
import time
from typing import List, Optional

from _machine import command_line, machine_markdown, REPO
from _planning import PAPER_WORLD
from _tables import bench_parser, Table, write_markdown
import numpy as np
from soak import Client, node_executable, NodeProcess

PARAMS = REPO / 'config' / 'planner.yaml'
DEPOT = REPO / 'test' / 'data' / 'nav2' / 'depot.yaml'
#: Start and goal on the depot map [m] (free in the map, far apart).
DEPOT_ENDS = ([2.0, 2.0], [28.0, 13.0])
#: Vehicle position messages per second.
RATE = 20.0


# ------------------------------------------------------------------- worlds
class Scene:
    """A base world, the obstacles dropped on it, and how to publish it."""

    def __init__(self, kind: str, robot_radius: float) -> None:
        from pfaco_ros.core.world import load_world_file
        self.kind = kind
        self.radius = robot_radius
        if kind == 'paper_city':
            self.base = load_world_file(str(PAPER_WORLD))
            self.ends = (self.base.start, self.base.goal)
            self.size = 0.6                       # cube edge of a dropped obstacle [m]
        else:
            self.base = load_world_file(str(DEPOT), robot_radius=robot_radius)
            self.ends = tuple(np.array(p) for p in DEPOT_ENDS)
            self.size = 0.4
        self.drops: List[np.ndarray] = []

    def world(self, extra=()):
        """Return the base world with the drops (and ``extra`` centres) as obstacles."""
        from pfaco_ros.core.world import World
        centres = list(self.drops) + list(extra)
        b = self.base
        if self.kind == 'paper_city':
            half = self.size / 2
            boxes = [tuple(x) for x in b.boxes] + [(c - half, c + half) for c in centres]
            return World.from_boxes(bounds_min=b.origin, bounds_max=b.upper,
                                    resolution=b.resolution, robot_radius=b.robot_radius,
                                    boxes=boxes)
        raw = b.raw.copy()
        for c in centres:
            lo = np.floor((c - self.size / 2 - b.origin) / b.resolution).astype(int)
            hi = np.ceil((c + self.size / 2 - b.origin) / b.resolution).astype(int)
            lo, hi = np.maximum(lo, 0), np.minimum(hi, b.shape)
            raw[lo[0]:hi[0], lo[1]:hi[1]] = True
        return World.from_voxels(raw, origin=b.origin, resolution=b.resolution,
                                 robot_radius=self.radius)

    def message(self, world):
        """Return the message that gives the node ``world``."""
        from geometry_msgs.msg import Point, Vector3
        from nav_msgs.msg import OccupancyGrid
        from visualization_msgs.msg import Marker, MarkerArray
        if self.kind == 'paper_city':
            out = []
            for k, (lo, hi) in enumerate(world.boxes):
                m = Marker(ns='flight', id=k, type=Marker.CUBE, action=Marker.ADD)
                m.header.frame_id = 'map'
                c = (lo + hi) / 2
                m.pose.position = Point(x=float(c[0]), y=float(c[1]), z=float(c[2]))
                m.pose.orientation.w = 1.0
                m.scale = Vector3(x=float(hi[0] - lo[0]), y=float(hi[1] - lo[1]),
                                  z=float(hi[2] - lo[2]))
                out.append(m)
            return MarkerArray(markers=out)
        msg = OccupancyGrid()
        msg.header.frame_id = 'map'
        msg.info.width, msg.info.height = world.shape
        msg.info.resolution = float(world.resolution)
        msg.info.origin.position.x, msg.info.origin.position.y = map(float, world.origin)
        msg.info.origin.orientation.w = 1.0
        msg.data = np.where(world.raw.T, 100, 0).astype(np.int8).ravel().tobytes()
        return msg

    def node_args(self, anytime: bool) -> List[str]:
        args = ['--ros-args', '--params-file', str(PARAMS), '-p', f'anytime:={anytime}'.lower()]
        if self.kind == 'paper_city':
            return args + ['-p', f'world_file:={PAPER_WORLD}']
        return args + ['-p', f'world_file:={DEPOT}', '-p', f'robot_radius:={self.radius}',
                       '-p', 'colony.ants:=20', '-p', 'colony.iterations:=30']


# --------------------------------------------------------------------- peer
class Peer(Client):
    """The soak's client as the vehicle: its position and worlds, and what it hears, timed."""

    def __init__(self, context, scene: Scene) -> None:
        from geometry_msgs.msg import PoseStamped
        from visualization_msgs.msg import MarkerArray
        self.timed_plans: List[tuple] = []        # (receive time, path (N, ndim))
        self.heard: List[tuple] = []              # (receive time, status name, values)
        self.ndim = scene.base.ndim
        super().__init__(context)
        n = self.node
        self.world_pub = (n.create_publisher(MarkerArray, '/obstacle_markers', 10)
                          if scene.kind == 'paper_city' else self.map_pub)
        self.start_pub = n.create_publisher(PoseStamped, '/start_pose', 10)
        self.cond = self._cond

    def _on_plan(self, msg) -> None:
        now = time.perf_counter()
        super()._on_plan(msg)
        with self._cond:
            self.timed_plans.append((now, self.plans[-1][:, :self.ndim]))

    def _on_diagnostics(self, msg) -> None:
        from pfaco_ros.conversions import status_values
        now = time.perf_counter()
        super()._on_diagnostics(msg)
        with self._cond:
            self.heard += [(now, s.name, status_values(s)) for s in msg.status]

    def wait_value(self, predicate, timeout: float):
        """Wait until ``predicate()`` is truthy; return its value (None on timeout)."""
        found = []
        self.wait(lambda: found.append(predicate()) or found[-1], timeout)
        return found[-1] if found and found[-1] else None

    def ready(self, timeout: float = 60.0) -> None:
        """Wait until the node subscribes to this peer's topics."""
        pubs = [self.world_pub, self.start_pub, self.goal_pub]
        deadline = time.perf_counter() + timeout
        while not all(p.get_subscription_count() for p in pubs):
            assert time.perf_counter() < deadline, 'the node did not subscribe'
            time.sleep(0.05)

    def first_plan(self, start, goal, timeout: float = 120.0) -> None:
        """Publish start and goal until a plan arrives (the first may compile kernels)."""
        self.ready()
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            m = len(self.heard)
            self.start_pub.publish(self.pose(start))
            time.sleep(0.05)
            self.goal_pub.publish(self.pose(goal))
            if self.wait_value(lambda: self.final(m), 20.0):
                time.sleep(0.2)                       # the plan message itself
                return
        raise AssertionError('no first plan')

    def final(self, mark: int) -> Optional[float]:
        """Return when the first plan status after status ``mark`` arrived, or None."""
        return next((t for t, name, v in self.heard[mark:]
                     if name.endswith(': plan') and v.get('error_code') == 'NONE'), None)

    def pose(self, point):
        from pfaco_ros import conversions as conv
        return conv.point_to_pose(point, 'map', self.node.get_clock().now().to_msg())


def _along(path: np.ndarray, distance: float) -> np.ndarray:
    """Return the point ``distance`` [m] along ``path`` (its end if shorter)."""
    for a, b in zip(path[:-1], path[1:]):
        d = float(np.linalg.norm(b - a))
        if distance <= d and d > 0:
            return a + (b - a) * distance / d
        distance -= d
    return path[-1].copy()


# ------------------------------------------------------------------- flight
def fly(args, exe: str, scene: Scene, rng) -> dict:
    """Fly back and forth with ``args.drops`` obstacles dropped on the route (over DDS)."""
    import rclpy
    from rclpy.context import Context
    from pfaco_ros.core.planner import Planner
    from pfaco_ros.core.polyline import path_length
    from pfaco_ros.core.scheduler import path_blocked, remaining_path
    node = NodeProcess(exe, scene.node_args(anytime=True))
    ctx = Context()
    rclpy.init(context=ctx)
    peer = Peer(ctx, scene)
    out = {'latency': [], 'track': [], 'drops': [], 'plans': [], 'unanswered': 0,
           'hover': None, 'failed': [], 'stages': []}
    try:
        start, goal = scene.ends
        position = np.array(start, float)
        peer.first_plan(position, goal)
        out['hover'] = hover(args, peer, scene, rng)
        dt = 1.0 / RATE
        next_drop = time.perf_counter() + rng.uniform(1.0, 2.0)
        pending = None                     # (publish time, world, planner) of a blocking drop
        t_end = time.perf_counter() + args.flight_time
        while len(out['latency']) < args.drops and time.perf_counter() < t_end:
            tick = time.perf_counter()
            with peer.cond:
                current = peer.timed_plans[-1][1]
                fresh = [p for t, p in peer.timed_plans if pending and t >= pending[0]]
            if pending is not None:
                ok = [p for p in fresh if not path_blocked(pending[2], p)]
                if ok:
                    t_ok = next(t for t, p in peer.timed_plans if t >= pending[0]
                                and not path_blocked(pending[2], p))
                    out['latency'].append(t_ok - pending[0])
                    out['stages'].append(_stages(peer, pending[0], t_ok))
                    pending = None
                elif tick - pending[0] > 5.0:
                    out['unanswered'] += 1
                    pending = None
            n = scene.base.ndim
            ahead = remaining_path(current, position[:n])
            position = np.concatenate([_along(ahead, args.speed * dt), position[n:]])
            out['track'].append(position.copy())
            peer.start_pub.publish(peer.pose(position))
            if np.linalg.norm(position[:n] - np.asarray(goal)[:n]) < 0.3:
                start, goal = goal, start                  # turn round
                peer.goal_pub.publish(peer.pose(goal))
            elif pending is None and tick >= next_drop and path_length(ahead) > 5.0:
                centre = _along(ahead, rng.uniform(2.0, 4.0))
                if np.linalg.norm(centre - np.asarray(goal)[:n]) > 1.5:
                    world = scene.world([centre])
                    planner = Planner(world)
                    if path_blocked(planner, remaining_path(current, position[:n])):
                        scene.drops.append(centre)
                        out['drops'].append(centre)
                        peer.world_pub.publish(scene.message(world))
                        pending = (time.perf_counter(), world, planner)
                next_drop = tick + rng.uniform(1.0, 2.5)
            time.sleep(max(0.0, dt - (time.perf_counter() - tick)))
        out['plans'] = [p for _, p in peer.timed_plans]
        with peer.cond:
            out['failed'] = sorted(v.get('error_code', '?') for _, name, v in peer.heard
                                   if name.endswith(': plan') and v.get('source') == 'replan'
                                   and v.get('error_code') != 'NONE')
    finally:
        peer.close()
        rclpy.try_shutdown(context=ctx)
        node.stop()
    return out


def _stages(peer: Peer, t0: float, t_plan: float) -> List[float]:
    """Return when [s after ``t0``] the world, blocked and anytime statuses and the plan came.

    The node's statuses as the peer heard them after a blocking world was published at
    ``t0``: the world prepared (``<node>: world``), the plan found blocked (``<node>:
    flight``, event ``blocked``), the replan's first anytime path (``<node>: anytime``),
    and the first plan free in the new world (``t_plan``); NaN for a status not heard.
    """
    with peer.cond:
        heard = [(t, name, v) for t, name, v in peer.heard if t >= t0]

    def first(test) -> float:
        return next((t - t0 for t, name, v in heard if test(name, v)), np.nan)
    return [first(lambda n, v: n.endswith(': world')),
            first(lambda n, v: n.endswith(': flight') and v.get('event') == 'blocked'),
            first(lambda n, v: n.endswith(': anytime') and v.get('source') == 'replan'),
            t_plan - t0]


def hover(args, peer: Peer, scene: Scene, rng) -> tuple:
    """Count plan changes while hovering: the same world 100 times, 20 off-route changes."""
    from pfaco_ros.core.scheduler import remaining_path
    plan = peer.timed_plans[-1][1]
    world = scene.world()
    n = len(peer.timed_plans)
    for _ in range(args.republish):
        peer.world_pub.publish(scene.message(world))
        time.sleep(0.05)
    time.sleep(1.0)
    same = len(peer.timed_plans) - n
    n = len(peer.timed_plans)
    far = []
    b = scene.base
    while len(far) < args.off_route:
        p = b.origin + rng.uniform(0, 1, b.ndim) * (b.upper - b.origin)
        ahead = remaining_path(plan, p)
        if (np.linalg.norm(ahead[0] - p) > 2.0 + scene.size
                and not b.occupied[b.cell_of(p)]):
            far.append(p)
    for p in far:
        peer.world_pub.publish(scene.message(scene.world([p])))
        time.sleep(0.2)
    time.sleep(1.0)
    peer.world_pub.publish(scene.message(world))       # back to the base world
    time.sleep(0.5)
    return same, len(peer.timed_plans) - n


# ---------------------------------------------------------------- warm/cold
def warm_vs_cold(args, scene: Scene, rng) -> List[float]:
    """Return, per change, the warm plan's time / the cold plan's (inf: warm plan longer).

    Both are the call's wall time and both lengths the returned plan's (``length``:
    the tube refinement applied, the exact endpoints joined), what the vehicle flies.
    """
    from pfaco_ros.core.planner import Planner
    from pfaco_ros.core.polyline import path_length
    from pfaco_ros.core.scheduler import path_blocked
    from pfaco_ros.core.settings import Settings
    settings = Settings() if scene.kind == 'paper_city' else Settings(ants=20, iterations=30)
    start, goal = (np.asarray(p, float) for p in scene.ends)
    initial = Planner(scene.world()).plan(start, goal, settings=settings, seed=0)
    prev = initial
    ratios = []
    drops: List[np.ndarray] = []
    tries = 0
    while len(ratios) < args.changes and tries < 20 * args.changes:
        tries += 1
        grid = prev.grid_path
        ahead = [j for j in range(1, len(grid) - 1) if path_length(grid[j:]) >= 5.0]
        if not ahead:                      # near the goal: fly the route again
            prev, drops = initial, []
            continue
        j = int(rng.choice(ahead))
        vehicle = grid[j]
        centre = _along(grid[j:], rng.uniform(2.0, 4.0))
        world = scene.world(drops + [centre])
        planner = Planner(world)
        if not path_blocked(planner, grid[j:]) or world.occupied[world.cell_of(vehicle)]:
            continue
        planner.repulsion(settings)        # the field, once per world, for both runs
        try:
            cold, t_cold = _timed_plan(planner, vehicle, goal, settings, len(ratios) + 1)
            warm, t_warm = _timed_plan(planner, vehicle, goal, settings, len(ratios) + 1,
                                       warm=prev.warm)
        except Exception:  # noqa: B902 - a drop that cuts the goal off: skip it
            continue
        drops.append(centre)
        # What the vehicle flies is each run's final plan (the tube refinement applied,
        # endpoints joined), and it has it when the call returns: the warm replan
        # reaches the cold one when its plan, no longer than the cold plan, returns.
        target = cold.length
        reach = t_warm if warm.length <= target + 1e-9 else np.inf
        ratios.append(reach / t_cold)
        if os.environ.get('FLIGHT_DEBUG'):
            print(f'  cold {target:.3f} in {t_cold:.3f} s, warm {warm.length:.3f} in '
                  f'{t_warm:.3f} s ({len(warm.history)} iterations)', file=sys.stderr)
        prev = warm
    return ratios


def _timed_plan(planner, start, goal, settings, seed, warm=None) -> tuple:
    """Plan; return the result and the call's wall time [s]."""
    t0 = time.perf_counter()
    result = planner.plan(start, goal, settings=settings, seed=seed, warm=warm)
    return result, time.perf_counter() - t0


# ------------------------------------------------------------------ anytime
def anytime_latency(args, exe: str, scene: Scene, anytime: bool) -> tuple:
    """Return first-path and final-plan latencies [s] of ``args.goals`` topic goals.

    And, per goal, the first anytime status's ``elapsed_s``: from the job's endpoints
    resolved (in the node) to that path published [s] (NaN without anytime).
    """
    import rclpy
    from rclpy.context import Context
    node = NodeProcess(exe, scene.node_args(anytime=anytime))
    ctx = Context()
    rclpy.init(context=ctx)
    peer = Peer(ctx, scene)
    first, final, colony = ([], []), ([], []), ([], [])
    try:
        ends = scene.ends
        peer.first_plan(ends[0], ends[1])
        for k in range(2 * args.goals):
            with peer.cond:
                n, m = len(peer.timed_plans), len(peer.heard)
            goal = ends[1] if k % 2 == 0 else ends[0]
            start = ends[0] if k % 2 == 0 else ends[1]
            peer.start_pub.publish(peer.pose(start))
            time.sleep(0.05)
            t0 = time.perf_counter()
            peer.goal_pub.publish(peer.pose(goal))
            t_first = peer.wait_value(
                lambda: len(peer.timed_plans) > n and peer.timed_plans[n][0], 60.0)
            t_final = peer.wait_value(lambda: peer.final(m), 60.0)
            time.sleep(0.1)
            if t_first:
                first[k % 2].append(t_first - t0)
                with peer.cond:
                    inner = next((float(v['elapsed_s']) for _, name, v in peer.heard[m:]
                                  if name.endswith(': anytime')), np.nan)
                colony[k % 2].append(inner)
            if t_final:
                with peer.cond:
                    arrived = [t for t, _ in peer.timed_plans[n:] if t <= t_final + 0.1]
                final[k % 2].append((arrived[-1] if arrived else t_final) - t0)
            time.sleep(0.2)
    finally:
        peer.close()
        rclpy.try_shutdown(context=ctx)
        node.stop()
    return first, final, colony


# ------------------------------------------------------------------- output
def _quantiles(values) -> List[str]:
    a = np.asarray([v for v in values if np.isfinite(v)], float)
    if not a.size:
        return ['—'] * 3
    return [f'{1000 * x:.1f}' for x in (np.median(a), np.quantile(a, 0.99), a.max())]


def figure(path: str, scene: Scene, run: dict) -> None:
    """Draw the paper_city flight from above: boxes, drops, plans, track."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    fig, ax = plt.subplots(figsize=(5, 9))
    for lo, hi in scene.base.boxes:
        ax.add_patch(Rectangle(lo[:2], *(hi - lo)[:2], color='0.7'))
    for c in run['drops']:
        s = scene.size
        ax.add_patch(Rectangle(c[:2] - s / 2, s, s, color='tab:red'))
    for k, p in enumerate(run['plans']):
        ax.plot(p[:, 0], p[:, 1], lw=0.6, alpha=0.5, color='tab:blue',
                label='plans received' if k == 0 else None)
    track = np.asarray(run['track'])
    if len(track):
        ax.plot(track[:, 0], track[:, 1], color='k', lw=1.5, label='vehicle track')
    ax.plot([], [], 's', color='tab:red', label='obstacles dropped')
    ax.set_xlim(scene.base.origin[0], scene.base.upper[0])
    ax.set_ylim(scene.base.origin[1], scene.base.upper[1])
    ax.set_aspect('equal')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_title(f"paper_city: {len(run['drops'])} obstacles, {len(run['plans'])} plans")
    ax.legend(loc='lower right', fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Optional[List[str]] = None) -> int:
    p = bench_parser(__doc__)
    p.add_argument('--worlds', nargs='+', default=['paper_city', 'depot'],
                   choices=['paper_city', 'depot'])
    p.add_argument('--drops', type=int, default=20, help='blocking obstacles per world')
    p.add_argument('--flight-time', type=float, default=120.0, help='limit per world [s]')
    p.add_argument('--speed', type=float, default=2.0, help='vehicle speed [m/s]')
    p.add_argument('--republish', type=int, default=100)
    p.add_argument('--off-route', type=int, default=20)
    p.add_argument('--changes', type=int, default=20, help='warm vs cold replans per world')
    p.add_argument('--goals', type=int, default=20, help='goals of the anytime table')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--node', help='planner_node executable (default: the installed one)')
    p.add_argument('--figure', help='write the paper_city flight figure here (PNG)')
    p.add_argument('--markdown', help='also write the tables to this markdown file')
    p.add_argument('--warm-only', action='store_true',
                   help='only the warm-vs-cold table (in process: no node, no DDS)')
    args = p.parse_args(argv)
    exe = None if args.warm_only else node_executable(args.node)
    t_block = Table(['world', 'drops', 'median [ms]', 'p99 [ms]', 'max [ms]', 'no new plan',
                     'replans failed'],
                    'blocked -> new valid plan on `plan`, over DDS (anytime:=true)')
    t_stage = Table(['world', 'drops', 'world prepared', 'plan found blocked',
                     'replan: first anytime status', 'new plan on `plan`'],
                    'blocked -> new plan: when each status arrived after the world was '
                    'published, median [ms] (over DDS)')
    t_hover = Table(['world', 'same world republished', 'plan changes',
                     'off-route changes', 'plan changes '],
                    'plan changes while hovering with an active goal')
    t_warm = Table(['world', 'replans', 'median ratio', 'p90 ratio', 'share <= 0.3',
                    'never reached'],
                   'warm replan: time to a final plan no longer than the cold one / cold '
                   'plan time (in process)')
    t_any = Table(['world', 'way', 'anytime', 'goals', 'first path median [ms]', 'p99 [ms]',
                   'max [ms]', 'of which in the run, median [ms]', 'final plan median [ms]'],
                  'goal published -> first path on `plan`, over DDS')
    for kind in args.worlds:
        scene = Scene(kind, robot_radius=0.2)
        if not args.warm_only:
            rng = np.random.default_rng(args.seed)
            run = fly(args, exe, scene, rng)
            failed = ', '.join(f'{c} x{run["failed"].count(c)}'
                               for c in sorted(set(run['failed'])))
            t_block.add(kind, len(run['latency']), *_quantiles(run['latency']),
                        run['unanswered'], failed or '0')
            stages = np.asarray(run['stages'], float).reshape(-1, 4)
            t_stage.add(kind, len(stages), *(
                f'{1000 * np.nanmedian(c):.1f}' if np.isfinite(c).any() else '—'
                for c in stages.T))
            same, off = run['hover']
            t_hover.add(kind, args.republish, same, args.off_route, off)
            if kind == 'paper_city' and args.figure:
                figure(args.figure, scene, run)
        ratios = np.asarray(warm_vs_cold(args, Scene(kind, robot_radius=0.2),
                                         np.random.default_rng(args.seed)))
        # Order statistics (no interpolation), so that 'never' (inf) stays itself.
        q = (np.quantile(ratios, [0.5, 0.9], method='inverted_cdf') if len(ratios)
             else [np.nan, np.nan])
        t_warm.add(kind, len(ratios), *(f'{x:.3f}' if np.isfinite(x) else 'never' for x in q),
                   f'{np.mean(ratios <= 0.3):.0%}' if len(ratios) else '—',
                   int(np.sum(~np.isfinite(ratios))))
        for anytime in (True, False) if not args.warm_only else ():
            first, final, colony = anytime_latency(args, exe, scene, anytime)
            for k, way in enumerate(('start -> goal', 'goal -> start')):
                inner = np.asarray(colony[k], float)
                t_any.add(kind, way, str(anytime).lower(), len(first[k]), *_quantiles(first[k]),
                          f'{1000 * np.nanmedian(inner):.1f}' if np.isfinite(inner).any()
                          else '—', _quantiles(final[k])[0])
        print(f'  {kind} done', file=sys.stderr)
    tables = [t_warm] if args.warm_only else [t_block, t_stage, t_hover, t_warm, t_any]
    for t in tables:
        print()
        print(t.text())
    print(f'\ncommand: {command_line()}')
    if args.markdown:
        write_markdown(args.markdown, 'Flight loop benchmark (bench/flight.py)',
                       [t.markdown() for t in tables]
                       + [f'`{command_line()}`', machine_markdown()])
    return 0


if __name__ == '__main__':
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    sys.exit(main())
