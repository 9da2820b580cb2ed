"""Node parameters: generated from Settings' field metadata, rules enforced with a reason."""

from dataclasses import fields
import math

from pfaco_ros.core.errors import SettingsError
from pfaco_ros.core.settings import Settings
from pfaco_ros.parameters import (all_specs, NodeConfig, SETTINGS_PREFIX,
                                  SETTINGS_SET_ELSEWHERE, settings_specs)
import pytest


def _values(**changes):
    values = {s.name: s.default for s in all_specs('/some/world.yaml')}
    values.update(changes)
    return values


def test_every_settings_field_is_a_parameter():
    names = {s.name for s in settings_specs()}
    expected = {SETTINGS_PREFIX + f.name for f in fields(Settings)
                if f.name not in SETTINGS_SET_ELSEWHERE}
    assert names == expected
    for spec in settings_specs():
        assert spec.description and spec.description != spec.name[len(SETTINGS_PREFIX):]
        assert spec.default == getattr(Settings(), spec.name[len(SETTINGS_PREFIX):])


def test_ranges_come_from_the_field_metadata_and_settings_enforces_them():
    specs = {s.name: s for s in settings_specs()}
    ants = specs['colony.ants'].descriptor()
    assert ants.integer_range[0].from_value == 1 and ants.integer_range[0].step == 0
    q0 = specs['colony.q0'].descriptor()
    assert (q0.floating_point_range[0].from_value, q0.floating_point_range[0].to_value) == (
        0.0, 1.0)
    # Bounded above, so that the colony stays finite (tau_max = 1e308 stalled the ants).
    for name in ('alpha', 'tau_max', 'xi_att', 'eta_rep', 'K'):
        r = specs['colony.' + name].descriptor().floating_point_range[0]
        assert math.isfinite(r.to_value) and r.to_value <= 1e6, name
    assert specs['colony.rho'].interval == '(0, 1]'
    assert 'eq. (5)' in specs['colony.xi_att'].description
    assert '[1/m]' in specs['colony.xi_att'].description
    # Every declared range is one Settings really enforces, on both sides.
    for spec in specs.values():
        d = spec.descriptor()
        for r in list(d.integer_range) + list(d.floating_point_range):
            field = spec.name[len(SETTINGS_PREFIX):]
            step = 1 if d.integer_range else 1e-3 * max(1.0, abs(r.to_value))
            for outside in (r.from_value - (1 if d.integer_range else 1e-3), r.to_value + step):
                with pytest.raises(SettingsError):
                    Settings().replace(**{field: type(spec.default)(outside)})


def test_default_config_is_valid():
    cfg = NodeConfig.from_values(_values())
    assert cfg.settings == Settings()
    assert cfg.world_file == '/some/world.yaml'
    assert cfg.planner == 'pfaco' and cfg.smooth


@pytest.mark.parametrize('changes, match', [
    ({'colony.tau_min': 20.0}, 'tau_min'),
    ({'colony.ants': 0}, 'ants'),
    ({'colony.rho_min': 0.9}, 'rho_min'),
    ({'planner': 'dijkstra'}, 'planner must be one of'),
    ({'path_orientation': 'roll'}, 'path_orientation'),
    ({'bounds_min': [0.0, 0.0]}, '3 values'),
    ({'bounds_max': [-5.0, 20.0, 6.0]}, 'must exceed'),
    ({'resolution': 0.0}, 'resolution must be positive'),
    ({'max_planning_time': math.nan}, 'max_planning_time'),
    ({'robot_radius': -1.0}, 'robot_radius'),
    ({'resolution': 0.001}, 'max_cells'),
    ({'occupied_threshold': 0}, 'occupied_threshold'),
    ({'map_frame': ''}, 'map_frame'),
    ({'seed': -2}, 'seed'),
])
def test_invalid_values_rejected_with_reason(changes, match):
    with pytest.raises(SettingsError, match=match):
        NodeConfig.from_values(_values(**changes))
