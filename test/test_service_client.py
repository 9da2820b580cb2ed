"""ResendingClient: a call whose first response is lost still gets its answer.

The loss itself (a DDS discovery race, docs/robustness.md) cannot be produced on demand,
so the client here drops the future of the first copy it sends: the response to it has
nowhere to go, exactly as when it never arrives.
"""

import threading

from pfaco_ros.service_client import ResendingClient
from pfaco_ros.spinner import Spinner
from planner_harness import dds_context
import pytest
import rclpy
from rclpy.client import Client
from std_srvs.srv import Trigger

RESEND_AFTER = 0.2     # [s], short: the test waits for the copies


@pytest.fixture
def peers():
    """Yield (client node, server's answered-request counter) spun in one fresh context."""
    ctx = dds_context(57)
    server = rclpy.create_node('trigger_server', context=ctx)
    taken = []

    def serve(request, response):
        taken.append(request)
        response.success = True
        response.message = f'answer {len(taken)}'
        return response

    server.create_service(Trigger, 'resend_test', serve)
    node = rclpy.create_node('resend_client', context=ctx)
    spinner = Spinner(ctx, [server, node], threads=2)
    yield node, taken
    spinner.close(2.0)
    node.destroy_node()
    server.destroy_node()
    rclpy.try_shutdown(context=ctx)


#: rclpy's own, for the injected loss (the copies recorder sees only the client's).
_REMOVE = Client.remove_pending_request


def _losing_first_response(monkeypatch, lost: int = 1):
    """Make the first ``lost`` requests of any rclpy client lose their response."""
    original = Client.call_async
    count = [0]

    def call_async(self, request):
        future = original(self, request)
        count[0] += 1
        if count[0] <= lost:
            _REMOVE(self, future)                 # its response will find no one
        return future
    monkeypatch.setattr(Client, 'call_async', call_async)


class _Copies:
    """Every copy a client sends (``Client.call_async``) and each one it gives up.

    Through rclpy's public client methods: a copy is given up with
    ``remove_pending_request``, after which a late answer to it is dropped by rclpy.
    Install it before :func:`_losing_first_response`, which wraps what it finds.
    """

    def __init__(self, monkeypatch):
        self.sent, self.given_up = [], []
        call = Client.call_async

        def call_async(client, request):
            future = call(client, request)
            self.sent.append(future)
            return future

        def remove_pending_request(client, future):
            self.given_up.append(future)
            return _REMOVE(client, future)
        monkeypatch.setattr(Client, 'call_async', call_async)
        monkeypatch.setattr(Client, 'remove_pending_request', remove_pending_request)

    def waiting(self) -> list:
        """Return the copies neither answered nor given up (an answer would still land)."""
        return [f for f in self.sent if not f.done() and not any(f is g for g in self.given_up)]


def _client(node, resend_after: float = RESEND_AFTER) -> ResendingClient:
    client = ResendingClient(node, Trigger, 'resend_test', resend_after=resend_after)
    assert client.wait_for_service(timeout_sec=10.0)
    return client


def _wait(future, timeout: float) -> bool:
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    return done.wait(timeout)


def test_a_lost_first_response_is_answered_through_a_copy(peers, monkeypatch):
    node, taken = peers
    client = _client(node)
    _losing_first_response(monkeypatch, lost=2)
    future = client.call_async(Trigger.Request())
    assert _wait(future, 10.0), 'no answer: the lost response was not re-requested'
    assert future.result().success
    assert client.resends == 2             # after 0.2 s and 0.4 s more: the third answered
    assert future.result().message == 'answer 3'


def test_a_lost_call_is_copied_even_when_another_call_of_the_fresh_client_was_answered(
        peers, monkeypatch):
    node, taken = peers
    client = _client(node)
    _losing_first_response(monkeypatch, lost=1)
    lost = client.call_async(Trigger.Request())        # both sent before any answer
    answered = client.call_async(Trigger.Request())
    assert _wait(answered, 10.0)
    assert _wait(lost, 10.0), 'the lost call was not copied after the other one was answered'
    assert client.resends == 1


def test_after_an_answer_calls_are_sent_once_and_an_unanswered_call_can_be_given_up(
        peers, monkeypatch):
    node, taken = peers
    client = _client(node)
    copies = _Copies(monkeypatch)
    first = client.call_async(Trigger.Request())
    assert _wait(first, 10.0)
    # The server has answered this client: a later call is not copied, even unanswered.
    _losing_first_response(monkeypatch, lost=1)
    second = client.call_async(Trigger.Request())
    assert not _wait(second, 5 * RESEND_AFTER)
    assert client.resends == 0 and len(taken) == 2
    assert copies.waiting(), 'the lost call waits for its answer'
    second.cancel()                         # given up: nothing is pending any more
    assert not copies.waiting() and len(copies.sent) == 2


def test_a_slow_answer_completes_the_call_once(peers, monkeypatch):
    node, taken = peers
    client = _client(node, resend_after=0.001)
    copies = _Copies(monkeypatch)
    future = client.call_async(Trigger.Request())
    assert _wait(future, 10.0)
    answers = future.result().message
    assert answers.startswith('answer ')
    # Whatever copies went out, one answer completed the call and none is left pending.
    assert _wait_settled(copies, 5.0)


def _wait_settled(copies: _Copies, timeout: float) -> bool:
    """Wait until every copy is answered or given up; False after ``timeout`` [s]."""
    done = threading.Event()
    for _ in range(int(timeout / 0.05)):
        if not copies.waiting():
            return True
        done.wait(0.05)
    return False
