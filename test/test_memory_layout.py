"""Memory-light structures of large maps give exactly what the dense ones gave.

The sparse repulsive field equals the whole grid's field, the move masks equal the
block rule cell by cell, a seeded colony walks the same paths with the sparse field
as with a dense one, and connectivity holds with more regions than uint16 labels.
"""

import itertools
import json
import os

import numpy as np
from numpy.testing import assert_array_equal

from pfaco_ros.core import _kernels as kn
from pfaco_ros.core.colony import Colony, padded_repulsion
from pfaco_ros.core.graph import GridGraph
from pfaco_ros.core.planner import component_labels, Planner
from pfaco_ros.core.potential import repulsion_vectors, sparse_repulsion
from pfaco_ros.core.settings import PAPER_PFACO, Settings
from pfaco_ros.core.world import World
from pfaco_ros.plan import main as cli_main
import pytest


def random_world(shape, density, seed, res=0.5, radius=0.0):
    raw = np.random.default_rng(seed).random(shape) < density
    return World.from_voxels(raw, origin=np.zeros(len(shape)), resolution=res,
                             robot_radius=radius)


def dense_padded(world, eta, rho0):
    """Return the dense F_rep of the whole grid, padded by one cell, shape (cells, ndim)."""
    _, force = repulsion_vectors(world, eta_rep=eta, repulsion_range=rho0)
    out = np.zeros(tuple(n + 2 for n in world.shape) + (world.ndim,), dtype=np.float32)
    out[tuple(slice(1, -1) for _ in world.shape)] = force
    return out.reshape(-1, world.ndim)


@pytest.mark.parametrize('shape,density,rho0,slab', [
    ((23, 17, 9), 0.03, 1.3, 40),        # slabs of one or two slices: every halo matters
    ((23, 17, 9), 0.03, 1.3, 10 ** 6),   # one slab
    ((41, 29), 0.05, 2.2, 60),           # 2D
    ((1, 30, 12), 0.05, 1.1, 20),        # a single slice along the slab axis
])
def test_sparse_field_equals_the_dense_one(shape, density, rho0, slab):
    world = random_world(shape, density, seed=len(shape) + slab)
    dense = dense_padded(world, 2.0, rho0)
    flat, force = sparse_repulsion(world, eta_rep=2.0, repulsion_range=rho0, pad=1,
                                   slab_cells=slab)
    assert flat.size > 0
    rebuilt = np.zeros_like(dense)
    rebuilt[flat] = force
    assert_array_equal(rebuilt, dense)                       # the same float32 values
    assert flat.size <= np.count_nonzero(np.any(dense != 0, axis=1)) + flat.size // 10
    # The kernels' bundle: row 0 is zero, every other cell reads its own row.
    g = GridGraph(world)
    field = padded_repulsion(g, eta_rep=2.0, repulsion_range=rho0)
    assert_array_equal(field.force[field.index], dense)


@pytest.mark.parametrize('shape,rho0,slab', [((23, 17, 9), 1.3, 10 ** 6), ((41, 29), 2.2, 60),
                                             ((90, 70), 1.2, 10 ** 6)])
def test_field_at_wanted_cells_only_equals_the_dense_one_there(shape, rho0, slab):
    # A corridor's field (keep: its free cells) is cut into boxes around them.
    world = random_world(shape, 0.05, seed=len(shape))
    dense = dense_padded(world, 2.0, rho0)
    keep = np.zeros(shape, dtype=bool)
    keep[tuple(slice(n // 3, n // 3 + 4) for n in shape)] = True     # a block ...
    keep[(shape[0] // 2,) + tuple(slice(None) for _ in shape[1:])] = True   # ... and a slice
    keep &= ~world.occupied
    flat, force = sparse_repulsion(world, eta_rep=2.0, repulsion_range=rho0, pad=1,
                                   slab_cells=slab, keep=keep)
    wanted = np.zeros(tuple(n + 2 for n in shape), dtype=bool)
    wanted[tuple(slice(1, -1) for _ in shape)] = keep
    wanted = wanted.reshape(-1)
    assert flat.size > 0 and wanted[flat].all()
    rebuilt = np.zeros_like(dense)
    rebuilt[flat] = force
    assert_array_equal(rebuilt[wanted], dense[wanted])
    # No unwanted cell, nor many more than the force's non-zero ones (a few on a ridge
    # of the distance have a zero gradient but a force magnitude).
    assert flat.size <= np.count_nonzero(np.any(dense[wanted] != 0, axis=1)) + flat.size // 10


def test_no_field_where_rho0_is_shorter_than_a_cell():
    world = random_world((12, 12, 12), 0.1, seed=1, res=1.0)
    assert not np.any(dense_padded(world, 2.0, 0.8))         # free cells are >= 1 m away
    flat, _ = sparse_repulsion(world, eta_rep=2.0, repulsion_range=0.8)
    assert flat.size == 0
    assert padded_repulsion(GridGraph(world), eta_rep=2.0, repulsion_range=0.8).index.size == 1


def test_seeded_colony_same_paths_with_sparse_and_dense_field():
    world = random_world((30, 24, 8), 0.04, seed=7)
    g = GridGraph(world)
    planner = Planner(world)
    free = np.argwhere(~world.occupied & (planner.labels == planner.labels.max()))
    start, goal = free[0], free[-1]
    settings = PAPER_PFACO.replace(ants=12, iterations=6, repulsion_range=1.6, eta_rep=5.0)
    dense = dense_padded(world, settings.eta_rep, settings.repulsion_range)
    assert np.count_nonzero(np.any(dense != 0, axis=1)) > 100  # the field steers the ants
    as_dense = kn.Repulsion(np.arange(1, g.mask.size + 1, dtype=np.int32),
                            np.vstack([np.zeros((1, 3), np.float32), dense]))
    runs = []
    for field in (as_dense, padded_repulsion(g, eta_rep=settings.eta_rep,
                                             repulsion_range=settings.repulsion_range)):
        c = Colony(g, g.flat(start), g.flat(goal), settings, seed=3, repulsion=field)
        c.run()
        runs.append((c.best_path, [h.best_length for h in c.history]))
    assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]


def block_rule_masks(world):
    """Return each cell's allowed moves by the block rule, one cell at a time."""
    g = GridGraph(world)
    free = np.zeros(g.shape, dtype=bool)
    free[tuple(slice(1, -1) for _ in world.shape)] = ~world.occupied
    out = np.zeros(g.shape, dtype=np.uint32)
    for cell in itertools.product(*(range(1, n - 1) for n in g.shape)):
        for m, vec in enumerate(g.move_vecs):
            corners = itertools.product(*[(0, v) if v else (0,) for v in vec])
            if all(free[tuple(np.add(cell, e))] for e in corners):
                out[cell] |= np.uint32(1 << m)
    return g, out.reshape(-1)


@pytest.mark.parametrize('shape', [(9, 8, 7), (15, 11)])
def test_move_masks_follow_the_block_rule(shape):
    world = random_world(shape, 0.25, seed=sum(shape))
    g, expect = block_rule_masks(world)
    assert_array_equal(g.mask, expect)


def test_components_with_more_regions_than_uint16():
    occ = np.ones((600, 600), dtype=bool)
    occ[::2, ::2] = False                                    # 90,000 isolated cells
    occ[0, :] = False                                        # and one row joining them
    labels, count = component_labels(occ)
    assert count == 300 * 299 + 1 and labels.dtype == np.int32
    assert labels[0, 0] == labels[0, 598] != labels[2, 2] != labels[4, 4]
    small, n_small = component_labels(occ[:40, :40])
    assert small.dtype == np.uint16 and n_small == 20 * 19 + 1


def test_voxel_world_without_inflation_shares_its_voxels():
    world = random_world((10, 10, 10), 0.2, seed=2)
    assert world.occupied is world.raw
    grown = random_world((10, 10, 10), 0.2, seed=2, radius=0.5)
    assert grown.occupied is not grown.raw and grown.occupied.sum() > grown.raw.sum()


def test_pheromone_drawn_in_slabs_equals_one_draw(monkeypatch):
    import pfaco_ros.core.colony as colony_module
    world = random_world((20, 30, 6), 0.0, seed=0)
    g = GridGraph(world)
    settings = Settings(iterations=1, initial_jitter=0.3)
    whole = Colony(g, g.flat((1, 1, 1)), g.flat((18, 28, 4)), settings, seed=5).tau
    monkeypatch.setattr(colony_module, '_JITTER_CELLS', 7)      # many small slabs
    parts = Colony(g, g.flat((1, 1, 1)), g.flat((18, 28, 4)), settings, seed=5).tau
    assert_array_equal(whole, parts)
    assert np.ptp(whole) > 0.5                                  # the jitter is there


@pytest.mark.parametrize('slice_bytes', [16, 1 << 22])
def test_3dmap_fast_reader_equals_the_line_reader(tmp_path, monkeypatch, slice_bytes):
    import pfaco_ros.core.movingai as movingai
    rng = np.random.default_rng(4)
    cells = rng.integers(0, [13, 7, 5], size=(60, 3))
    lines = ['voxel 13 7 5'] + [' '.join(map(str, c)) for c in cells]
    lines[5:5] = ['', '  ']                                     # blank lines are skipped
    path = tmp_path / 'm.3dmap'
    path.write_bytes('\r\n'.join(lines).encode() + b'\r\n')
    monkeypatch.setattr(movingai, '_SLICE_BYTES', slice_bytes)
    fast = movingai.load_3dmap(str(path))
    assert fast.raw.sum() == len({tuple(c) for c in cells.tolist()})
    calls = []
    monkeypatch.setattr(movingai, '_voxels_fast', lambda *a: calls.append(1))
    slow = movingai.load_3dmap(str(path))
    assert calls and np.array_equal(fast.raw, slow.raw)


def test_cli_plans_a_3dmap_above_the_limit_only_with_max_cells(benchmarks, capsys):
    simple = os.path.join(benchmarks, '3d', 'Simple.3dmap')       # 105 x 132 x 105 voxels
    args = ['--map', simple, '--planner', 'astar', '--json', '--start', '3', '3', '3',
            '--goal', '90', '120', '90']
    assert cli_main(args + ['--max-cells', '1000000']) == 1
    out = json.loads(capsys.readouterr().out)
    assert out['error'] == 'WORLD_TOO_LARGE' and '--max-cells' in out['message']
    assert cli_main(args + ['--max-cells', str(105 * 132 * 105)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['success'] and out['path'][0] == [3.0, 3.0, 3.0]


def test_a_3dmap_above_the_limit_is_refused_from_its_header(benchmarks, monkeypatch):
    # The line-by-line reader took 19 s to refuse a 6e7-voxel map (bench/large3d.py --cli).
    from pfaco_ros.core import movingai
    from pfaco_ros.core.errors import WorldTooLargeError
    calls = []
    monkeypatch.setattr(movingai, '_read_lines', lambda *a: calls.append(1) or [])
    simple = os.path.join(benchmarks, '3d', 'Simple.3dmap')       # 105 x 132 x 105 voxels
    with pytest.raises(WorldTooLargeError, match='105 x 132 x 105 voxels'):
        movingai.load_3dmap(simple, max_cells=1_000_000)
    assert not calls, 'read line by line before refusing'


def test_small_pages_turns_numpys_huge_pages_off():
    from numpy._core.multiarray import _set_madvise_hugepage
    from pfaco_ros.core.pages import small_pages
    before = _set_madvise_hugepage(True)
    try:
        assert small_pages()
        assert _set_madvise_hugepage(False) is False        # it was off
    finally:
        _set_madvise_hugepage(before)
