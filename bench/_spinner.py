"""One node of a benchmark spun by a background thread (the soaks' and signals' peers).

The tests have the same helper (test/planner_harness.py ``Spinner``, multi-threaded as
well): bench does not import test code and the package has no use for one, so the two
stay apart.
"""

from __future__ import annotations

import threading


class Spinner:
    """Spin ``node`` in a single-threaded executor on a daemon thread until :meth:`close`."""

    def __init__(self, context, node) -> None:
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(node)
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        # spin_once in a loop, so close() can stop it before the executor is shut down.
        while not self._halt.is_set() and self.executor.context.ok():
            self.executor.spin_once(timeout_sec=0.1)

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread (waiting up to ``timeout`` [s]) and shut the executor down."""
        self._halt.set()
        self._thread.join(timeout)
        self.executor.shutdown(timeout_sec=timeout)
