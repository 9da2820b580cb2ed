"""The installed planner_node, started as ``ros2 run pfaco_ros planner_node`` would start it.

The executable is the one ``colcon build`` installs in ``lib/pfaco_ros`` of the package
prefix (found through the ament index); the test talks to it over DDS (loopback only, a
domain of its own) and stops it with a signal: in the middle of a plan, with more calls
waiting and goals streaming in, and while the node is still being constructed.
"""

from concurrent.futures import ThreadPoolExecutor
import os
import random
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
import time

from ament_index_python.packages import get_package_prefix
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lifecycle_msgs.msg import Transition
from messages import cloud, pose
import numpy as np
from pfaco_ros import conversions as conv
from pfaco_ros.core.planner import Planner
from pfaco_ros.core.world import load_world_file
from pfaco_ros.resources import default_world_path
from pfaco_ros.spinner import Spinner
from planner_harness import dds_context, FIRST_PLAN_TIMEOUT, Peer
import pytest
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from test_lifecycle import Lifecycle

ARGS = ['--ros-args', '-p', 'colony.ants:=10', '-p', 'colony.iterations:=10']
LONG = ['--ros-args', '-p', 'colony.ants:=10', '-p', 'colony.iterations:=1000000',
        '-p', 'colony.patience:=0',
        '-p', 'max_planning_time:=0.0']


def executable(name: str) -> str:
    path = os.path.join(get_package_prefix('pfaco_ros'), 'lib', 'pfaco_ros', name)
    assert os.access(path, os.X_OK), f'{path} is not installed: run colcon build'
    return path


class Process:
    """A child process with its output in temporary files."""

    def __init__(self, argv, env):
        self.out = tempfile.TemporaryFile('w+')
        self.err = tempfile.TemporaryFile('w+')
        self.popen = subprocess.Popen(argv, env=env, stdout=self.out, stderr=self.err)

    def stop(self, sig=signal.SIGINT, timeout: float = 10.0):
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
            raise
        return self.popen.returncode

    def output(self):
        self.out.seek(0)
        self.err.seek(0)
        return self.out.read(), self.err.read()


@pytest.fixture
def dds():
    """Loopback DDS on a domain of this test; a peer node spinning in it."""
    ctx = dds_context(offset=50)
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    peer = Peer(ctx)
    spinner = Spinner(ctx, [peer.node])
    started = []

    def start(argv):
        proc = Process(argv, env)
        started.append(proc)
        return proc

    yield peer, env, start
    for proc in started:
        if proc.popen.poll() is None:
            proc.popen.kill()
            proc.popen.wait()
    spinner.close()
    peer.node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _clean(err: str) -> None:
    for bad in ('Traceback', 'terminate called', 'Aborted', 'Segmentation fault',
                'Failed to publish'):
        assert bad not in err, err


def test_installed_node_plans_over_dds_and_stops_on_sigint(dds):
    peer, env, start = dds
    node = start([executable('planner_node')] + ARGS)
    world = load_world_file(default_world_path())
    assert peer.client.wait_for_service(timeout_sec=30.0), 'plan_path did not appear'
    path_msg, _ = peer.call(world.start, world.goal, timeout=FIRST_PLAN_TIMEOUT)
    pts = conv.path_to_points(path_msg)
    assert len(pts) >= 2 and path_msg.header.frame_id == 'map'
    assert Planner(world).checker.path_free(pts)
    # The client executable, as a user runs it.
    client = subprocess.run([executable('plan_client'), '--start', *map(str, world.start),
                             '--goal', *map(str, world.goal), '--timeout', '60'],
                            env=env, capture_output=True, text=True, timeout=120)
    assert client.returncode == 0, client.stdout + client.stderr
    assert 'plan: length' in client.stdout and 'convergence iteration' in client.stdout
    # A refused goal exits plan_client with 1.
    client = subprocess.run([executable('plan_client'), '--start', *map(str, world.start),
                             '--goal', '3', '1', '1', '--timeout', '60'],
                            env=env, capture_output=True, text=True, timeout=120)
    assert client.returncode == 1 and 'GOAL_OCCUPIED' in client.stdout, client.stdout
    assert node.stop(signal.SIGINT) == 0
    out, err = node.output()
    _clean(err)


def test_installed_managed_node_shut_down_over_dds_then_sigint_exits_with_0(dds):
    peer, env, start = dds
    node = start([executable('planner_node'), '--ros-args', '-p', 'lifecycle:=true'])
    life = Lifecycle(peer)
    # The node configures and activates itself (autostart) before it serves any service.
    assert life.state() == 'active'
    assert life.change(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert life.state() == 'finalized'
    assert node.stop(signal.SIGINT) == 0
    _clean(node.output()[1])


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_during_a_plan_exits_promptly_with_0(dds, sig):
    peer, env, start = dds
    node = start([executable('planner_node')] + LONG)
    world = load_world_file(default_world_path())
    assert peer.client.wait_for_service(timeout_sec=30.0), 'plan_path did not appear'
    peer.call_async(world.start, world.goal)
    peer.wait_for(lambda: peer.samples, FIRST_PLAN_TIMEOUT, 'the plan to run')
    t0 = time.monotonic()
    code = node.stop(sig, timeout=10.0)
    elapsed = time.monotonic() - t0
    assert code == 0
    assert elapsed < 2.0, f'took {elapsed:.2f} s to exit'
    out, err = node.output()
    _clean(err)


def test_a_plan_cut_short_by_its_time_budget_logs_warn(dds):
    peer, env, start = dds
    node = start([executable('planner_node'), '--ros-args', '-p', 'colony.ants:=10',
                  '-p', 'colony.iterations:=1000000', '-p', 'colony.patience:=0',
                  '-p', 'max_planning_time:=0.3'])
    world = load_world_file(default_world_path())
    assert peer.client.wait_for_service(timeout_sec=30.0), 'plan_path did not appear'
    path_msg, _ = peer.call(world.start, world.goal, timeout=FIRST_PLAN_TIMEOUT)
    assert path_msg.poses
    assert node.stop(signal.SIGTERM) == 0
    _, err = node.output()
    cut = [line for line in err.splitlines() if '(stopped by timeout)' in line]
    assert cut and all(line.startswith('[WARN]') for line in cut), err


@pytest.mark.parametrize('override, reason', [
    ('colony.ants:=0', 'out of range'),
    ('colony.tau_min:=20.0', 'tau_min < tau_max'),
    ('colony.alpha:=1', "expecting type 'DOUBLE'"),
    ('planner:=dijkstra', 'planner must be one of'),
])
def test_invalid_parameters_at_startup_exit_1_with_the_reason(dds, override, reason):
    _, env, _ = dds
    proc = subprocess.run([executable('planner_node'), '--ros-args', '-p', override], env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert 'invalid parameters' in proc.stderr and reason in proc.stderr, proc.stderr
    assert 'Traceback' not in proc.stderr


# ------------------------------------------------- shutdown under load, start-up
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


STARTUP_SCRIPT = textwrap.dedent("""
    import os, signal, sys
    from pfaco_ros import node, node_process

    built = node.PlannerNode.__init__

    def interrupted(self, *args, **kwargs):
        os.kill(os.getpid(), {sig})          # the user's Ctrl-C / systemd's stop
        built(self, *args, **kwargs)         # the signal came while the node was built

    node.PlannerNode.__init__ = interrupted
    sys.exit(node_process.main([]))
""")


@SIGNALS
def test_signal_while_the_node_is_constructed_exits_0_without_traceback(dds, sig):
    _, env, _ = dds
    proc = subprocess.run([sys.executable, '-c', STARTUP_SCRIPT.format(sig=int(sig))],
                          env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    _clean(proc.stderr)
    assert 'RCLError' not in proc.stderr


HOG_SCRIPT = textwrap.dedent("""
    import ctypes, sys
    from pfaco_ros import node, node_process

    def stuck(self, timeout=5.0, on_planner_stopped=None):
        # A stop that holds the interpreter for 60 s: a C call through PyDLL keeps the GIL.
        ctypes.PyDLL(None).sleep(60)

    node.PlannerNode.stop = stuck
    sys.exit(node_process.main([]))
""")


def test_a_stop_stuck_holding_the_interpreter_still_ends_the_process_with_0(dds):
    """The forced exit needs no Python thread: a kernel timer calls _exit (ExitTimer)."""
    _, env, _ = dds
    proc = subprocess.Popen([sys.executable, '-c', HOG_SCRIPT], env=env, text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    for line in proc.stderr:                  # the node is up once it says what it serves
        if 'planning with' in line:
            break
    proc.send_signal(signal.SIGTERM)
    try:
        # Far less than the 60 s the stop holds the interpreter; a threading.Timer would
        # wait for all of them.
        assert proc.wait(timeout=20.0) == 0   # no plan ran: the forced exit is 0
    finally:
        proc.kill()
        proc.wait()


SLOW_INPUT_SCRIPT = textwrap.dedent("""
    import sys, time
    from pfaco_ros import node_process, offload

    close = offload.Inbox.close

    def slow_close(self, timeout):
        # A world conversion still under way when the node stops: the stop waits for it.
        time.sleep(5.0)
        return close(self, timeout)

    offload.Inbox.close = slow_close
    sys.exit(node_process.main(sys.argv[1:]))
""")


@SIGNALS
def test_signal_mid_plan_while_a_world_converts_exits_0(dds, sig):
    """The planner joined, the forced exit is 0, whatever the world conversion still takes.

    (With the exit code taken only after the whole stop, this was 1: the timer armed at
    the signal, mid-plan, fired while the stop waited for the conversion.)
    """
    peer, env, start = dds
    node = start([sys.executable, '-c', SLOW_INPUT_SCRIPT] + LONG)
    world = load_world_file(default_world_path())
    assert peer.client.wait_for_service(timeout_sec=30.0), 'plan_path did not appear'
    peer.call_async(world.start, world.goal)
    peer.wait_for(lambda: peer.samples, FIRST_PLAN_TIMEOUT, 'the plan to run')
    assert node.stop(sig, timeout=10.0) == 0
    _clean(node.output()[1])


#: A bash script's background job (so the node inherits SIGINT ignored); bash prints the
#: node's pid and exits with the node's exit code (128 + N after death by signal N).
BASH_JOB = '"$@" >/dev/null & echo "$!"; wait "$!"'


def wait_for_python(pid: int, timeout: float = 10.0) -> None:
    """Wait until process ``pid`` runs Python (``env`` has blocked the signals and exec'd it).

    Before that a signal meets bash between its fork and exec, or env's own start (1-2
    ms): windows of the shell and the kernel that no program's code can close
    (docs/robustness.md, "Signals"; ``bench/signals.py --window`` measures them).
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with open(f'/proc/{pid}/cmdline', 'rb') as f:
                argv0 = f.read().split(b'\0', 1)[0]
        except OSError:          # it has already exited
            return
        if os.path.basename(argv0).startswith(b'python'):
            return
        time.sleep(0.0005)
    raise AssertionError(f'process {pid} did not start Python within {timeout} s')


def _signal_cycle(exe, env, via_bash, sig, delay):
    """Start the node, signal it ``delay`` s after Python started; return (exit code, stderr)."""
    argv = [exe] + ARGS
    if via_bash:
        argv = ['bash', '-c', BASH_JOB, 'bash'] + argv
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE if via_bash else
                            subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    pid = int(proc.stdout.readline()) if via_bash else proc.pid
    wait_for_python(pid)
    time.sleep(delay)                 # the random moment of the signal is the point here
    os.kill(pid, sig)
    try:
        _, err = proc.communicate(timeout=10.0)
    except subprocess.TimeoutExpired:
        os.kill(pid, signal.SIGKILL)
        proc.communicate()
        return 'hung', ''
    return proc.returncode, err


def test_one_signal_always_stops_the_node_at_any_moment(dds):
    """30 cycles: SIGINT or SIGTERM, a Python parent or a bash job, from Python's first moment."""
    _, env, _ = dds
    exe = executable('planner_node')
    rng = random.Random(12)
    # A third in the interpreter's first 30 ms, before any line of the script has run (the
    # signals are blocked from env on: without that, SIGTERM killed the node and SIGINT
    # inherited as ignored was lost); the others during the start-up or idle.
    cycles = [(k % 2 == 1, (signal.SIGINT, signal.SIGTERM)[k // 2 % 2],
               rng.uniform(0.0, 0.03) if k % 3 == 0 else rng.uniform(0.03, 3.0))
              for k in range(30)]
    with ThreadPoolExecutor(3) as pool:   # three nodes at a time keep the test short
        results = list(pool.map(lambda c: _signal_cycle(exe, env, *c), cycles))
    failed = [(c, code, err[-300:]) for c, (code, err) in zip(cycles, results)
              if code != 0 or 'Traceback' in err]
    assert not failed, failed


def test_startup_without_an_ament_index_uses_no_default_world(dds):
    _, env, _ = dds
    script = textwrap.dedent("""
        import rclpy
        from pfaco_ros.node import PlannerNode
        rclpy.init()
        node = PlannerNode()
        print('world_file=' + repr(node.config.world_file))
        node.destroy_node()
        rclpy.try_shutdown()
    """)
    bare = {k: v for k, v in env.items() if k != 'AMENT_PREFIX_PATH'}
    proc = subprocess.run([sys.executable, '-c', script], env=bare, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "world_file=''" in proc.stdout
    assert os.environ.get('AMENT_PREFIX_PATH'), 'the test itself runs with an index'


# ------------------------------------------------------------- QoS of the inputs
def _world_versions(peer, source):
    return [int(s['version']) for s in peer.statuses
            if s['_name'].endswith(': world') and s.get('source') == source]


def test_a_multi_mb_cloud_builds_the_world_on_its_first_publish(dds):
    """A reliable publisher's 3 MB cloud arrives whole, every time, over DDS."""
    peer, env, start = dds
    node = start([executable('planner_node')] + ARGS)
    assert peer.client.wait_for_service(timeout_sec=30.0), 'plan_path did not appear'
    peer.wait_for(lambda: peer.cloud_pub.get_subscription_count() > 0, 30.0, 'a match')
    rng = np.random.default_rng(3)
    for attempt in range(3):
        points = rng.uniform([-2.0, -6.0, 0.0], [10.0, 20.0, 6.0], size=(250_000, 3))
        msg = cloud(points)
        assert len(msg.data) > 2_900_000
        before = len(_world_versions(peer, 'obstacles'))
        peer.cloud_pub.publish(msg)        # once: no retry hides a lost cloud
        peer.wait_for(lambda: len(_world_versions(peer, 'obstacles')) > before, 60.0,
                      f'the world of cloud {attempt}')
    assert node.stop() == 0


WARNING = 'obstacles: a publisher offers QoS incompatible'


def _wait_for_log(node: Process, text: str, timeout: float) -> str:
    """Wait until the node's stderr has ``text`` (it writes no other signal of it)."""
    deadline = time.monotonic() + timeout
    while True:
        _, err = node.output()
        if text in err:
            return err
        assert node.popen.poll() is None, err
        assert time.monotonic() < deadline, f'no {text!r} within {timeout} s: {err}'
        time.sleep(0.05)


def test_a_publisher_the_node_cannot_hear_is_reported(dds):
    """A best-effort cloud publisher: WARN log and /diagnostics, naming topic and QoS."""
    peer, env, start = dds
    node = start([executable('planner_node')] + ARGS)
    assert peer.client.wait_for_service(timeout_sec=30.0), 'plan_path did not appear'
    # The service seen does not mean our /diagnostics listener is matched yet (under load
    # it was not): wait for it, the warning is a volatile status.
    peer.wait_for(lambda: peer.node.count_publishers('/diagnostics') > 0, 30.0,
                  "the node's /diagnostics publisher")
    lossy = peer.node.create_publisher(PointCloud2, '/obstacles', qos_profile_sensor_data)
    warning = peer.wait_for(lambda: peer.status(': input', topic='/obstacles'), 30.0,
                            'a warning about /obstacles')
    assert warning['_level'] == DiagnosticStatus.WARN
    assert 'RELIABILITY' in warning['_message'] and 'reliable' in warning['_message']
    peer.node.destroy_publisher(lossy)
    assert node.stop() == 0
    _, err = node.output()
    assert err.count(WARNING) == 1, err        # the event and the graph: one warning


def test_a_publisher_up_before_the_node_starts_is_reported_also_to_a_late_listener(dds):
    """Up before the node: one WARN log; a /diagnostics listener joining later gets it too.

    Before, the status was sent once, before any listener could match, so a listener that
    joined after it (here: always; at start-up, 1 in 5 of a peer's) never had it.
    """
    peer, env, start = dds
    lossy = peer.node.create_publisher(PointCloud2, '/obstacles', qos_profile_sensor_data)
    node = start([executable('planner_node')] + ARGS)
    _wait_for_log(node, WARNING, 60.0)
    heard = []
    got = threading.Event()

    def on_diagnostics(msg):
        for s in msg.status:
            if s.name.endswith(': input') and conv.status_values(s).get('topic') == '/obstacles':
                heard.append(s)
                got.set()

    late = peer.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    assert got.wait(30.0), 'a listener that joined after the warning never got it'
    assert heard[0].level == DiagnosticStatus.WARN
    assert 'RELIABILITY' in heard[0].message and 'reliable' in heard[0].message
    time.sleep(1.5)     # two graph checks (UNHEARD_CHECK_PERIOD): a duplicate would be logged
    peer.node.destroy_subscription(late)
    peer.node.destroy_publisher(lossy)
    assert node.stop() == 0
    _, err = node.output()
    assert err.count(WARNING) == 1, err
