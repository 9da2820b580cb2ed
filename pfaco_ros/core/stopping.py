"""Stopping a compiled kernel from outside: cancel hooks and time budgets.

The kernels run without the GIL and poll a one-byte flag every few thousand
steps. :class:`StopFlag` sets that flag from a watchdog thread when a cancel
hook returns True or a deadline passes, so a long search stops within
milliseconds even in the middle of an iteration.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Optional

import numpy as np

from .errors import PlanningTimeoutError

#: The least time budget [s] a run is given: a run already late still stops at once
#: (a budget of 0 would mean no limit).
MIN_BUDGET = 1e-3


def deadline_in(budget: float) -> Optional[float]:
    """Return the deadline (``time.perf_counter`` [s]) ``budget`` [s] from now; None for 0."""
    return time.perf_counter() + budget if budget > 0 else None


def budget_left(deadline: Optional[float]) -> float:
    """Return the time budget [s] left until ``deadline`` (at least 1 ms); 0 (none) for None."""
    return 0.0 if deadline is None else remaining(deadline)


def remaining(deadline: float) -> float:
    """Return what is left [s] until ``deadline`` (``time.perf_counter`` [s]), at least 1 ms."""
    return max(deadline - time.perf_counter(), MIN_BUDGET)


def past(deadline: Optional[float]) -> bool:
    """Return True once ``deadline`` (``time.perf_counter`` [s], None: never) is reached."""
    return deadline is not None and time.perf_counter() >= deadline


def stop_if_past(deadline: Optional[float], what: str) -> None:
    """Raise :class:`~pfaco_ros.core.errors.PlanningTimeoutError` once ``deadline`` is reached.

    ``deadline`` as in :func:`past`; ``what`` names the step that stopped (the message).
    """
    if past(deadline):
        raise PlanningTimeoutError(f'{what} stopped by the time budget')


class StopFlag:
    """A stop flag for a kernel, raised by a cancel hook or a deadline.

    Use as a context manager around the kernel calls; ``flag`` is the array to
    pass to them, ``reason`` is None, 'cancel' or 'timeout', and ``check()``
    polls the conditions between kernel calls.
    """

    def __init__(self, cancel: Optional[Callable[[], bool]] = None,
                 time_budget: float = 0.0, *, period: float = 0.005):
        self.flag = np.zeros(1, dtype=np.uint8)
        self.reason: Optional[str] = None
        self._cancel = cancel
        self._deadline = deadline_in(time_budget)
        self._period = period
        self._done = threading.Event()
        self._thread: Optional[threading.Thread] = None

    def check(self) -> Optional[str]:
        """Poll the cancel hook and the deadline; raise the flag if either fired."""
        if self.reason is None:
            if self._cancel is not None and self._cancel():
                self.reason = 'cancel'
            elif past(self._deadline):
                self.reason = 'timeout'
            if self.reason is not None:
                self.flag[0] = 1
        return self.reason

    def _watch(self) -> None:
        while not self._done.wait(self._period):
            if self.check():
                return

    def __enter__(self) -> 'StopFlag':
        self.check()
        if self._cancel is not None or self._deadline is not None:
            self._thread = threading.Thread(target=self._watch, name='pfaco-watchdog',
                                            daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join()
