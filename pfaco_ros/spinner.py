"""Nodes spun by a background thread, for programs that embed them (tests, benchmarks).

``planner_node`` itself spins in :mod:`pfaco_ros.node_process`; this is the helper for
the test harness and the benches' peers (soaks, signals), in one place.
"""

from __future__ import annotations

import threading
from typing import Iterable


class Spinner:
    """An executor spun by a daemon thread until :meth:`close` (multi-threaded unless threads=1).

    Parameters
    ----------
    context : rclpy.context.Context
        The context of the nodes.
    nodes : iterable of rclpy.node.Node
        The nodes to spin.
    threads : int
        Threads of a ``MultiThreadedExecutor``; 1 spins a ``SingleThreadedExecutor``.
    """

    def __init__(self, context, nodes: Iterable, threads: int = 8) -> None:
        # Imported here: a bench sets its DDS domain before anything of rclpy is loaded.
        from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

        self.executor = (SingleThreadedExecutor(context=context) if threads == 1 else
                         MultiThreadedExecutor(num_threads=threads, context=context))
        for node in nodes:
            self.executor.add_node(node)
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        # spin_once in a loop, so close() can stop the loop before the executor is shut
        # down (shutting down a MultiThreadedExecutor mid-spin races with its own pool).
        while not self._halt.is_set() and self.executor.context.ok():
            self.executor.spin_once(timeout_sec=0.1)

    @property
    def alive(self) -> bool:
        """Return True while the spinning thread runs."""
        return self._thread.is_alive()

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread (waiting up to ``timeout`` [s]) and shut the executor down."""
        self._halt.set()
        self._thread.join(timeout)
        self.executor.shutdown(timeout_sec=timeout)
