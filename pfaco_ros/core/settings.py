"""Planner settings: one frozen dataclass, with the paper's presets.

Every field is described once, next to it: its :class:`Spec` (the field's metadata)
carries the description, unit, equation and range. ``validate()`` runs on construction,
so an invalid value can never reach the colony.
"""

from __future__ import annotations

from dataclasses import dataclass, Field, field, fields, replace
import math
from typing import Any, Optional, Tuple

from .errors import SettingsError

ALGORITHMS = ('aco', 'pfaco')
#: Upper limits of a run's budget (memory per iteration grows with the ants).
MAX_ANTS = 100_000
MAX_ITERATIONS = 1_000_000
ACO_HEURISTICS = ('goal', 'step')


@dataclass(frozen=True)
class Spec:
    """What one setting means and which values it takes: the metadata of its field.

    The node's parameter descriptors (description, range) and the README's table are
    derived from it, and :meth:`Settings.validate` checks the range it gives; rules that
    tie two fields together are checked there by name. The ranges keep the colony
    finite: pheromone, gains and exponents are bounded so that τ^α·η^β and the potential
    field stay far from overflow (float32 for the field), which would stall the ants.
    """

    description: str
    unit: str = '-'
    #: Where the paper defines it ('' if it is not the paper's).
    equation: str = ''
    low: Optional[float] = None
    high: Optional[float] = None
    #: The bound itself is excluded: (low, high) rather than [low, high].
    low_open: bool = False
    high_open: bool = False
    #: The accepted values of a text setting.
    choices: Tuple[str, ...] = ()

    def text(self) -> str:
        """Return the one-line description with unit and equation, as the node shows it."""
        unit = f' [{self.unit}]' if self.unit else ''
        return self.description + unit + (f'; {self.equation}' if self.equation else '') + '.'

    def interval(self) -> str:
        """Return the range as an interval, e.g. '(0, 1]', or '' without bounds."""
        if self.low is None and self.high is None:
            return ''
        lo = '-inf' if self.low is None else f'{self.low:g}'
        hi = 'inf' if self.high is None else f'{self.high:g}'
        return ('(' if self.low_open else '[') + f'{lo}, {hi}' + (')' if self.high_open else ']')

    def check(self, name: str, value: Any) -> None:
        """Raise :class:`SettingsError` unless ``value`` is in the choices or the range."""
        if self.choices and value not in self.choices:
            raise SettingsError(f'{name} must be one of {self.choices}, got {value!r}')
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return
        below = self.low is not None and (value <= self.low if self.low_open else
                                          value < self.low)
        above = self.high is not None and (value >= self.high if self.high_open else
                                           value > self.high)
        if below or above:
            raise SettingsError(f'{name} must be in {self.interval()}, got {value}')


def setting(default: Any, description: str, **spec: Any) -> Any:
    """Return a dataclass field with ``default`` and its :class:`Spec` as metadata."""
    return field(default=default, metadata={'spec': Spec(description, **spec)})


def spec_of(f: Field) -> Spec:
    """Return the :class:`Spec` of a field of :class:`Settings`."""
    return f.metadata['spec']


#: Largest pheromone value, gain or weight [-]: far below float32's 3e38 even raised to
#: MAX_EXPONENT or divided by a small clearance cubed (eq. (6)).
MAX_MAGNITUDE = 1e6
#: Largest exponent α, β [-].
MAX_EXPONENT = 10.0
#: Smallest pheromone bound τ_min [-]: τ_min^α stays a normal float.
MIN_PHEROMONE = 1e-6
#: Longest distance a setting can be [m].
MAX_DISTANCE = 1e3


@dataclass(frozen=True)
class Settings:
    """Settings of one colony run (ACO or PFACO).

    The defaults are the documented, tuned PFACO; :data:`PAPER_PFACO` and
    :data:`PAPER_ACO` hold the paper's values. See docs/algorithm.md for every
    interpretation. Each field's :class:`Spec` (``fields(Settings)[i].metadata['spec']``)
    gives its description, unit, equation and range.
    """

    algorithm: str = setting('pfaco', "'pfaco' (sections V-VI) or 'aco' (section III, the "
                             'baseline)', unit='', choices=ALGORITHMS)
    ants: int = setting(50, 'Ants per iteration, M', low=1, high=MAX_ANTS)
    iterations: int = setting(50, 'Iterations, N_c,max', low=1, high=MAX_ITERATIONS)
    alpha: float = setting(0.5, 'Pheromone exponent α', equation='eqs. (1)-(2)', low=0.0,
                           high=MAX_EXPONENT)
    beta: float = setting(0.5, 'Heuristic exponent β', equation='eqs. (1)-(2)', low=0.0,
                          high=MAX_EXPONENT)
    q0: float = setting(0.9, 'Probability of the greedy choice', equation='eq. (1)', low=0.0,
                        high=1.0)
    Q: float = setting(0.0, 'Pheromone intensity Q (0: auto, Q_auto_factor × start-goal '
                       'distance)', unit='m', equation='eq. (4)', low=0.0, high=1e9)
    Q_auto_factor: float = setting(25.0, 'Q for Q = 0, per metre of start-goal distance '
                                   '(paper_city: 25 × 21.5 m ≈ 540)', low=0.0,
                                   high=MAX_MAGNITUDE)
    tau_min: float = setting(0.01, 'Lower pheromone bound τ_min', equation='section V-C',
                             low=MIN_PHEROMONE, high=MAX_MAGNITUDE)
    tau_max: float = setting(15.0, 'Upper pheromone bound τ_max (above tau_min)',
                             equation='section V-C', low=MIN_PHEROMONE, high=MAX_MAGNITUDE)
    tau_reset_factor: float = setting(0.4, 'τ below τ_min is reset to factor·(τ_min + τ_max)',
                                      equation='section V-C', low=0.0, high=1.0)
    tau_shrink: float = setting(0.6, 'τ above τ_max is multiplied by this ("set as 0.6")',
                                equation='section V-C', low=0.0, high=1.0, low_open=True,
                                high_open=True)
    aco_heuristic: str = setting('goal', "ACO's η = 1/d: d from the candidate to the goal "
                                 "('goal') or the step length ('step')", unit='',
                                 choices=ACO_HEURISTICS)
    # --- PFACO: potential field, eqs. (5)-(9)
    K: float = setting(100.0, 'Weight of the potential-field term, q = K·exp(cos θ)',
                       equation='eq. (8)', low=0.0, high=MAX_MAGNITUDE)
    xi_att: float = setting(1.0, 'Attraction gain ξ', unit='1/m', equation='eq. (5)',
                            low=0.0, high=MAX_MAGNITUDE)
    eta_rep: float = setting(1.0, 'Repulsion gain η', unit='m', equation='eq. (6)', low=0.0,
                             high=MAX_MAGNITUDE)
    repulsion_range: float = setting(0.8, 'Influence range ρ0 of the obstacles', unit='m',
                                     equation='eq. (6)', low=0.0, high=MAX_DISTANCE,
                                     low_open=True)
    decay: float = setting(4.0, "Heuristic decay ξ > 1: the field's contrast falls to 1/ξ at "
                           'the last iteration', low=1.0, high=MAX_MAGNITUDE)
    # --- PFACO: initial pheromone, eq. (8) (second of that number)
    corridor_pheromone: float = setting(3.0, 'Initial pheromone C > 1 in the start-goal '
                                        'corridor A', equation='eq. (8), the second',
                                        low=1.0, high=MAX_MAGNITUDE)
    corridor_margin: float = setting(0.0, 'The corridor slab A is grown by this on both sides',
                                     unit='m', low=0.0, high=MAX_DISTANCE)
    initial_jitter: float = setting(0.1, 'Step 2 "randomly": initial τ times U(1 - jitter, '
                                    '1 + jitter)', low=0.0, high=1.0)
    # --- PFACO: updates, eqs. (10)-(11)
    local_rate: float = setting(0.02, 'Local update rate λ', equation='eq. (10)', low=0.0,
                                high=1.0, low_open=True, high_open=True)
    tau0: float = setting(0.01, 'τ0, "a constant nearly 0" (at most tau_max)',
                          equation='eq. (10)', low=0.0, high=MAX_MAGNITUDE)
    worst_penalty: float = setting(0.05, 'ε: the worst path loses ε·L_worst/L_best',
                                   equation='eq. (11)', low=0.0, high=MAX_MAGNITUDE)
    rho: float = setting(0.3, "Initial (and ACO's constant) evaporation ρ", equation='eq. (3)',
                         low=0.0, high=1.0, low_open=True)
    rho_decay: float = setting(0.95, 'γ < 1 of the adaptive evaporation', equation='eq. (11b)',
                               low=0.0, high=1.0, low_open=True, high_open=True)
    rho_min: float = setting(0.05, 'Floor of the adaptive evaporation (at most rho)', low=0.0,
                             high=1.0, low_open=True)
    rho_reset_iteration: int = setting(25, 'R: at iteration R, ρ returns to its initial value',
                                       equation='eq. (11b)', low=0, high=MAX_ITERATIONS)
    # --- ants that get stuck, and engineering
    step_limit_factor: float = setting(1.5, 'Once a path is known, abandon an ant after '
                                       'factor × (best path moves) steps (0: never, classic '
                                       'ACO: every ant walks until it arrives; else >= 1)',
                                       low=0.0, high=MAX_MAGNITUDE)
    local_search: bool = setting(True, "Straighten the best ants' paths on the grid each "
                                 'iteration (not in the paper)', unit='')
    local_search_ants: int = setting(1, 'How many of the shortest ants of an iteration get the '
                                     'local search', low=1, high=MAX_ANTS)
    elitist: bool = setting(True, 'Deposit on the best-so-far path (True) or the iteration '
                            'best (False)', unit='')
    time_budget: float = setting(0.0, 'Stop after this wall time with the best path so far (0: '
                                 'no limit)', unit='s', low=0.0, high=MAX_MAGNITUDE)
    # --- coarse to fine (not in the paper; core/coarse.py, docs/algorithm.md)
    coarse_cell: float = setting(0.4, 'Coarse to fine: a colony on blocks of f = floor('
                                 'coarse_cell / resolution) cells per axis (at most the '
                                 'inflation reach + 1) chooses the route, a fine colony '
                                 'refines it in a corridor; off if f < 2 or 0',
                                 unit='m', low=0.0, high=MAX_DISTANCE)
    coarse_restarts: int = setting(3, 'Coarse to fine: independent coarse colonies sharing the '
                                   "iterations; the best route is refined, the others' close "
                                   'routes join its corridor', low=1, high=MAX_ITERATIONS)
    coarse_both_ways: bool = setting(True, 'Coarse to fine: every other coarse colony walks '
                                     'from the goal to the start (a trap of the greedy '
                                     'heuristic seen from one end is often not one from the '
                                     'other)', unit='')
    coarse_shortest_route: bool = setting(True, 'Coarse to fine: the shortest route on the '
                                          'blocks (an A*) is refined instead of the '
                                          "colonies' best route when it is shorter there "
                                          "(theirs stay in the corridor), and the route's "
                                          "shortest path in its blocks is the fine colony's "
                                          'first best path (not in the paper)', unit='')
    refine_iterations: int = setting(10, 'Coarse to fine: iterations of the full-resolution '
                                     'colony in the corridor', low=1, high=MAX_ITERATIONS)
    corridor_cells: int = setting(1, 'Coarse to fine: the corridor holds the blocks within '
                                  'this many blocks of the route', low=0, high=MAX_ITERATIONS)
    # --- the final refinement (not in the paper; docs/algorithm.md)
    refine_tube: int = setting(2, "The colony's best path is replaced by the shortest path "
                               'within w cells (per axis) of it, w = max(this, inflation '
                               'reach + 1): the colony chooses the route, an A* in that tube '
                               'takes its slack (0: off)', unit='cells', low=0, high=1000)
    # --- replanning (not in the paper; the node's flight loop, docs/algorithm.md)
    warm_start: bool = setting(True, 'A replan on the same grid starts from the previous '
                               "run's pheromone and best path (not in the paper)", unit='')
    warm_evaporation: float = setting(0.5, 'Warm start: the previous pheromone is multiplied '
                                      'by 1 - this', low=0.0, high=1.0)
    warm_repair: bool = setting(True, 'Warm start: the previous best path, re-routed from the '
                                'new start and around what blocks it (A* in a window), is '
                                'the first anytime path, and the shortest path near it (A* '
                                "in a tube) the colony's first best path (not in the paper)",
                                unit='')
    warm_repair_margin: float = setting(1.0, 'Warm repair: how far the A* window (doubled on '
                                        'failure) and tube reach from the path', unit='m',
                                        low=0.0, high=MAX_DISTANCE)
    # --- stagnation stop (not in the paper; docs/algorithm.md)
    patience: int = setting(20, 'A cold run stops after this many iterations in a row '
                            'without a shorter best path, once it has one (0: it runs all '
                            'iterations; warm runs use warm_patience)', unit='iterations',
                            low=0, high=MAX_ITERATIONS)
    warm_patience: int = setting(2, 'Warm start: a warm-started run stops after this many '
                                 'iterations in a row without a shorter best path (0: it '
                                 'runs all iterations)', unit='iterations', low=0,
                                 high=MAX_ITERATIONS)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`SettingsError` naming the first invalid field."""
        for f in fields(self):
            value = getattr(self, f.name)
            kind = type(f.default)
            if kind is float:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise SettingsError(f'{f.name} must be a number, got {value!r}')
                if not math.isfinite(value):
                    raise SettingsError(f'{f.name} must be finite, got {value}')
            elif kind is int:
                if isinstance(value, bool) or not isinstance(value, int):
                    raise SettingsError(f'{f.name} must be an integer, got {value!r}')
            elif not isinstance(value, kind):
                raise SettingsError(f'{f.name} must be a {kind.__name__}, got {value!r}')
            spec_of(f).check(f.name, value)
        # Rules between fields (each field's own range is in its Spec).
        if not self.rho_min <= self.rho:
            raise SettingsError(f'rho_min must be in (0, rho={self.rho}], got {self.rho_min}')
        if not self.tau_min < self.tau_max:
            raise SettingsError(f'need 0 < tau_min < tau_max, got tau_min={self.tau_min}, '
                                f'tau_max={self.tau_max}')
        if self.tau0 > self.tau_max:
            raise SettingsError(f'tau0 must not exceed tau_max={self.tau_max}, got {self.tau0}')
        if self.step_limit_factor != 0.0 and self.step_limit_factor < 1.0:
            raise SettingsError('step_limit_factor must be 0 (no limit) or at least 1, got '
                                f'{self.step_limit_factor}')

    def replace(self, **changes) -> 'Settings':
        """Return a copy with ``changes`` applied (and validated)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise SettingsError(f'unknown settings: {sorted(unknown)}')
        return replace(self, **changes)


#: The tuned default: PFACO plus a grid local search of the iteration best.
DEFAULT = Settings()
#: The paper's PFACO (section VII's values; the rest as documented), nothing added.
PAPER_PFACO = Settings(local_search=False, coarse_cell=0.0, warm_start=False,
                       warm_repair=False, refine_tube=0, warm_patience=0,
                       coarse_shortest_route=False, patience=0)
#: The paper's classic ACO: η = 1/d_ij read literally (the step length), same budget.
#: Its ants walk until they arrive, as in classic ACO (no step limit). Nothing added,
#: as in PAPER_PFACO (an extension's switch is turned off there once).
PAPER_ACO = PAPER_PFACO.replace(algorithm='aco', aco_heuristic='step', step_limit_factor=0.0)
#: A stronger ACO baseline: η = 1/d from the candidate to the goal.
ACO_GOAL = PAPER_ACO.replace(aco_heuristic='goal')
#: Presets by name.
PRESETS = {'default': DEFAULT, 'paper_pfaco': PAPER_PFACO, 'paper_aco': PAPER_ACO,
           'aco_goal': ACO_GOAL}
