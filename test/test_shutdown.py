"""Shutdown of the installed planner_node under load, and a signal during start-up.

Extends test_node_process: SIGINT/SIGTERM while a plan runs, more calls wait and topic
goals stream in; and a signal that lands while the node is being constructed (rclpy
shuts the context down under the constructor).
"""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

from pfaco_ros.core.world import load_world_file
from pfaco_ros.resources import default_world_path
import pytest
from test_node_process import _clean, dds, executable, FIRST_PLAN_TIMEOUT, LONG  # noqa: F401
from test_robustness import pose

SIGNALS = pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM],
                                  ids=['SIGINT', 'SIGTERM'])


@SIGNALS
def test_signal_with_waiting_calls_and_streaming_goals_exits_promptly_with_0(dds, sig):
    peer, env, start = dds
    node = start([executable('planner_node')] + LONG)
    world = load_world_file(default_world_path())
    assert peer.client.wait_for_service(timeout_sec=30.0), 'plan_path did not appear'
    futures = [peer.call_async(world.start, world.goal) for _ in range(3)]
    peer.wait_for(lambda: peer.samples, FIRST_PLAN_TIMEOUT, 'the first call to run')
    stop = threading.Event()

    def stream():
        for k in range(400):                 # 20 Hz, bounded: at most 20 s
            if stop.wait(0.05):
                return
            peer.goal_pub.publish(pose([8.0, 18.0 - 0.01 * k, 2.0]))

    streamer = threading.Thread(target=stream)
    streamer.start()
    try:
        time.sleep(0.5)                       # goals arrive while the call plans
        t0 = time.monotonic()
        code = node.stop(sig, timeout=10.0)
        elapsed = time.monotonic() - t0
    finally:
        stop.set()
        streamer.join(5.0)
    assert code == 0
    assert elapsed < 2.0, f'took {elapsed:.2f} s to exit'
    _, err = node.output()
    _clean(err)
    # Calls cut short get an empty path, or no answer at all (the server is gone).
    for future in futures:
        if future.done():
            assert not future.result().plan.poses


STARTUP_SCRIPT = textwrap.dedent('''
    import os, signal, sys, time
    import rclpy
    from pfaco_ros import node

    built = node.PlannerNode.__init__

    def interrupted(self, *args, **kwargs):
        os.kill(os.getpid(), {sig})          # the user's Ctrl-C / systemd's stop
        deadline = time.monotonic() + 5.0
        while rclpy.ok() and time.monotonic() < deadline:
            time.sleep(0.01)                 # rclpy shuts the context down
        built(self, *args, **kwargs)

    node.PlannerNode.__init__ = interrupted
    sys.exit(node.main([]))
''')


@SIGNALS
def test_signal_while_the_node_is_constructed_exits_0_without_traceback(dds, sig):
    _, env, _ = dds
    proc = subprocess.run([sys.executable, '-c', STARTUP_SCRIPT.format(sig=int(sig))],
                          env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    _clean(proc.stderr)
    assert 'RCLError' not in proc.stderr


def test_startup_without_an_ament_index_uses_no_default_world(dds):
    _, env, _ = dds
    script = textwrap.dedent('''
        import rclpy
        from pfaco_ros.node import PlannerNode
        rclpy.init()
        node = PlannerNode()
        print('world_file=' + repr(node.config.world_file))
        node.destroy_node()
        rclpy.try_shutdown()
    ''')
    bare = {k: v for k, v in env.items() if k != 'AMENT_PREFIX_PATH'}
    proc = subprocess.run([sys.executable, '-c', script], env=bare, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "world_file=''" in proc.stdout
    assert os.environ.get('AMENT_PREFIX_PATH'), 'the test itself runs with an index'
