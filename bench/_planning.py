"""What the planner benchmarks share: paper world and table, path cost, scenario picks.

Also settings as text, the warm-up before timed plans and the colony's own time.
"""

from __future__ import annotations

from collections import Counter
import math
from typing import Dict

from _machine import REPO
import numpy as np

#: Default world of the paper benchmarks.
PAPER_WORLD = REPO / 'config' / 'worlds' / 'paper_city.yaml'
#: Shared Moving AI data.
MOVINGAI_DIR = REPO / 'test' / 'data' / 'movingai'
#: The paper's Table I (MATLAB R2016a, Core i7): length, cost, duration [s].
PAPER_TABLE_I = {'ACO': (43.562, 230.084, 12.31), 'PFACO': (36.213, 227.142, 11.45)}


# ---------------------------------------------------------------- settings
def settings_diff(settings, reference=None) -> str:
    """Return the fields of ``settings`` that differ from ``reference`` (default Settings())."""
    from dataclasses import fields

    from pfaco_ros.core.settings import Settings

    reference = reference if reference is not None else Settings()
    diff = [f'{f.name}={getattr(settings, f.name)!r}' for f in fields(settings)
            if getattr(settings, f.name) != getattr(reference, f.name)]
    return ', '.join(diff) if diff else '(same as Settings())'


def settings_summary(settings) -> str:
    """Return every field of ``settings`` as one 'name=value' line."""
    from dataclasses import fields

    return ', '.join(f'{f.name}={getattr(settings, f.name)!r}' for f in fields(settings))


# ---------------------------------------------------------------------- cost
def obstacle_distance(points: np.ndarray, boxes: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Euclidean distance [m] from each point (N, d) to the nearest box (B, 2, d).

    Exact for axis-aligned boxes: per box, the norm of max(lo - p, 0, p - hi). Points
    inside a box get 0; with no boxes every distance is inf.
    """
    points = np.asarray(points, dtype=float)
    if boxes is None or len(boxes) == 0:
        return np.full(len(points), np.inf)
    lo = np.asarray(boxes, float)[:, 0]
    hi = np.asarray(boxes, float)[:, 1]
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):
        p = points[i:i + chunk, None, :]
        gap = np.maximum(np.maximum(lo[None] - p, 0.0), p - hi[None])
        out[i:i + chunk] = np.sqrt(np.einsum('nbd,nbd->nb', gap, gap)).min(axis=1)
    return out


def threat_exposure(path: np.ndarray, boxes: np.ndarray, *, eta: float, rho0: float,
                    ds: float = 0.05) -> float:
    """Return ∫ U_rep(ρ(s)) ds along ``path`` (N, d) [m·(potential)].

    U_rep is the paper's eq. (6) (:func:`pfaco_ros.core.potential.repulsive_potential`)
    with gain ``eta`` and range ``rho0``; ρ(s) is the distance from the path point to the
    nearest obstacle box (before inflation), sampled every ``ds`` metres or finer and
    integrated with the trapezoidal rule.
    """
    from pfaco_ros.core.potential import repulsive_potential

    path = np.asarray(path, dtype=float)
    if len(path) < 2:
        return 0.0
    samples = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / ds)))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        samples.append(a + t * (b - a))
    pts = np.vstack(samples)
    u = repulsive_potential(obstacle_distance(pts, boxes), eta, rho0)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    return float(np.sum(0.5 * (u[:-1] + u[1:]) * seg))


def path_cost(path: np.ndarray, boxes: np.ndarray, *, eta: float, rho0: float) -> float:
    """Cost = length + threat exposure (see :func:`threat_exposure`)."""
    from pfaco_ros.core.polyline import path_length

    return path_length(path) + threat_exposure(path, boxes, eta=eta, rho0=rho0)


def cost_definition(eta: float, rho0: float) -> str:
    """One paragraph that defines the cost column."""
    return ('**Cost** = L + E: L the path length [m] and E = ∫ U_rep(ρ(s)) ds the threat '
            f"exposure along it, with U_rep = ½·η·(1/ρ − 1/ρ0)² for ρ ≤ ρ0 (the paper's "
            f'eq. 6) at η = {eta:g}, ρ0 = {rho0:g} m, fixed for every method; ρ(s) is the '
            'exact distance from the path point to the nearest obstacle box (before '
            'inflation, so ρ ≥ robot_radius on any valid path), sampled every 0.05 m. '
            'The paper does not define its cost; its values are not comparable.')


# -------------------------------------------------------------- Moving AI
def select_scenarios(scenarios: list, n: int) -> list:
    """Pick ``n`` scenarios spread evenly over the buckets (deterministic).

    Bucket positions ``round(linspace(0, B - 1, n))``; from each chosen bucket the first
    scenario not taken yet (file order); a bucket with none left passes to the next one.
    """
    if n <= 0 or not scenarios:
        return []
    buckets = sorted({s.bucket for s in scenarios})
    by_bucket: Dict[int, list] = {b: [] for b in buckets}
    for s in scenarios:
        by_bucket[s.bucket].append(s)
    n = min(n, len(scenarios))
    if n == 1:
        positions = [len(buckets) // 2]
    else:
        positions = np.round(np.linspace(0, len(buckets) - 1, n)).astype(int).tolist()
    used: Counter = Counter()
    out = []
    for pos in positions:
        for k in list(range(pos, len(buckets))) + list(range(pos - 1, -1, -1)):
            b = buckets[k]
            if used[b] < len(by_bucket[b]):
                out.append(by_bucket[b][used[b]])
                used[b] += 1
                break
    return out


# ---------------------------------------------------------------- runs
def warm_up(planner_obj) -> None:
    """Compile the kernels (core's warm-up) and compute this world's default field.

    So neither numba's compile nor the first field of the world is in a timed plan.
    """
    from pfaco_ros.core.settings import Settings
    from pfaco_ros.core.warmup import warm_up as compile_kernels

    compile_kernels()
    planner_obj.repulsion(Settings())


def colony_time(result) -> float:
    """Wall time of the colony alone [s] (the last iteration's ``elapsed``)."""
    if result.history:
        return float(result.history[-1].elapsed)
    return float(result.planning_time)
