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

So here rclpy installs no handler (``SignalHandlerOptions.NO``). Ours only set an event;
the main thread spins with a timeout and checks the event between waits, so no wake-up
can be missed. The installed script starts with SIGINT and SIGTERM blocked (``env
--block-signal``, setup.py) and :meth:`StopRequest.install` unblocks them once the
handlers are in place, so a signal in the interpreter's first milliseconds waits for
them; one during the imports ends the process at once (nothing to clean up yet). Later,
the stop runs the node's clean path (cancel the plan, answer waiting calls, join the
worker, destroy the node, shut the context down) and ends the process without the
interpreter's finalization (:func:`end_process`). A kernel timer armed by the signal
(:class:`ExitTimer`) bounds all of it: ``FORCED_EXIT_AFTER`` seconds after the signal the
process exits, with 0 once the planner thread has stopped (or ran no plan), else 1,
without needing the interpreter; a second signal forces the exit at once.
"""

from __future__ import annotations

import ctypes
import gc
import os
import signal
import sys
import threading
import time
from typing import Callable, List, Optional, Sequence, Tuple
import warnings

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
#: The signals that stop the node.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class ExitTimer:
    """A deadline that ends the process with ``_exit(code)`` without the interpreter.

    A POSIX timer of the kernel with ``SIGEV_THREAD`` notification: when it expires,
    glibc starts a thread of its own that calls the C function ``_exit`` with the timer's
    value, so the exit needs neither the GIL nor any Python thread to be scheduled (a
    ``threading.Timer`` does). Only arming it runs Python. ``_exit`` takes the ``union
    sigval`` the timer passes as the ``int`` it holds: on Linux's ABIs (x86-64, aarch64)
    both arrive in the first integer register.
    """

    _SIGEV_THREAD = 2
    _CLOCK_MONOTONIC = 1

    class _SigEvent(ctypes.Structure):
        # glibc's struct sigevent (64 bytes): value, signo, notify, then the thread's
        # function and attributes in the union that pads it.
        _fields_ = [('value', ctypes.c_void_p), ('signo', ctypes.c_int),
                    ('notify', ctypes.c_int), ('function', ctypes.c_void_p),
                    ('attribute', ctypes.c_void_p), ('pad', ctypes.c_char * 32)]

    class _ITimerSpec(ctypes.Structure):
        _fields_ = [('interval_s', ctypes.c_long), ('interval_ns', ctypes.c_long),
                    ('value_s', ctypes.c_long), ('value_ns', ctypes.c_long)]

    def __init__(self) -> None:
        self._libc = ctypes.CDLL(None, use_errno=True)   # glibc >= 2.34 has timer_*
        self._timer: Optional[ctypes.c_void_p] = None
        self.deadline: Optional[float] = None            # time.monotonic() [s]
        self.code: Optional[int] = None

    def arm(self, code: int, deadline: float) -> None:
        """Exit with ``code`` at ``deadline`` (``time.monotonic()`` [s]); replaces any other."""
        timer = ctypes.c_void_p()
        event = self._SigEvent(value=code, notify=self._SIGEV_THREAD,
                               function=ctypes.cast(self._libc['_exit'], ctypes.c_void_p))
        if self._libc.timer_create(self._CLOCK_MONOTONIC, ctypes.byref(event),
                                   ctypes.byref(timer)) != 0:
            raise OSError(ctypes.get_errno(), 'timer_create failed')
        left = max(deadline - time.monotonic(), 1e-6)
        spec = self._ITimerSpec(value_s=int(left), value_ns=int(left % 1.0 * 1e9))
        if self._libc.timer_settime(timer, 0, ctypes.byref(spec), None) != 0:
            raise OSError(ctypes.get_errno(), 'timer_settime failed')
        # The new timer is running before the old one goes: there is no moment without one.
        if self._timer is not None:
            self._libc.timer_delete(self._timer)
        self._timer, self.deadline, self.code = timer, deadline, code


class StopRequest:
    """SIGINT and SIGTERM turned into an event; a second signal or a stall forces the exit."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: Optional[int] = None
        #: Returns True once no plan runs (the planner thread has ended, or it only warms
        #: up or prepares a world, which nobody waits for).
        self.planning_stopped: Callable[[], bool] = lambda: True
        self.exit_timer = ExitTimer()
        #: True until rclpy starts: a stop then has nothing to clean up and exits at once.
        self.nothing_to_clean = True
        #: CLOCK_MONOTONIC [s] of the steps of a stop, for ``PFACO_STOP_TRACE``.
        self.trace: List[Tuple[str, float]] = []

    def install(self) -> None:
        """Handle SIGINT and SIGTERM in Python, also when SIGINT was inherited as ignored.

        Then unblock them: the installed ``planner_node`` is started with both blocked
        (``env --block-signal``, see setup.py), so that one sent while the interpreter
        starts waits, pending, for these handlers instead of killing the process or,
        SIGINT being ignored, vanishing.
        """
        for sig in STOP_SIGNALS:
            signal.signal(sig, lambda signum, frame: self.request(signum))
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)

    def request(self, signum: int) -> None:
        """Ask for the stop (a signal came); a second request forces the exit."""
        self.mark('signal handled')
        if self.nothing_to_clean:        # still importing: no context, node or thread yet
            self.finished()
            end_process(0)
        if self.event.is_set():          # a second signal: the user insists
            self.force_exit('a second signal')
        self.signum = signum
        self.event.set()
        self.exit_timer.arm(self.exit_code(), time.monotonic() + FORCED_EXIT_AFTER)

    def exit_code(self) -> int:
        """Return the code of a forced exit now: 0 if no plan runs any more, else 1."""
        try:
            return 0 if self.planning_stopped() else 1
        except Exception:   # the node is half built or half destroyed: nothing runs there
            return 0

    def planner_stopped(self) -> None:
        """Note that the clean stop has joined the planner thread: a forced exit is now 0."""
        self.mark('planner stopped')
        timer = self.exit_timer
        if timer.deadline is not None and timer.code != 0:
            timer.arm(0, timer.deadline)

    def mark(self, what: str) -> None:
        """Record a step of the stop (printed with ``PFACO_STOP_TRACE=1``)."""
        self.trace.append((what, time.monotonic()))

    def finished(self) -> None:
        """Note that the clean stop is done; the exit timer stays armed until the exit.

        So the interpreter's own shutdown (atexit handlers, thread joins) is bounded by the
        same deadline.
        """
        self.mark('stopped')
        if os.environ.get('PFACO_STOP_TRACE'):
            sys.stderr.write(''.join(f'planner_node: stop-trace {what} {t:.6f}\n'
                                     for what, t in self.trace))
            sys.stderr.flush()

    def force_exit(self, why: str) -> None:
        """Exit now: 0 if no plan was running any more, else 1."""
        code = self.exit_code()
        try:
            sys.stderr.write(f'planner_node: forced exit ({why}), exit code {code}\n')
        finally:
            end_process(code)


def settle_heap() -> int:
    """Collect once, then freeze every object alive into the collector's permanent generation.

    Called once the node is built and its kernels are warm: the ~140,000 objects of the
    imports and the warm-up (numba, LLVM, numpy, rclpy) live as long as the process. A
    full collection walked all of them, holding the interpreter, so every thread stopped
    meanwhile: in 200 Hz goal bursts, 5 such collections in 2 minutes took up to 0.8 s on
    a busy machine (40-60 ms when it is idle), the stalls of the goal latency's maximum
    (docs/robustness.md, "Goal latency"). Frozen, they are no longer walked; what the
    node makes later is collected as before. Returns how many objects are frozen.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def end_process(code: int) -> None:
    """Flush the output and end the process with ``code``, skipping the interpreter's finalization.

    After the node's clean stop nothing is left to release but memory, and the
    finalization's last garbage collection (numba's, LLVM's and numpy's objects) took
    0.3-1.5 s on a busy machine: most of the time from the signal to the exit.
    """
    try:
        sys.stdout.flush()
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
    # rclpy warns when rmw_fastrtps drops a response because the client's response reader
    # is not matched yet (docs/robustness.md, "A call that gets no answer"); Python shows a
    # warning once per process by default: show every one, each is an unanswered call.
    warnings.filterwarnings('always', message='failed to send response',
                            category=RuntimeWarning)
    if early_signals:
        stop.request(early_signals[0])
    if sys.flags.no_site:                # scripts/planner_node runs ``python -S``
        import site
        site.main()

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from . import node as planner
    from .core.errors import SettingsError
    from .core.pages import small_pages
    from .spinner import node_executor

    small_pages()                        # fresh arrays of a large map fault in faster

    stop.nothing_to_clean = False
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    node = None
    executor = node_executor()
    code = 0
    try:
        node = planner.PlannerNode()
        stop.planning_stopped = node.planning_stopped
        executor.add_node(node)
        settled = False
        while not stop.event.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_PERIOD)
            if not settled and node.warmed_up:
                settled = bool(settle_heap())
    except ExternalShutdownException:
        pass
    except (SettingsError, ParameterException) as exc:
        rclpy.logging.get_logger('planner_node').fatal(f'invalid parameters: {exc}')
        code = 1
    finally:
        if node is None:
            stop.planner_stopped()
        else:
            node.stop(on_planner_stopped=stop.planner_stopped)
        executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.finished()
    return code


if __name__ == '__main__':
    end_process(main())
