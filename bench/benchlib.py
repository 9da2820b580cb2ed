"""Shared helpers of the benchmark scripts in bench/ (not part of the installed package).

Holds what more than one benchmark needs: summary statistics and tables (text and
markdown), the path cost used in the reproduction table, an OMPL wrapper that plans in
the same world with the same clearance as the grid planners, forked child processes
(for per-run OMPL seeds and for peak-memory measurements) and a machine description.

Importing this module puts the repository root first on ``sys.path``, so the benchmarks
run from the source tree (``python3 bench/perf.py``) without an install.
"""

from __future__ import annotations

from collections import Counter
import importlib.metadata
import math
import multiprocessing
import os
from pathlib import Path
import platform
import resource
import subprocess
import sys
import time
import traceback
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

#: Default world of the paper benchmarks.
PAPER_WORLD = REPO / 'config' / 'worlds' / 'paper_city.yaml'
#: Shared Moving AI data.
MOVINGAI_DIR = Path(__file__).resolve().parent.parent / 'test' / 'data' / 'movingai'
#: The paper's Table I (MATLAB R2016a, Core i7): length, cost, duration [s].
PAPER_TABLE_I = {'ACO': (43.562, 230.084, 12.31), 'PFACO': (36.213, 227.142, 11.45)}


# ---------------------------------------------------------------- statistics
def finite(values: Sequence[float]) -> np.ndarray:
    """Return the finite entries of ``values`` as a float array."""
    a = np.asarray([v for v in values if v is not None], dtype=float)
    return a[np.isfinite(a)]


def mean_sd(values: Sequence[float], digits: int = 3) -> str:
    """Format the finite ``values`` as 'mean ± sd' (sample sd), or '—' if there are none."""
    a = finite(values)
    if a.size == 0:
        return '—'
    sd = float(np.std(a, ddof=1)) if a.size > 1 else 0.0
    return f'{np.mean(a):.{digits}f} ± {sd:.{digits}f}'


def median(values: Sequence[float]) -> float:
    """Median of the finite ``values`` (nan if none)."""
    a = finite(values)
    return float(np.median(a)) if a.size else float('nan')


def fmt(x: Optional[float], digits: int = 3, unit: str = '') -> str:
    """Format a number, or '—' for None / nan."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return '—'
    return f'{x:.{digits}f}{unit}'


def fmt_time(seconds: Optional[float]) -> str:
    """Format a duration with a unit suited to its size."""
    if seconds is None or not math.isfinite(seconds):
        return '—'
    if seconds < 1e-3:
        return f'{seconds * 1e6:.0f} µs'
    if seconds < 1.0:
        return f'{seconds * 1e3:.1f} ms'
    return f'{seconds:.2f} s'


def log_slope(x: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of log(y) against log(x): the measured exponent."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if ok.sum() < 2:
        return float('nan')
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


# -------------------------------------------------------------------- tables
class Table:
    """A table printed as aligned text and written as markdown."""

    def __init__(self, headers: Sequence[str], title: str = ''):
        self.headers = [str(h) for h in headers]
        self.rows: List[List[str]] = []
        self.title = title
        self.notes: List[str] = []

    def add(self, *cells: Any) -> None:
        """Append a row (cells are converted with ``str``)."""
        row = ['—' if c is None else str(c) for c in cells]
        if len(row) != len(self.headers):
            raise ValueError(f'row has {len(row)} cells, table has {len(self.headers)}')
        self.rows.append(row)

    def note(self, text: str) -> None:
        """Add a note printed under the table."""
        self.notes.append(text)

    def text(self) -> str:
        """Return the table as aligned plain text."""
        widths = [max(len(h), *(len(r[i]) for r in self.rows)) if self.rows else len(h)
                  for i, h in enumerate(self.headers)]
        line = '  '.join(h.ljust(w) for h, w in zip(self.headers, widths))
        out = [self.title] if self.title else []
        out += [line, '  '.join('-' * w for w in widths)]
        out += ['  '.join(c.ljust(w) for c, w in zip(r, widths)) for r in self.rows]
        out += self.notes
        return '\n'.join(out)

    def markdown(self, level: int = 3) -> str:
        """Return the table as GitHub markdown (with its title as a heading)."""
        esc = [h.replace('|', '\\|') for h in self.headers]
        out = [f'{"#" * level} {self.title}', ''] if self.title else []
        out += ['| ' + ' | '.join(esc) + ' |', '|' + '---|' * len(esc)]
        out += ['| ' + ' | '.join(c.replace('|', '\\|') for c in r) + ' |' for r in self.rows]
        if self.notes:
            out += [''] + self.notes
        return '\n'.join(out)


def write_markdown(path: str, title: str, sections: Sequence[str]) -> None:
    """Write a markdown file made of a title and ``sections`` (creating its folder)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    body = f'# {title}\n\n' + '\n\n'.join(s.rstrip() for s in sections) + '\n'
    target.write_text(body, encoding='utf-8')


# ------------------------------------------------------------------- machine
def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return 'not installed'


def _cpu_model() -> str:
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as stream:
            for line in stream:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def _mem_total() -> str:
    try:
        with open('/proc/meminfo', encoding='utf-8') as stream:
            for line in stream:
                if line.startswith('MemTotal'):
                    return f'{int(line.split()[1]) / 2 ** 20:.1f} GiB'
    except OSError:
        pass
    return 'unknown'


def git_revision() -> str:
    """Return the commit of the repository, marked '+dirty' if pfaco_ros/ has changes."""
    try:
        rev = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--', 'pfaco_ros'], cwd=REPO,
                               capture_output=True, text=True, check=True).stdout.strip()
        return rev + ('+dirty' if dirty else '')
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'


def machine_description() -> Dict[str, str]:
    """Describe this machine and the software versions the numbers depend on."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 0
    try:
        load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    except OSError:
        load = 'unknown'
    return {
        'cpu': _cpu_model(),
        'nproc': f'{usable} usable of {os.cpu_count()}',
        'memory': _mem_total(),
        'load average (1, 5, 15 min) at start': load,
        'os': f'{platform.system()} {platform.release()}',
        'python': platform.python_version(),
        'numpy': _version('numpy'),
        'scipy': _version('scipy'),
        'numba': _version('numba'),
        'python-fcl': _version('python-fcl'),
        'ompl': _version('ompl'),
        'pfaco_ros commit': git_revision(),
    }


def machine_markdown(extra: Optional[Dict[str, str]] = None) -> str:
    """Return the machine description as a markdown list."""
    items = dict(machine_description())
    items.update(extra or {})
    return '## Machine\n\n' + '\n'.join(f'- {k}: {v}' for k, v in items.items())


def command_line() -> str:
    """Return the command that ran this benchmark, for the markdown output."""
    return 'python3 ' + ' '.join([os.path.relpath(sys.argv[0], REPO)] + sys.argv[1:])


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


# ----------------------------------------------------------- child processes
def run_in_child(fn: Callable, *args, timeout: Optional[float] = None, **kwargs):
    """Run ``fn(*args, **kwargs)`` in a forked child process and return its result.

    The child starts with a copy of this process (no pickling of ``fn``), so OMPL's
    process-wide random seed can be set once per run, and the child's peak memory is
    its own. The result must be picklable. Raises RuntimeError with the child's
    traceback if it failed, or if it did not finish within ``timeout`` seconds.
    """
    ctx = multiprocessing.get_context('fork')
    reader, writer = ctx.Pipe(duplex=False)

    def target():
        reader.close()
        try:
            writer.send(('ok', fn(*args, **kwargs)))
        except BaseException:  # noqa: B036 -- report everything to the parent
            writer.send(('error', traceback.format_exc()))
        finally:
            writer.close()

    proc = ctx.Process(target=target, daemon=True)
    proc.start()
    writer.close()
    try:
        if not reader.poll(timeout):
            proc.kill()
            raise RuntimeError(f'child process did not finish within {timeout} s')
        status, value = reader.recv()
    except EOFError:
        status, value = 'error', f'child process died (exit code {proc.exitcode})'
    finally:
        reader.close()
        proc.join()
    if status != 'ok':
        raise RuntimeError(value)
    return value


def reset_peak_rss() -> bool:
    """Reset this process's peak resident set size (Linux ≥ 4.0); return True if it worked."""
    try:
        with open('/proc/self/clear_refs', 'w', encoding='ascii') as stream:
            stream.write('5')
        return True
    except OSError:
        return False


def rss_bytes(field: str = 'VmRSS') -> int:
    """Return the current (``VmRSS``) or peak (``VmHWM``) resident set size [bytes]."""
    try:
        with open('/proc/self/status', encoding='ascii') as stream:
            for line in stream:
                if line.startswith(field + ':'):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    # Fallback: ru_maxrss is the peak since the process started [KiB on Linux].
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


class PeakMemory:
    """Measure the peak resident memory added by a block of code (in a fresh child).

    Use inside :func:`run_in_child`: the peak is reset on entry, and ``peak`` is the
    highest resident set size reached since then minus the resident size on entry.
    """

    def __enter__(self) -> 'PeakMemory':
        self.reset = reset_peak_rss()
        self.base = rss_bytes('VmRSS')
        self.peak = 0
        return self

    def sample(self) -> int:
        """Return the peak added so far [bytes]."""
        self.peak = max(self.peak, rss_bytes('VmHWM') - self.base)
        return self.peak

    def __exit__(self, *exc) -> None:
        self.sample()


# --------------------------------------------------------------------- OMPL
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


# -------------------------------------------------------------------- misc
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


def progress(iterable=None, **kwargs):
    """Return a tqdm progress bar (on stderr), or the iterable itself without tqdm."""
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a requirement
        return iterable if iterable is not None else _NoBar()
    kwargs.setdefault('dynamic_ncols', True)
    kwargs.setdefault('leave', False)
    return tqdm(iterable, **kwargs)


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass
