"""Planner settings: one frozen dataclass, with the paper's presets.

Every field carries its unit and its equation. ``validate()`` runs on
construction, so an invalid value can never reach the colony.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
import math

from .errors import SettingsError

ALGORITHMS = ('aco', 'pfaco')
#: Upper limits of a run's budget (memory per iteration grows with the ants).
MAX_ANTS = 100_000
MAX_ITERATIONS = 1_000_000
ACO_HEURISTICS = ('goal', 'step')


@dataclass(frozen=True)
class Settings:
    """Settings of one colony run (ACO or PFACO).

    The defaults are the documented, tuned PFACO; :data:`PAPER_PFACO` and
    :data:`PAPER_ACO` hold the paper's values. See docs/algorithm.md for every
    interpretation.
    """

    algorithm: str = 'pfaco'
    """'pfaco' (sections V-VI) or 'aco' (section III, the baseline)."""
    ants: int = 50
    """Ants per iteration, M [-]."""
    iterations: int = 50
    """Iterations, N_c,max [-]."""
    alpha: float = 0.5
    """Pheromone exponent α, eqs. (1)-(2) [-]."""
    beta: float = 0.5
    """Heuristic exponent β, eqs. (1)-(2) [-]."""
    q0: float = 0.9
    """Probability of the greedy choice in eq. (1) [-], in [0, 1]."""
    Q: float = 0.0
    """Pheromone intensity Q of eq. (4) [m]; 0 = auto: Q_auto_factor × start-goal distance."""
    Q_auto_factor: float = 25.0
    """Q for Q = 0, per metre of start-goal distance (paper_city: 25 × 21.5 m ≈ 540) [-]."""
    tau_min: float = 0.01
    """Lower pheromone bound τ_min, section V-C [-]."""
    tau_max: float = 15.0
    """Upper pheromone bound τ_max, section V-C [-]."""
    tau_reset_factor: float = 0.4
    """τ below τ_min is reset to factor·(τ_min + τ_max), section V-C [-]."""
    tau_shrink: float = 0.6
    """τ above τ_max is multiplied by this, section V-C ("set as 0.6") [-]."""
    aco_heuristic: str = 'goal'
    """ACO's η = 1/d: d from the candidate to the goal ('goal') or the step length ('step')."""
    # --- PFACO: potential field, eqs. (5)-(9)
    K: float = 100.0
    """Weight of the potential-field term, q = K·exp(cos θ), eq. (8) [-]."""
    xi_att: float = 1.0
    """Attraction gain ξ of eq. (5) [1/m]."""
    eta_rep: float = 1.0
    """Repulsion gain η of eq. (6) [m]."""
    repulsion_range: float = 0.8
    """Influence range ρ0 of the obstacles in eq. (6) [m]."""
    decay: float = 4.0
    """Heuristic decay ξ > 1: the field's contrast falls to 1/ξ at the last iteration [-]."""
    # --- PFACO: initial pheromone, eq. (8) (second of that number)
    corridor_pheromone: float = 3.0
    """Initial pheromone C > 1 in the start-goal corridor A [-]."""
    corridor_margin: float = 0.0
    """The corridor slab A is grown by this on both sides [m]."""
    initial_jitter: float = 0.1
    """Step 2 "randomly": initial τ times U(1 - jitter, 1 + jitter) [-]."""
    # --- PFACO: updates, eqs. (10)-(11)
    local_rate: float = 0.02
    """Local update rate λ of eq. (10) [-], in (0, 1)."""
    tau0: float = 0.01
    """τ0 of eq. (10), "a constant nearly 0" [-]."""
    worst_penalty: float = 0.05
    """ε of eq. (11): the worst path loses ε·L_worst/L_best [-]."""
    rho: float = 0.3
    """Initial (and ACO's constant) evaporation ρ of eq. (3) [-], in (0, 1]."""
    rho_decay: float = 0.95
    """γ < 1 of the adaptive evaporation, eq. (11b) [-]."""
    rho_min: float = 0.05
    """Floor of the adaptive evaporation [-]."""
    rho_reset_iteration: int = 25
    """R of eq. (11b): at iteration R, ρ returns to its initial value [-]."""
    # --- ants that get stuck, and engineering
    step_limit_factor: float = 1.5
    """Once a path is known, abandon an ant after factor × (best path moves) steps;
    0 = never (classic ACO: every ant walks until it arrives) [-]."""
    local_search: bool = True
    """Straighten the best ants' paths on the grid each iteration (not in the paper)."""
    local_search_ants: int = 1
    """How many of the shortest ants of an iteration get the local search [-]."""
    elitist: bool = True
    """Deposit on the best-so-far path (True) or the iteration best (False)."""
    time_budget: float = 0.0
    """Stop after this wall time with the best path so far; 0 = no limit [s]."""
    # --- replanning (not in the paper): docs/algorithm.md, "Warm start"
    warm_start: bool = True
    """A replan on the same grid starts from the previous run's pheromone (not in the paper)."""
    warm_evaporation: float = 0.5
    """Warm start: the previous pheromone is multiplied by 1 - this, in [0, 1] [-]."""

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
            elif kind in (bool, str) and not isinstance(value, kind):
                raise SettingsError(f'{f.name} must be a {kind.__name__}, got {value!r}')
        if self.algorithm not in ALGORITHMS:
            raise SettingsError(f'algorithm must be one of {ALGORITHMS}, '
                                f'got {self.algorithm!r}')
        if self.aco_heuristic not in ACO_HEURISTICS:
            raise SettingsError(f'aco_heuristic must be one of {ACO_HEURISTICS}, '
                                f'got {self.aco_heuristic!r}')
        _at_least(self, 'ants', 1)
        _at_least(self, 'iterations', 1)
        if self.ants > MAX_ANTS or self.iterations > MAX_ITERATIONS:
            raise SettingsError(f'at most {MAX_ANTS} ants and {MAX_ITERATIONS} iterations, got '
                                f'{self.ants} and {self.iterations}')
        _at_least(self, 'rho_reset_iteration', 0)
        _at_least(self, 'local_search_ants', 1)
        for name in ('alpha', 'beta', 'Q', 'Q_auto_factor', 'K', 'xi_att', 'eta_rep',
                     'repulsion_range',
                     'corridor_margin', 'tau0', 'worst_penalty', 'time_budget'):
            if getattr(self, name) < 0:
                raise SettingsError(f'{name} must not be negative, got {getattr(self, name)}')
        for name in ('q0', 'initial_jitter', 'tau_reset_factor', 'warm_evaporation'):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise SettingsError(f'{name} must be in [0, 1], got {getattr(self, name)}')
        for name in ('local_rate', 'tau_shrink', 'rho_decay'):
            if not 0.0 < getattr(self, name) < 1.0:
                raise SettingsError(f'{name} must be in (0, 1), got {getattr(self, name)}')
        if not 0.0 < self.rho <= 1.0:
            raise SettingsError(f'rho must be in (0, 1], got {self.rho}')
        if not 0.0 < self.rho_min <= self.rho:
            raise SettingsError(f'rho_min must be in (0, rho={self.rho}], got {self.rho_min}')
        if not 0.0 < self.tau_min < self.tau_max:
            raise SettingsError(f'need 0 < tau_min < tau_max, got tau_min={self.tau_min}, '
                                f'tau_max={self.tau_max}')
        if self.tau0 > self.tau_max:
            raise SettingsError(f'tau0 must not exceed tau_max={self.tau_max}, got {self.tau0}')
        if self.corridor_pheromone < 1.0:
            raise SettingsError('corridor_pheromone C must be at least 1 (the paper: C > 1), '
                                f'got {self.corridor_pheromone}')
        if self.decay < 1.0:
            raise SettingsError(f'decay must be at least 1 (the paper: ξ > 1), got {self.decay}')
        if self.step_limit_factor != 0.0 and self.step_limit_factor < 1.0:
            raise SettingsError('step_limit_factor must be 0 (no limit) or at least 1, got '
                                f'{self.step_limit_factor}')

    def replace(self, **changes) -> 'Settings':
        """Return a copy with ``changes`` applied (and validated)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise SettingsError(f'unknown settings: {sorted(unknown)}')
        return replace(self, **changes)


def _at_least(s: Settings, name: str, low: int) -> None:
    value = getattr(s, name)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise SettingsError(f'{name} must be an integer >= {low}, got {value!r}')


#: The tuned default: PFACO plus a grid local search of the iteration best.
DEFAULT = Settings()
#: The paper's PFACO (section VII's values; the rest as documented), nothing added.
PAPER_PFACO = Settings(local_search=False, warm_start=False)
#: The paper's classic ACO: η = 1/d_ij read literally (the step length), same budget.
#: Its ants walk until they arrive, as in classic ACO (no step limit).
PAPER_ACO = Settings(algorithm='aco', aco_heuristic='step', local_search=False,
                     step_limit_factor=0.0, warm_start=False)
#: A stronger ACO baseline: η = 1/d from the candidate to the goal.
ACO_GOAL = Settings(algorithm='aco', aco_heuristic='goal', local_search=False,
                    step_limit_factor=0.0, warm_start=False)
#: Presets by name.
PRESETS = {'default': DEFAULT, 'paper_pfaco': PAPER_PFACO, 'paper_aco': PAPER_ACO,
           'aco_goal': ACO_GOAL}
