"""The ``planner_node`` process: signals, the spin loop and a shutdown that cannot hang.

Why not ``rclpy.init()`` + ``executor.spin()``: rclpy 7.1.6's signal handler (a C++
thread started by ``install_signal_handlers``) first triggers the executors' SIGINT guard
condition and only then shuts the contexts down. An executor woken in between still sees
a valid context, finds no callback behind the guard condition and goes back into
``rcl_wait`` with no timeout; the context shutdown wakes nobody (it is rcl's, not
``Context.shutdown()``, so the executor's ``on_shutdown(wake)`` never runs) and the
process waits for a second signal. In a terminal, Python's ``KeyboardInterrupt`` from its
own SIGINT handler hides the race; SIGTERM, and SIGINT when a script's ``cmd &`` started
the node with SIGINT ignored, depend on it alone (docs/robustness.md, "Signals").

So here rclpy installs no handler (``SignalHandlerOptions.NO``). Ours only set an event,
before the heavy imports, so a signal during start-up is a plain stop too; the main thread
spins with a timeout and checks the event between waits, so no wake-up can be missed. The
stop then runs the node's clean path (cancel the plan, answer waiting calls, join the
worker, destroy the node, shut the context down). If that has not finished
``FORCED_EXIT_AFTER`` seconds after the signal, or a second signal comes, the process
exits by force: 0 when no plan was running any more (the planner thread had ended, or was
only loading numba's kernels or preparing a world, which nobody waits for), 1 when a plan
still ran.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Callable, List, Optional, Sequence

#: Longest single wait of the spin loop [s]: a stop request is seen within this time.
SPIN_PERIOD = 0.1
#: How long a thread may hold the interpreter before another one waiting for it gets it
#: [s] (Python's default is 5 ms). The executor's threads wait for the interpreter while
#: the planner thread or a map conversion runs Python; with 5 ms slices a goal waited
#: p99 206-218 ms, at most 0.45-0.68 s between its publication and its callback (200 Hz
#: bursts beside a map at 5 Hz, bench/storm_timeline.py); with 0.5 ms, p99 63-75 ms, at
#: most 129-146 ms (docs/robustness.md, "Goal latency").
GIL_SWITCH_INTERVAL = 0.0005
#: Seconds after the first signal at which the process exits by force if the clean stop
#: has not finished (a last resort: the clean path takes well under a second).
FORCED_EXIT_AFTER = 1.5


class StopRequest:
    """SIGINT and SIGTERM turned into an event; a second signal or a stall forces the exit."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: Optional[int] = None
        #: Returns True once no plan runs (the planner thread has ended, or it only warms
        #: up or prepares a world, which nobody waits for).
        self.planning_stopped: Callable[[], bool] = lambda: True
        self._timer: Optional[threading.Timer] = None

    def install(self) -> None:
        """Handle SIGINT and SIGTERM in Python, also when SIGINT was inherited as ignored."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda signum, frame: self.request(signum))

    def request(self, signum: int) -> None:
        """Ask for the stop (a signal came); a second request forces the exit."""
        if self.event.is_set():          # a second signal: the user insists
            self.force_exit('a second signal')
        self.signum = signum
        self.event.set()
        self._timer = threading.Timer(FORCED_EXIT_AFTER, self.force_exit,
                                      args=(f'no clean stop within {FORCED_EXIT_AFTER} s',))
        self._timer.daemon = True
        self._timer.start()

    def finished(self) -> None:
        """Cancel the forced exit: the clean stop is done."""
        if self._timer is not None:
            self._timer.cancel()

    def force_exit(self, why: str) -> None:
        """Exit now: 0 if no plan was running any more, else 1."""
        try:
            stopped = self.planning_stopped()
        except Exception:   # the node is half built or half destroyed: nothing runs there
            stopped = True
        code = 0 if stopped else 1
        try:
            sys.stdout.flush()
            sys.stderr.write(f'planner_node: forced exit ({why}), exit code {code}\n')
            sys.stderr.flush()
        finally:
            os._exit(code)


def main(args: Optional[List[str]] = None, early_signals: Sequence[int] = ()) -> int:
    """Run the planner node until SIGINT/SIGTERM; return the exit code.

    ``early_signals`` are signals taken before this function ran (scripts/planner_node
    records them from its first line); the first one stops the node as if it came now.
    """
    stop = StopRequest()
    stop.install()                       # before importing site, numba, rclpy and the core
    if early_signals:
        stop.request(early_signals[0])
    if sys.flags.no_site:                # scripts/planner_node runs ``python -S``
        import site
        site.main()

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from . import node as planner
    from .core.errors import SettingsError
    from .core.pages import small_pages

    small_pages()                        # fresh arrays of a large map fault in faster

    if stop.event.is_set():              # stopped while importing: nothing to clean up
        return 0
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    node = None
    executor = MultiThreadedExecutor(num_threads=planner.EXECUTOR_THREADS)
    code = 0
    try:
        node = planner.PlannerNode()
        stop.planning_stopped = node.planning_stopped
        executor.add_node(node)
        while not stop.event.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_PERIOD)
    except ExternalShutdownException:
        pass
    except (SettingsError, ParameterException) as exc:
        rclpy.logging.get_logger('planner_node').fatal(f'invalid parameters: {exc}')
        code = 1
    finally:
        if node is not None:
            node.stop()
        executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.finished()
    return code


if __name__ == '__main__':
    sys.exit(main())
