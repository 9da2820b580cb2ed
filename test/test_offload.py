"""The executor's one thread is never held: world conversions and waiting calls run elsewhere.

``planner_node`` spins rclpy's EventsExecutor (one thread); the harness spins the node
the same way. A conversion of a world message runs on the inbox's thread and a
``plan_path`` call's answer is sent by a thread of its own, so goals and other services
are served meanwhile (pfaco_ros/offload.py, docs/robustness.md "Goal latency").
"""

import threading
from types import SimpleNamespace

from messages import pose, wall_grid
import numpy as np
from pfaco_ros import conversions as conv
from pfaco_ros.offload import Deferred, DeferredService, Inbox
from planner_harness import hold, SMALL
from rclpy.qos import HistoryPolicy, QoSProfile
from test_robustness import Session


def _subscription(depth: int, history=HistoryPolicy.KEEP_LAST):
    return SimpleNamespace(qos_profile=QoSProfile(history=history, depth=depth))


# --------------------------------------------------------------------- the inbox
def test_the_inbox_keeps_arrival_order_and_at_most_each_inputs_depth_waiting():
    inbox = Inbox()
    inbox.keep_as('map', _subscription(1))
    inbox.keep_as('markers', _subscription(2))
    inbox.keep_as('all', _subscription(1, HistoryPolicy.KEEP_ALL))
    release, busy = threading.Event(), threading.Event()
    handled = []

    def handler(msg):
        if msg == 'first':
            busy.set()
            assert release.wait(10)
        handled.append(msg)

    try:
        inbox.put('map', handler, 'first')           # handled at once, and held there
        assert busy.wait(10)
        for key, msg in [('map', 'm1'), ('markers', 'k1'), ('all', 'a1'), ('map', 'm2'),
                         ('markers', 'k2'), ('all', 'a2'), ('markers', 'k3')]:
            inbox.put(key, handler, msg)             # returns while 'first' is held
        assert inbox.waiting() == 6
        release.set()
        deadline = threading.Event()
        for _ in range(100):
            if not inbox.waiting():
                break
            deadline.wait(0.05)
        # m1 and k1 were dropped (depths 1 and 2, KEEP_LAST); KEEP_ALL keeps both.
        assert handled == ['first', 'a1', 'm2', 'k2', 'a2', 'k3']
    finally:
        release.set()
        assert inbox.close(5.0)


def test_a_closed_inbox_drops_what_waits_and_takes_nothing_more():
    inbox = Inbox()
    release, busy = threading.Event(), threading.Event()
    handled = []

    def handler(msg):
        busy.set()
        release.wait(10)
        handled.append(msg)

    inbox.put('map', handler, 'first')
    assert busy.wait(10)
    inbox.put('map', handler, 'second')
    assert not inbox.close(0.05), 'a conversion under way is not cut short'
    release.set()
    assert inbox.close(5.0)
    inbox.put('map', handler, 'third')
    assert handled == ['first']


def test_a_bug_in_a_handler_does_not_end_the_inbox():
    inbox = Inbox()
    done = threading.Event()

    def bug(msg):
        raise RuntimeError('injected fault')

    try:
        inbox.put('map', bug, 1)
        inbox.put('map', lambda msg: done.set(), 2)
        assert done.wait(10)
    finally:
        inbox.close(5.0)


# ------------------------------------------------------------ deferred answers
class _Service:
    def __init__(self):
        self.sent = []
        self.threads = []

    def send_response(self, response, header):
        self.sent.append((response, header))
        self.threads.append(threading.current_thread())


def test_a_deferred_answer_is_sent_by_another_thread_with_the_requests_header():
    service = _Service()
    failures = []
    answers = DeferredService(service, 2, failed=failures.append)
    release = threading.Event()
    try:
        service.send_response('plain', 'h0')             # an ordinary response: at once
        assert service.sent == [('plain', 'h0')]
        service.send_response(Deferred(lambda: release.wait(10) and 'path'), 'h1')
        assert service.sent == [('plain', 'h0')], 'returned before its plan'
        release.set()
        for _ in range(200):
            if len(service.sent) == 2:
                break
            threading.Event().wait(0.01)
        assert service.sent[1] == ('path', 'h1')
        assert service.threads[1] is not threading.current_thread()

        def bug():
            raise RuntimeError('injected fault')
        service.send_response(Deferred(bug), 'h2')
        for _ in range(200):
            if failures:
                break
            threading.Event().wait(0.01)
        assert [str(e) for e in failures] == ['injected fault']
    finally:
        release.set()
        answers.close()


# ------------------------------------------------------------------ the node
def test_a_goal_is_planned_while_a_world_message_is_still_converted(harness, monkeypatch):
    h = harness({**SMALL, 'smooth': False})
    t = Session(h)
    converting, release = hold(monkeypatch, conv, 'grid_to_world')
    try:
        h.peer.map_pub.publish(wall_grid())
        assert converting.wait(10), 'the map was not taken'
        seen = len(h.peer.plans)
        h.peer.goal_pub.publish(pose(t.goal))
        plan = h.peer.wait_for(lambda: h.peer.plans[seen:], 30, 'the goal planned')[-1]
        assert np.allclose(conv.path_to_points(plan)[-1], t.goal)
        assert not release.is_set() and converting.is_set()   # the map is still converted
        # The service waits neither: ~/cancel answers (the goal's plan is active).
        assert h.peer.cancel().success
    finally:
        release.set()
    h.peer.wait_for(lambda: h.peer.status(': world', source='map'), 30, 'the map world')


def test_a_call_waiting_for_its_plan_holds_no_executor_thread(harness):
    h = harness({'colony.ants': 10, 'colony.iterations': 1_000_000, 'colony.patience': 0,
                 'max_planning_time': 3.0,
                 'smooth': False, 'planner_threads': 1})
    t = Session(h)
    assert h.peer.client.wait_for_service(timeout_sec=10.0)
    mark = t.mark()
    future = h.peer.client.call_async(t.request(t.start, t.goal))
    future.goal_stamp = ''
    h.peer.wait_for(lambda: h.node.scheduler.running is not None, 30, 'the call planning')
    # While the call waits: another service of the node answers, a goal is taken.
    assert not h.peer.cancel().success                # no active goal
    h.peer.goal_pub.publish(pose(t.goal))
    h.peer.wait_for(lambda: t.after(mark, ': flight'), 10, 'the goal taken')
    assert not future.done(), 'the call was answered before the goal was taken'
    path_msg, _ = h.peer.result(future, 30)
    assert path_msg.poses


# --------------------------------------------------------------- the heap
def test_settling_the_heap_takes_the_objects_alive_out_of_the_collector():
    import gc

    from pfaco_ros.node_process import settle_heap
    try:
        alive = len(gc.get_objects())
        frozen = settle_heap()
        # Other threads of the test process (spinners of earlier tests) may free frozen
        # objects meanwhile: the count can only have shrunk since.
        assert frozen >= alive // 2 and alive // 2 <= gc.get_freeze_count() <= frozen
        assert len(gc.get_objects()) < alive // 2, 'a full collection still walks them'
    finally:
        gc.unfreeze()


def test_the_node_says_when_its_kernels_are_warm(harness):
    h = harness(SMALL)
    h.peer.wait_for(lambda: h.node.warmed_up, 90, 'the warm-up')
