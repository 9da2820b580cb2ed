"""The node's parameters: declarations with descriptors, and their validation.

The colony settings are not listed here: they are declared from the fields of
:class:`pfaco_ros.core.settings.Settings` (name ``colony.<field>``, type from the default),
each with the description, unit, equation and range of its field's
:class:`~pfaco_ros.core.settings.Spec`, so a field added to the core becomes a parameter.
Every rule between fields (``tau_min < tau_max``, ``rho_min <= rho``, ...) is checked by
constructing ``Settings``, whose message becomes the rejection reason.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import math
from typing import Any, List, Mapping, Optional, Tuple

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)

from .core.errors import SettingsError, WorldError
from .core.planner import PLANNERS
from .core.scheduler import FlightSettings, usable_cores
from .core.settings import Settings, spec_of
from .core.world import check_bounds, DEFAULT_MAX_CELLS, grid_shape

#: Prefix of the parameters generated from :class:`Settings`.
SETTINGS_PREFIX = 'colony.'
#: Settings fields that other node parameters set (``planner``, ``max_planning_time``).
SETTINGS_SET_ELSEWHERE = ('algorithm', 'time_budget')
#: Accepted values of ``path_orientation``.
PATH_ORIENTATIONS = ('yaw_pitch', 'yaw')

_INT_MAX = 2 ** 63 - 1


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter."""

    name: str
    default: Any
    description: str
    read_only: bool = False
    low: Optional[float] = None
    high: Optional[float] = None
    additional_constraints: str = ''
    #: The exact interval, e.g. '(0, 1]', where it is not closed ('' = low .. high).
    interval: str = ''

    def descriptor(self) -> ParameterDescriptor:
        """Return the ParameterDescriptor of this parameter (ranges with step 0)."""
        d = ParameterDescriptor(name=self.name, description=self.description,
                                read_only=self.read_only,
                                additional_constraints=self.additional_constraints)
        if self.low is None and self.high is None:
            return d
        if isinstance(self.default, bool):
            return d
        if isinstance(self.default, int):
            low = int(self.low) if self.low is not None else -_INT_MAX
            high = int(self.high) if self.high is not None else _INT_MAX
            d.integer_range = [IntegerRange(from_value=low, to_value=high, step=0)]
        elif isinstance(self.default, float):
            low = float(self.low) if self.low is not None else -math.inf
            high = float(self.high) if self.high is not None else math.inf
            d.floating_point_range = [FloatingPointRange(from_value=low, to_value=high,
                                                         step=0.0)]
        return d


def node_specs(default_world: str = '') -> List[ParamSpec]:
    """Return the node's own parameters (everything but the colony settings)."""
    default = Settings()
    b_min, b_max = [-2.0, -6.0, 0.0], [10.0, 20.0, 6.0]
    return [
        ParamSpec('planner', default.algorithm,
                  'Planner to run: pfaco (the paper), aco (the baseline) or astar '
                  '(optimal on the grid, for reference).',
                  additional_constraints='one of ' + ', '.join(PLANNERS)),
        ParamSpec('seed', 0, 'Random seed of the colony; the same seed gives the same path. '
                  '-1: a fresh seed for every plan.', low=-1, high=2 ** 31 - 1),
        ParamSpec('max_planning_time', 10.0,
                  'Wall time limit of one plan [s]; when it runs out the best path so far '
                  'is returned (WARN), or TIMEOUT if there is none. 0: no limit.',
                  low=0.0, high=3600.0),
        ParamSpec('smooth', True, 'Shortcut the grid path into an any-angle path (each '
                  'shortcut checked by a compiled test stricter than fcl, on the voxels or '
                  'the boxes, and by fcl where it is unsure; the result likewise) before '
                  'publishing it.'),
        ParamSpec('path_orientation', 'yaw_pitch',
                  "Orientation of each pose of the plan: 'yaw_pitch' faces the direction of "
                  "travel in 3D, 'yaw' only turns about z (level). The last pose takes the "
                  "goal's orientation.",
                  additional_constraints='one of ' + ', '.join(PATH_ORIENTATIONS)),
        ParamSpec('goal_tolerance', 0.0,
                  'For goals from the goal_pose topic: a goal inside an obstacle (or not '
                  'reachable) is moved to the nearest reachable free cell within this '
                  'distance [m]. The service uses its request tolerance. The active goal '
                  'counts as reached within it (within half a cell when 0).', low=0.0,
                  high=1000.0),
        ParamSpec('map_frame', 'map',
                  'The planning frame. Maps, obstacles, start and goal must be in it (an '
                  'empty frame_id counts as this frame); the plan is published in it.',
                  read_only=True),
        ParamSpec('world_file', default_world,
                  'World file planned on until a map, obstacles or obstacle_markers message '
                  'arrives: a YAML world, a map_server map (.yaml + image) or an OctoMap '
                  '(.bt, .ot), see docs/world_format.md; default: the installed '
                  'paper_city.yaml. Empty: none.', read_only=True),
        ParamSpec('robot_radius', 0.3,
                  'Clearance [m] kept from obstacles of worlds built from messages (map, '
                  'obstacles, obstacle_markers) and from map_server and OctoMap files. A '
                  'YAML world file sets its own.', low=0.0, high=100.0),
        ParamSpec('bounds_min', b_min, 'Lower corner [x, y, z] of the planning volume for '
                  'obstacles and obstacle_markers [m].'),
        ParamSpec('bounds_max', b_max, 'Upper corner [x, y, z] of the planning volume for '
                  'obstacles and obstacle_markers [m].'),
        ParamSpec('resolution', 0.5, 'Voxel edge for obstacles and obstacle_markers [m]; '
                  'for an OctoMap world_file, rounded down to the tree resolution times a '
                  'power of two (at least the tree resolution).', low=0.0, high=1000.0),
        ParamSpec('max_cells', DEFAULT_MAX_CELLS,
                  'Refuse (before allocating) any world with more cells than this.',
                  low=1, high=_INT_MAX),
        ParamSpec('occupied_threshold', 65,
                  'An OccupancyGrid (or map_server map) cell is an obstacle when its value '
                  'is at least this.', low=1, high=100),
        ParamSpec('allow_unknown', True,
                  'Plan through unknown (-1) OccupancyGrid (or map_server map) cells (true) '
                  'or treat them as obstacles (false).'),
        ParamSpec('allow_unknown_3d', False,
                  'Plan through unknown voxels of an OctoMap world_file (true) or treat them '
                  'as obstacles (false, the default: never leave the scanned space).'),
        # --- the flight loop (docs/ros_interface.md, "The flight loop")
        ParamSpec('track_service_goals', False,
                  'A plan_path call also becomes the active goal (like a goal_pose goal): '
                  'its plan is monitored and replanned as the world changes.'),
        ParamSpec('monitor_period', 0.05,
                  'New worlds are checked against the rest of the active plan at most this '
                  'often [s]; a blocked plan is replanned at once from the vehicle.',
                  low=0.0, high=3600.0),
        ParamSpec('replan_period', 0.0,
                  'A periodic replan of the active goal from the vehicle runs this often '
                  '[s]; its plan is taken only if shorter by switch_threshold. 0: never.',
                  low=0.0, high=3600.0),
        ParamSpec('switch_threshold', 0.05,
                  'A periodic replan replaces the active plan only if shorter than its '
                  'rest by more than this fraction [-].', low=0.0, high=1.0),
        ParamSpec('anytime', False,
                  'Publish the first valid path on plan as soon as it exists (a warm '
                  "replan's repaired previous path, else an ant's), then improvements at "
                  'most every anytime_period s; the final plan last.'),
        ParamSpec('anytime_period', 0.1,
                  'With anytime: at most one improved path per this period on plan [s].',
                  low=0.0, high=3600.0),
        ParamSpec('planner_threads', 0,
                  'Plans that run at the same time, one per thread (service calls, a topic '
                  'goal, replans); the compiled kernels release the interpreter, so each '
                  'thread can use a core. 0: the number of CPU cores this process may use. '
                  'The thread count never changes a plan (same seed, same path).',
                  read_only=True, low=0, high=64),
        ParamSpec('lifecycle', False,
                  'A managed (lifecycle) node, as Nav2 servers are: ~/change_state, '
                  '~/get_state, ~/get_available_transitions; it plans only when active '
                  '(docs/ros_interface.md, Lifecycle). False: always active, no lifecycle '
                  'services.', read_only=True),
        ParamSpec('autostart', True,
                  'With lifecycle: configure and activate the node at start (false: it '
                  'waits unconfigured for configure on ~/change_state).', read_only=True),
    ]


def settings_specs() -> List[ParamSpec]:
    """Return one parameter per :class:`Settings` field (but those set elsewhere).

    ROS ranges are closed: an open bound (``(0, 1)``) is declared as its closed
    neighbour and the endpoint itself is refused by ``Settings`` with the interval.
    """
    out = []
    for f in fields(Settings):
        if f.name in SETTINGS_SET_ELSEWHERE:
            continue
        spec = spec_of(f)
        out.append(ParamSpec(SETTINGS_PREFIX + f.name, f.default, spec.text(), low=spec.low,
                             high=spec.high, interval=spec.interval(),
                             additional_constraints=(
                                 'one of ' + ', '.join(spec.choices) if spec.choices else '')))
    return out


def all_specs(default_world: str = '') -> List[ParamSpec]:
    """Return every parameter the node declares."""
    return node_specs(default_world) + settings_specs()


@dataclass(frozen=True)
class NodeConfig:
    """The validated parameter values, copied once into the core's types."""

    planner: str
    settings: Settings
    seed: int
    max_planning_time: float
    smooth: bool
    path_orientation: str
    goal_tolerance: float
    map_frame: str
    world_file: str
    robot_radius: float
    bounds_min: Tuple[float, ...]
    bounds_max: Tuple[float, ...]
    resolution: float
    max_cells: int
    occupied_threshold: int
    allow_unknown: bool
    allow_unknown_3d: bool
    flight: FlightSettings
    anytime: bool
    anytime_period: float
    planner_threads: int
    """Planner threads to start (0 in the parameter: the usable cores)."""
    lifecycle: bool
    autostart: bool

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'NodeConfig':
        """Validate parameter values; raise :class:`SettingsError` with the reason."""
        v = dict(values)
        planner = v['planner']
        if planner not in PLANNERS:
            raise SettingsError(f"planner must be one of {', '.join(PLANNERS)}, got "
                                f'{planner!r}')
        if v['path_orientation'] not in PATH_ORIENTATIONS:
            raise SettingsError(f"path_orientation must be one of {', '.join(PATH_ORIENTATIONS)}"
                                f", got {v['path_orientation']!r}")
        for name in ('max_planning_time', 'robot_radius', 'goal_tolerance',
                     'monitor_period', 'replan_period', 'anytime_period'):
            x = v[name]
            if not math.isfinite(x) or x < 0.0:
                raise SettingsError(f'{name} must be a finite number >= 0, got {x}')
        if not v['map_frame']:
            raise SettingsError('map_frame must not be empty')
        if v['max_cells'] < 1:
            raise SettingsError(f"max_cells must be at least 1, got {v['max_cells']}")
        try:
            lo, hi, _ = check_bounds(v['bounds_min'], v['bounds_max'], v['resolution'],
                                     names=('bounds_min', 'bounds_max'), ndim=3)
            grid_shape(lo, hi, v['resolution'], v['max_cells'])
        except WorldError as exc:   # the same rule as for worlds, in the node's words
            raise SettingsError(f"bounds_min..bounds_max at resolution {v['resolution']} m: "
                                f'{exc}') from exc
        if not 1 <= v['occupied_threshold'] <= 100:
            raise SettingsError('occupied_threshold must be in 1..100, got '
                                f"{v['occupied_threshold']}")
        if not 0.0 <= v['switch_threshold'] <= 1.0:
            raise SettingsError(f"switch_threshold must be in [0, 1], got {v['switch_threshold']}")
        if v['seed'] < -1:
            raise SettingsError(f"seed must be >= -1, got {v['seed']}")
        changes = {name[len(SETTINGS_PREFIX):]: value for name, value in v.items()
                   if name.startswith(SETTINGS_PREFIX)}
        try:
            settings = Settings(**changes)
        except TypeError as exc:
            raise SettingsError(str(exc)) from exc
        return cls(planner=planner, settings=settings, seed=int(v['seed']),
                   max_planning_time=float(v['max_planning_time']), smooth=bool(v['smooth']),
                   path_orientation=v['path_orientation'],
                   goal_tolerance=float(v['goal_tolerance']), map_frame=v['map_frame'],
                   world_file=v['world_file'], robot_radius=float(v['robot_radius']),
                   bounds_min=tuple(float(x) for x in lo),
                   bounds_max=tuple(float(x) for x in hi), resolution=float(v['resolution']),
                   max_cells=int(v['max_cells']),
                   occupied_threshold=int(v['occupied_threshold']),
                   allow_unknown=bool(v['allow_unknown']),
                   allow_unknown_3d=bool(v['allow_unknown_3d']),
                   flight=FlightSettings(
                       track_service_goals=bool(v['track_service_goals']),
                       monitor_period=float(v['monitor_period']),
                       replan_period=float(v['replan_period']),
                       switch_threshold=float(v['switch_threshold'])),
                   anytime=bool(v['anytime']), anytime_period=float(v['anytime_period']),
                   planner_threads=int(v['planner_threads']) or usable_cores(),
                   lifecycle=bool(v['lifecycle']), autostart=bool(v['autostart']))


def check_change(values: Mapping[str, Any], params) -> SetParametersResult:
    """Return whether the parameters ``params`` set over ``values`` give a valid config.

    Never raises: an exception would go back into rclpy's parameter service. The reason of
    a refusal is the :class:`SettingsError` message (or the bad value's error).
    """
    changed = dict(values)
    for p in params:
        if p.name in changed:
            changed[p.name] = p.value
    try:
        NodeConfig.from_values(changed)
    except SettingsError as exc:
        return SetParametersResult(successful=False, reason=str(exc))
    except (TypeError, ValueError, KeyError) as exc:
        return SetParametersResult(successful=False, reason=f'invalid value: {exc!r}')
    return SetParametersResult(successful=True)


def change_text(params) -> str:
    """Return the log line of applied parameter changes."""
    return ('parameters changed: ' + ', '.join(f'{p.name}={p.value}' for p in params)
            + ' (used from the next plan or message)')


def markdown_table(default_world: str = '<share>/config/worlds/paper_city.yaml') -> str:
    """Return the parameter table of docs/ros_interface.md (name, type, default, range)."""
    rows = ['| name | type | default | range | description |', '|---|---|---|---|---|']
    for spec in all_specs(default_world):
        kind = {bool: 'bool', int: 'int', float: 'double', str: 'string',
                list: 'double[]'}[type(spec.default)]
        d = spec.descriptor()
        if spec.interval:
            rng = spec.interval
        elif d.integer_range:
            r = d.integer_range[0]
            rng = f'{r.from_value} .. ' + ('' if r.to_value == _INT_MAX else f'{r.to_value}')
        elif d.floating_point_range:
            r = d.floating_point_range[0]
            rng = (('' if math.isinf(r.from_value) else f'{r.from_value:g} ') + '.. '
                   + ('' if math.isinf(r.to_value) else f'{r.to_value:g}'))
        else:
            rng = spec.additional_constraints
        default = str(spec.default).lower() if isinstance(spec.default, bool) else spec.default
        note = ' (read-only)' if spec.read_only else ''
        rows.append(f'| `{spec.name}` | {kind} | `{default}` | {rng} | '
                    f'{spec.description}{note} |')
    return '\n'.join(rows)


if __name__ == '__main__':
    print(markdown_table())
