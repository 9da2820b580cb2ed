"""The planner threads without DDS: what they do with world markers beside a flight."""

import threading
import time

from builtin_interfaces.msg import Time
from pfaco_ros import worker
from pfaco_ros.core.scheduler import Task, TaskKind, WorldSource, WorldState
from pfaco_ros.core.world import World


class _Log:
    def __init__(self):
        self.errors = []

    def error(self, text, **kwargs):
        self.errors.append(text)


class _Outputs:
    """The node's outputs, recorded: only ``~/markers`` matters here."""

    def __init__(self):
        self.markers, self.plan_markers = 'markers', 'plan_markers'
        self.published = []
        self.log = _Log()

    def ok(self):
        return True

    def now(self):
        return Time()

    def publish(self, topic, msg):
        self.published.append((topic, time.monotonic()))

    def report(self, *args):
        pass


class _Flying:
    """A scheduler whose one plan runs on and whose worlds come as fast as prepared."""

    flight_busy = True

    def __init__(self, prepare_time):
        self.prepare_time = prepare_time
        self.stop = threading.Event()
        self.version = 0

    @property
    def stopped(self):
        return self.stop.is_set()

    def next_task(self, timeout=None):
        self.stop.wait()                   # the planner thread is busy with the plan
        return None

    def next_side_task(self, timeout=None):
        if self.stopped:
            return None
        self.version += 1                  # a newer world is always waiting
        top = float(self.version % 3 + 1)  # other obstacles: prepared anew
        world = World.from_boxes(bounds_min=[0.0, 0.0], bounds_max=[4.0, 4.0],
                                 resolution=1.0, boxes=[[[0.0, 0.0], [1.0, top]]])
        time.sleep(self.prepare_time)      # a big map's preparation
        return Task(TaskKind.PREPARE, WorldState(self.version, world, WorldSource.MAP,
                                                 'map', ''))

    def set_prepared(self, state, planner):
        return True

    def release(self, task):
        pass


def test_overdue_markers_are_published_while_worlds_keep_the_flight_watch_busy():
    scheduler, out = _Flying(prepare_time=0.1), _Outputs()
    threads = worker.PlanWorker(None, scheduler, out, lambda what: None, threads=1)
    threads.start()
    try:
        time.sleep(3 * worker.MARKERS_MAX_DELAY)
    finally:
        scheduler.stop.set()
        assert threads.join(5.0)
    drawn = [t for topic, t in out.published if topic == 'markers']
    assert drawn, 'no world markers in 3 s of new worlds beside a flight'
    assert not out.log.errors
