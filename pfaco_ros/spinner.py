"""Executors: the one ``planner_node`` spins, and nodes spun by a background thread.

``planner_node`` itself spins in :mod:`pfaco_ros.node_process` with
:func:`node_executor`; :class:`Spinner` is the helper for the test harness and the
benches' peers (soaks, signals), in one place.
"""

from __future__ import annotations

import threading
from typing import Iterable


def node_executor(context=None):
    """Return the executor of the planner node: rclpy's ``EventsExecutor``.

    Why not ``MultiThreadedExecutor``: it rebuilds its wait set in Python on every wake-up
    (every subscription, service, QoS event handler and guard condition of the node,
    several wake-ups per message), in the main thread, holding the interpreter; in 200 Hz
    goal bursts that was 58 % of the samples that held it, and a goal waited for it
    before its callback (docs/robustness.md, "Goal latency"). The ``EventsExecutor`` is
    told by DDS which entity has work and runs only that callback. It is single-threaded:
    the node's callbacks that may take long hand their work to threads
    (:mod:`pfaco_ros.offload`).
    """
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


class Spinner:
    """An executor spun by a daemon thread until :meth:`close`.

    Parameters
    ----------
    context : rclpy.context.Context
        The context of the nodes.
    nodes : iterable of rclpy.node.Node
        The nodes to spin.
    threads : int
        Threads of a ``MultiThreadedExecutor``; 1 spins a ``SingleThreadedExecutor``.
    events : bool
        Spin :func:`node_executor` instead (the planner node's, as ``planner_node`` does);
        ``threads`` is then ignored.
    """

    def __init__(self, context, nodes: Iterable, threads: int = 8, *,
                 events: bool = False) -> None:
        # Imported here: a bench sets its DDS domain before anything of rclpy is loaded.
        from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

        if events:
            self.executor = node_executor(context)
        elif threads == 1:
            self.executor = SingleThreadedExecutor(context=context)
        else:
            self.executor = MultiThreadedExecutor(num_threads=threads, context=context)
        self._context = context
        for node in nodes:
            self.executor.add_node(node)
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        # spin_once in a loop, so close() can stop the loop before the executor is shut
        # down (shutting down a MultiThreadedExecutor mid-spin races with its own pool).
        from rclpy.executors import ExternalShutdownException
        while not self._halt.is_set() and self._context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:    # the EventsExecutor's way to say so
                return

    @property
    def alive(self) -> bool:
        """Return True while the spinning thread runs."""
        return self._thread.is_alive()

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread (waiting up to ``timeout`` [s]) and shut the executor down."""
        self._halt.set()
        self._thread.join(timeout)
        self.executor.shutdown(timeout_sec=timeout)
