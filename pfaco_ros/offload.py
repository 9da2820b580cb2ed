"""Work kept off the executor's one thread: world conversions and calls waiting for a plan.

``planner_node`` spins rclpy's ``EventsExecutor`` (:func:`pfaco_ros.spinner.node_executor`):
one thread that takes messages as DDS announces them, without the wait set that rclpy's
``MultiThreadedExecutor`` rebuilt in Python on every wake-up (docs/robustness.md, "Goal
latency"). Its callbacks must return at once, so the two kinds that may take long run
elsewhere:

* :class:`Inbox`: world messages (``map``, ``obstacles``, ``obstacle_markers``) are
  converted by a thread of their own, one at a time in arrival order. An input keeps at
  most its QoS depth of messages waiting (KEEP_LAST, the oldest dropped, as DDS kept them
  while the previous conversion ran), so a multi-second conversion queues neither goals
  nor memory.
* :class:`DeferredService`: a ``plan_path`` callback queues its job and returns a
  :class:`Deferred`; a thread waits for the plan and sends the response with the
  request's header (rclpy 7.1.6's ``EventsExecutor`` cannot await a coroutine service
  callback: it sends what the callback returns). The executor sends every response
  through ``Service.send_response``, so this works with any executor. A request
  identical to one still waiting for its answer joins it (:meth:`DeferredService.join`):
  a client that sends its request again (``ResendingClient``, after 2 s without an
  answer) does not start a second plan.
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import ThreadPoolExecutor
import threading
from typing import Any, Callable, Deque, Dict, Optional, Tuple

from rclpy.qos import HistoryPolicy


class Inbox:
    """A thread that runs the handlers of world messages in arrival order.

    Parameters
    ----------
    name : str
        The thread's name.
    """

    def __init__(self, name: str = 'pfaco-inbox') -> None:
        self._cond = threading.Condition()
        self._pending: Deque[Tuple[str, Callable[[Any], None], Any]] = deque()
        #: Most messages an input keeps waiting (its QoS depth); None: all (KEEP_ALL).
        self._depth: Dict[str, Optional[int]] = {}
        self._closed = False
        self._busy = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def callback(self, key: str, handler: Callable[[Any], None]) -> Callable[[Any], None]:
        """Return a subscription callback that hands its message to ``handler`` here."""
        return lambda msg: self.put(key, handler, msg)

    def keep_as(self, key: str, subscription) -> None:
        """Keep at most as many messages of ``key`` waiting as ``subscription``'s QoS does."""
        qos = subscription.qos_profile     # after the qos_overrides.* parameters
        self._depth[key] = (None if qos.history == HistoryPolicy.KEEP_ALL
                            else max(int(qos.depth), 1))

    def put(self, key: str, handler: Callable[[Any], None], msg: Any) -> None:
        """Queue ``handler(msg)``; drop the oldest waiting message of ``key`` beyond its depth."""
        with self._cond:
            if self._closed:
                return
            depth = self._depth.get(key)
            if depth is not None:
                mine = [item for item in self._pending if item[0] == key]
                for item in mine[:len(mine) - depth + 1]:
                    self._pending.remove(item)
            self._pending.append((key, handler, msg))
            self._cond.notify()

    def waiting(self) -> int:
        """Return how many messages wait, the one being handled included."""
        with self._cond:
            return len(self._pending) + self._busy

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._pending and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                _, handler, msg = self._pending.popleft()
                self._busy = True
            try:
                handler(msg)       # the node's handlers report their own errors
            except Exception:      # this thread must outlive any bug
                pass
            finally:
                with self._cond:
                    self._busy = False

    def close(self, timeout: float) -> bool:
        """Drop what waits, stop the thread (waiting up to ``timeout`` [s]); False if it runs."""
        with self._cond:
            self._closed = True
            self._pending.clear()
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
        return not self._thread.is_alive()


class Deferred:
    """What a deferred service callback returns: ``wait()`` blocks until the response.

    Parameters
    ----------
    wait : callable
        Returns the response message (blocking until it is known).
    """

    __slots__ = ('wait',)

    def __init__(self, wait: Callable[[], Any]) -> None:
        self.wait = wait


class DeferredService:
    """Send the responses of a service whose callback returns a :class:`Deferred` from threads.

    Parameters
    ----------
    service : rclpy.service.Service
        The service; its ``send_response`` is routed through this object.
    threads : int
        Responses waited for at once; further ones wait for a free thread.
    failed : callable
        ``failed(exc)``: a response could not be made or sent (the node reports it).
    """

    def __init__(self, service, threads: int, failed: Callable[[Exception], None]) -> None:
        self._send = service.send_response           # rclpy's, bound to the service
        self._failed = failed
        self._lock = threading.Lock()
        #: The waits of requests not answered yet, by the request's serialized bytes.
        self._pending: Dict[bytes, Callable[[], Any]] = {}
        #: Requests answered from the work of an identical one (for tests and benches).
        self.joined = 0
        self._pool = ThreadPoolExecutor(max_workers=threads,
                                        thread_name_prefix='pfaco-answer')
        # The executor sends what the callback returned with
        # ``service.send_response(response, header)``: a Deferred goes to a thread.
        service.send_response = self._send_response

    def join(self, key: bytes,
             start: Callable[[], Callable[[], Any]]) -> Tuple[Callable[[], Any], bool]:
        """Return the wait for the answer of request ``key`` and whether it joined one.

        ``key`` is the request's serialized message. If an identical request is still
        waiting for its answer, its wait is returned (joined: True) and nothing starts:
        both are answered from one piece of work. Otherwise ``start()`` begins the work
        (it is called here, once) and returns its wait, which blocks until the result.
        The first wait to return forgets ``key``: a request that comes after the answer
        starts new work.
        """
        with self._lock:
            pending = self._pending.get(key)
            if pending is not None:
                self.joined += 1
                return pending, True
            begun = start()

            def shared() -> Any:
                result = begun()
                with self._lock:
                    if self._pending.get(key) is shared:
                        del self._pending[key]
                return result
            self._pending[key] = shared
            return shared, False

    def _send_response(self, response: Any, header: Any) -> None:
        if isinstance(response, Deferred):
            try:
                self._pool.submit(self._answer, response, header)
            except RuntimeError:      # shut down: the node is stopping, nobody answers
                pass
        else:
            self._send(response, header)

    def _answer(self, deferred: Deferred, header: Any) -> None:
        try:
            self._send(deferred.wait(), header)
        except Exception as exc:     # the node or the client is gone; never kill the pool
            self._failed(exc)

    def close(self) -> None:
        """Take no more calls; the threads end once their calls are answered."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        with self._lock:
            self._pending.clear()
