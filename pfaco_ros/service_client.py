"""A service client that re-sends its request until the server's first answer reaches it.

Why: with rmw_fastrtps (Jazzy), the first response a server sends to a fresh client can
be lost although ``wait_for_service()`` returned True and the server took the request.
The request and response topics of a service are discovered independently, and
``wait_for_service()`` only knows the client's side of the match. Measured here
(docs/robustness.md, "A call that gets no answer"): 24 fresh clients (in one process) at
once calling ``plan_path``, 4-7 % of the first calls got no answer, even 0.5 s after
``wait_for_service()`` (rare with one client per process: once in ~375 first calls of
bench/signals.py); the node had taken every request and handed every response to
rmw (some refused by rmw_fastrtps after its 100 ms wait for the client's response reader,
``failed to send response (timeout)``, most written without error and still never
delivered). The same request sent again by the same client was answered every time.

So :class:`ResendingClient` sends a request again after ``resend_after`` seconds without
an answer (then after twice that, and so on) when it was sent before any answer of the
current server had reached this client; the first answer completes the call and the
other copies are dropped. Calls sent after a server's first answer are sent once (they
were never lost in the measurements), until the service disappears and a new server
comes up. A copy that reaches planner_node while the request is still being planned (a
first plan longer than ``resend_after``) joins that plan there (one plan, both answered:
:meth:`pfaco_ros.offload.DeferredService.join`); one that comes after the answer is
planned again. A client in the server's own rclpy context needs none of this: they
share one DDS participant and match locally (the test harness uses a plain client there).
"""

from __future__ import annotations

import threading
from typing import Any, List, Optional

from rclpy.node import Node
from rclpy.task import Future

#: Seconds without an answer before a fresh client's request is sent again [s]; each
#: further copy waits twice as long as the one before.
RESEND_AFTER = 2.0


class ResendingClient:
    """An rclpy service client whose calls cannot hang on a lost first response.

    Parameters
    ----------
    node : rclpy.node.Node
        The node of the client; its executor must spin (the re-sends are its timers).
    srv_type, srv_name :
        As for ``Node.create_client``; further keywords go there too.
    resend_after : float
        Seconds before the first copy of an unanswered request [s].
    """

    def __init__(self, node: Node, srv_type, srv_name: str, *,
                 resend_after: float = RESEND_AFTER, **kwargs: Any) -> None:
        self.client = node.create_client(srv_type, srv_name, **kwargs)
        self._node = node
        self._resend_after = resend_after
        self._lock = threading.Lock()
        self._answered = False   # an answer of the current server has reached us
        #: Copies sent so far (for benches: how often the first response was lost or slow).
        self.resends = 0

    @property
    def srv_name(self) -> str:
        """Return the service's resolved name."""
        return self.client.srv_name

    def service_is_ready(self) -> bool:
        """Return True if a server is available (as ``Client.service_is_ready``)."""
        return self.client.service_is_ready()

    def wait_for_service(self, timeout_sec: Optional[float] = None) -> bool:
        """Wait for a server; a server that was not there before counts as a new one."""
        if not self.client.service_is_ready():
            self.expect_new_server()
        return self.client.wait_for_service(timeout_sec=timeout_sec)

    def expect_new_server(self) -> None:
        """Copy requests again until the next answer (say so when the server restarts)."""
        with self._lock:
            self._answered = False

    def call_async(self, request) -> Future:
        """Send ``request``; return a future completed by the first answer to any copy.

        Cancel the future (``future.cancel()``) to give up: the copies and their timer
        are dropped, a late answer is ignored.
        """
        answer = Future()
        sent: List[Future] = []
        timer = None
        period = [self._resend_after]
        settled = [False]

        def settle(copy: Future) -> None:
            if copy.cancelled():
                return
            with self._lock:
                self._answered = True
                first = not settled[0] and not answer.done()
                settled[0] = True
            if first:   # outside the lock: the caller's callbacks run in set_result
                answer.set_result(copy.result())

        def send() -> None:
            copy = self.client.call_async(request)
            with self._lock:
                sent.append(copy)
            copy.add_done_callback(settle)

        def resend() -> None:
            nonlocal timer
            self._node.destroy_timer(timer)
            with self._lock:
                if answer.done():
                    return
                self.resends += 1
                period[0] *= 2.0
            send()
            timer = self._node.create_timer(period[0], resend)
            if answer.done():      # answered meanwhile: drop_copies may have missed these
                drop_copies(answer)

        def drop_copies(_: Future) -> None:
            if timer is not None:
                self._node.destroy_timer(timer)
            for copy in sent:
                if not copy.done():
                    self.client.remove_pending_request(copy)

        send()
        with self._lock:
            fresh = not self._answered
        if fresh and not answer.done():
            timer = self._node.create_timer(period[0], resend)
        answer.add_done_callback(drop_copies)
        return answer
