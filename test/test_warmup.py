"""The warm-up (node start, pfaco_plan, make build) prepares every compiled kernel."""

import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: The kernels Python calls (the others are compiled into these).
ENTRY_POINTS = {'pfaco_ros.core._kernels': ('walk_ants', 'straighten', 'deposit',
                                            'deposit_except', 'clamp', 'segment_verdict',
                                            'random_shortcuts'),
                'pfaco_ros.core.astar': ('_astar',)}
CHECK = """
import importlib, sys
from pfaco_ros.core.warmup import warm_up
warm_up(tuple(sys.argv[1].split(',')))
for spec in sys.argv[2:]:
    module, name = spec.split(':')
    print(spec, len(getattr(importlib.import_module(module), name).signatures))
"""


#: What the node's warm-up (its planner only) must prepare beside that planner's
#: kernels: the flight loop's plan repair runs the A* kernel after the first block.
REPAIR = {'pfaco_ros.core.astar': ('_astar',)}


@pytest.mark.parametrize('planners, kernels', [('astar,aco,pfaco', ENTRY_POINTS),
                                               ('pfaco', REPAIR)])
def test_warm_up_prepares_every_kernel_in_a_fresh_process(planners, kernels):
    specs = [f'{m}:{n}' for m, names in kernels.items() for n in names]
    env = dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get('PYTHONPATH', ''))
    out = subprocess.run([sys.executable, '-c', CHECK, planners] + specs, env=env,
                         capture_output=True,
                         text=True, timeout=300, check=True).stdout.split('\n')
    compiled = dict(line.split() for line in out if line)
    assert set(compiled) == set(specs)
    assert all(int(n) >= 1 for n in compiled.values()), compiled
