"""The figures of pfaco_plan --plot and plan_client --plot: what each panel shows."""

import os

import matplotlib
from matplotlib.figure import Figure
import numpy as np
from pfaco_ros.client import plot_received
from pfaco_ros.core.movingai import load_map
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.result import IterationStats
from pfaco_ros.core.settings import Settings
from pfaco_ros.plotting import plot_plan
import pytest

matplotlib.use('Agg')


@pytest.fixture
def saved(monkeypatch):
    """Record every figure saved, and still write it."""
    figures = []
    real = Figure.savefig

    def spy(fig, filename, **kwargs):
        figures.append(fig)
        real(fig, filename, **kwargs)

    monkeypatch.setattr(Figure, 'savefig', spy)
    return figures


def _panels(fig):
    world, convergence = fig.axes[:2]
    return world, convergence


def test_client_figure_shows_the_plan_and_the_received_convergence(paper_city, tmp_path,
                                                                   saved):
    path = np.array([[1.0, -4.0, 1.0], [3.0, 6.0, 2.0], [5.0, 17.0, 3.0]])
    history = [IterationStats(iteration=i, best_length=40.0 - i, iteration_best=41.0 - i,
                              mean_length=45.0, worst_length=50.0, arrived=5, rho=0.3,
                              elapsed=0.0) for i in range(1, 6)]
    png = tmp_path / 'client.png'
    plot_received(paper_city, path, history, str(png), title='demo')
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    world, convergence = _panels(saved[-1])
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert world.get_title() == 'demo'
    assert [t.get_text() for t in world.get_legend().get_texts()] == [f'plan {length:.2f} m']
    assert convergence.get_title() == 'convergence (from ~/convergence)'
    best, each = convergence.get_lines()[:2]
    assert list(best.get_xdata()) == [1, 2, 3, 4, 5]
    assert list(best.get_ydata()) == [39.0, 38.0, 37.0, 36.0, 35.0]
    assert list(each.get_ydata()) == [40.0, 39.0, 38.0, 37.0, 36.0]
    assert [t.get_text() for t in convergence.get_legend().get_texts()] == [
        'colony best so far (grid path)', 'iteration best']


def test_client_figure_without_samples_says_so(paper_city, tmp_path, saved):
    path = np.array([[1.0, -4.0, 1.0], [5.0, 17.0, 3.0]])
    plot_received(paper_city, path, [], str(tmp_path / 'empty.png'))
    world, convergence = _panels(saved[-1])
    assert world.get_title() == 'plan from planner_node'
    assert [t.get_text() for t in convergence.texts] == ['no convergence samples received']


def test_plan_figure_of_a_star_has_no_convergence(paper_city, tmp_path, saved):
    planner = Planner(paper_city)
    result = planner.plan(paper_city.start, paper_city.goal, planner='astar', smooth=True)
    plot_plan(paper_city, result, str(tmp_path / 'astar.png'))
    world, convergence = _panels(saved[-1])
    labels = [t.get_text() for t in world.get_legend().get_texts()]
    assert labels == [f'grid path {result.grid_length:.2f} m', f'smoothed {result.length:.2f} m']
    assert [t.get_text() for t in convergence.texts] == ['no iterations (A*)']


def test_plan_figure_of_a_colony_on_a_2d_map(benchmarks, tmp_path, saved):
    world = load_map(os.path.join(benchmarks, '2d', 'den201d.map'))
    result = Planner(world).plan([11, 23], [8, 23], planner='pfaco', seed=0,
                                 settings=Settings(ants=8, iterations=6))
    plot_plan(world, result, str(tmp_path / 'colony.png'))
    world_axes, convergence = _panels(saved[-1])
    assert world_axes.name == 'rectilinear'                  # a 2D map is drawn flat
    assert convergence.get_title() == (
        f'convergence (iteration {result.convergence_iteration()})')
    best, each = convergence.get_lines()[:2]
    assert list(best.get_xdata()) == [h.iteration for h in result.history]
    assert list(best.get_ydata()) == [h.best_length for h in result.history]
    assert list(each.get_ydata()) == [h.iteration_best for h in result.history]
    assert [t.get_text() for t in convergence.get_legend().get_texts()] == [
        'best so far', 'iteration best']
