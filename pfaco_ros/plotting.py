"""Figures of a plan: the world with the path, and the convergence curve (matplotlib)."""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .core.result import PlanResult
from .core.world import World


def _box_faces(lo: np.ndarray, hi: np.ndarray):
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    c = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
    idx = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 3, 7, 4]]
    return [c[i] for i in idx]


def draw_world(ax, world: World, paths: Sequence[np.ndarray] = (),
               labels: Sequence[str] = (), colors: Optional[Sequence[str]] = None) -> None:
    """Draw obstacles and paths on ``ax`` (a 3D axis for 3D worlds)."""
    colors = colors or ['tab:red', 'tab:blue', 'tab:green', 'tab:orange', 'tab:purple']
    if world.ndim == 3:
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        faces = []
        for lo, hi in world.obstacle_boxes():
            faces.extend(_box_faces(lo, hi))
        if faces:
            ax.add_collection3d(Poly3DCollection(faces, facecolor='0.6', edgecolor='0.3',
                                                 alpha=0.25, linewidth=0.3))
        for k, path in enumerate(paths):
            p = np.asarray(path)
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colors[k % len(colors)], lw=2,
                    label=labels[k] if k < len(labels) else None)
            ax.scatter(*p[0], color='green', s=30)
            ax.scatter(*p[-1], color='black', s=30)
        ax.set_xlim(world.origin[0], world.upper[0])
        ax.set_ylim(world.origin[1], world.upper[1])
        ax.set_zlim(world.origin[2], world.upper[2])
        ax.set_box_aspect(tuple(world.upper - world.origin))
        ax.set_xlabel('x [m]')
        ax.set_ylabel('y [m]')
        ax.set_zlabel('z [m]')
    else:
        ext = [world.origin[0], world.upper[0], world.origin[1], world.upper[1]]
        ax.imshow(world.occupied.T, origin='lower', extent=ext, cmap='Greys', alpha=0.6,
                  interpolation='nearest')
        for k, path in enumerate(paths):
            p = np.asarray(path)
            ax.plot(p[:, 0], p[:, 1], color=colors[k % len(colors)], lw=2,
                    label=labels[k] if k < len(labels) else None)
        ax.set_aspect('equal')
        ax.set_xlabel('x')
        ax.set_ylabel('y')
    if labels:
        ax.legend(loc='upper left', fontsize=8)


def plot_plan(world: World, result: PlanResult, filename: str) -> None:
    """Write a PNG with the path in the world and, for a colony, its convergence."""
    paths, labels = [result.grid_path], [f'grid path {result.grid_length:.2f} m']
    if result.path is not result.grid_path:
        paths.append(result.path)
        labels.append(f'smoothed {result.length:.2f} m')
    write_figure(world, paths, labels, f'{result.planner}: {world.name or "world"}',
                 result.history, filename, best_label='best so far',
                 convergence_title=f'convergence (iteration {result.convergence_iteration()})',
                 no_history='no iterations (A*)')


def write_figure(world: World, paths: Sequence[np.ndarray], labels: Sequence[str], title: str,
                 history: Sequence, filename: str, *, best_label: str,
                 convergence_title: str, no_history: str) -> None:
    """Write a PNG: ``paths`` [m] in ``world`` on the left, ``history`` on the right.

    ``history`` holds objects with ``iteration``, ``best_length`` and ``iteration_best``
    (:class:`~pfaco_ros.core.result.IterationStats`); without any, the right panel says
    ``no_history``.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection='3d' if world.ndim == 3 else None)
    draw_world(ax, world, list(paths), list(labels))
    ax.set_title(title)
    ax2 = fig.add_subplot(1, 2, 2)
    if history:
        it = [h.iteration for h in history]
        ax2.plot(it, [h.best_length for h in history], label=best_label)
        ax2.plot(it, [h.iteration_best for h in history], '.', label='iteration best')
        ax2.set_xlabel('iteration')
        ax2.set_ylabel('path length [m]')
        ax2.legend()
        ax2.set_title(convergence_title)
    else:
        ax2.text(0.5, 0.5, no_history, ha='center', va='center')
        ax2.set_axis_off()
    fig.tight_layout()
    fig.savefig(filename, dpi=110)
    plt.close(fig)
