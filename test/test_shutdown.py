"""Every executable stops cleanly on Ctrl-C as ``ros2 launch`` and a terminal send it, and on
SIGTERM.

Each executable runs as a subprocess in its own process group (``start_new_session``), as
launch starts it, on a private ``ROS_DOMAIN_ID``. Once data flows through it, its process group
gets one of three stops: SIGINT twice 50 ms apart (the terminal's Ctrl-C and launch's own
SIGINT to the group), SIGINT alone, SIGTERM. Each must exit 0 (the optimizer: 130, its
documented "interrupted, best so far written"), and its output must hold no ``Traceback``,
``Fatal Python error``, ``terminate called`` or ``Failed to publish``; ``washout_graph`` must
print its fidelity summary, the recorder must have written its bag.

How often: the four nodes of the launch file (started together, as the launch does, so data
flows through the real chain) and ``washout_graph`` with a looping scenario are stopped
``WASHOUT_SHUTDOWN_REPEAT`` times (default 10) with each stop; the recorder and the optimizer,
which share the nodes' shutdown code (``ShutdownSignals``) or have their own small handler, 2
times each (``WASHOUT_SHUTDOWN_REPEAT_FEW``). Nothing waits a fixed time for the processes:
every wait is for a condition (data seen, process exited) with a generous timeout; the only
fixed pause is the 50 ms between the two SIGINTs, which is the stimulus, not an assumption
about speed.

A teardown that hangs in the middleware (a Fast DDS 2.14 deadlock, README *Shutdown tests*) is
ended by the nodes' watchdog (``common.release_middleware``) with the node's exit code and a
line on stderr; the test then passes, as the user's stop did, and reports the line as a
warning.
"""

import os
import signal
import subprocess
import threading
import time
import warnings

import pytest
import rclpy
from rclpy.context import Context
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from washout_ros.core.config import default_config_path
from washout_ros.nodes.common import make_executor
from washout_ros.nodes.processes import executable_command, EXECUTABLES, unique_domain_id

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REPEAT = int(os.environ.get('WASHOUT_SHUTDOWN_REPEAT', '10'))
REPEAT_FEW = int(os.environ.get('WASHOUT_SHUTDOWN_REPEAT_FEW', '2'))
FORBIDDEN = ('Traceback', 'Fatal Python error', 'terminate called', 'Failed to publish')
#: What common.release_middleware prints when its watchdog ends a teardown that hangs.
WATCHDOG = 'the middleware did not finish stopping within'
STOPS = {
    'sigint_twice_50ms': [(signal.SIGINT, 0.05), (signal.SIGINT, 0.0)],
    'sigint': [(signal.SIGINT, 0.0)],
    'sigterm': [(signal.SIGTERM, 0.0)],
}
DATA_TIMEOUT_S = 90.0
EXIT_TIMEOUT_S = 30.0
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                  reliability=ReliabilityPolicy.RELIABLE)


class Listener:
    """Counts messages on some topics, spun in a thread (its own context and domain)."""

    def __init__(self, domain, topics):
        from rclpy.serialization import deserialize_message  # noqa: F401 (loads typesupport)
        from sensor_msgs.msg import Imu, JointState

        types = {'vehicle/imu': Imu, 'platform/joint_states': JointState,
                 'sensation/driver/simulator': Imu}
        self.counts = dict.fromkeys(topics, 0)
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('shutdown_test', context=self.ctx)
        for topic in topics:
            self.node.create_subscription(types[topic], topic,
                                          lambda data, t=topic: self._count(t), DEEP, raw=True)
        self.executor = make_executor(self.ctx)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _count(self, topic):
        self.counts[topic] += 1

    def _spin(self):
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def wait_for_more(self, before, n, procs, timeout_s=DATA_TIMEOUT_S):
        """Until every topic got ``n`` more messages than ``before``; fails if a process
        exits meanwhile."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(self.counts[t] - before[t] >= n for t in self.counts):
                return
            dead = [p.args for p in procs if p.poll() is not None]
            assert not dead, f'exited before data flowed: {dead}'
            time.sleep(0.02)
        raise AssertionError(f'no data within {timeout_s} s: {self.counts} (before {before})')

    def close(self):
        self._stop.set()
        self._thread.join()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _start(cmd, domain, log_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    log = open(log_path, 'w')
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True, cwd=ROOT)
    proc.log_file = log
    proc.log_path = log_path
    return proc


def _stop(procs, stop):
    for sig, pause in STOPS[stop]:
        for p in procs:
            try:
                os.killpg(p.pid, sig)      # the process group, as launch signals it
            except ProcessLookupError:
                pass
        if pause:
            time.sleep(pause)


def _finish(procs):
    """Exit codes and outputs; kills (and reports) whatever does not exit in time."""
    results = []
    deadline = time.monotonic() + EXIT_TIMEOUT_S
    for p in procs:
        try:
            code = p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            # where it waits: the entry points print every thread's stack on SIGUSR1, and gdb
            # (where installed) the native stacks, the middleware's threads included
            os.killpg(p.pid, signal.SIGUSR1)
            try:
                p.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                pass
            native = _native_stacks(p.pid)
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            code = 'hung'
        else:
            native = ''
        p.log_file.close()
        with open(p.log_path, encoding='utf-8', errors='replace') as fh:
            results.append((os.path.basename(p.args[0]), code, fh.read() + native))
    return results


def _native_stacks(pid):
    """Every thread's native stack of a process that does not stop, by gdb ('' without gdb)."""
    import shutil
    if shutil.which('gdb') is None:
        return ''
    try:
        out = subprocess.run(['gdb', '-p', str(pid), '-batch', '-ex', 'thread apply all bt 30'],
                             capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f'\n(gdb failed: {exc})'
    return '\nnative stacks (gdb):\n' + out.stdout[-20000:]


def _check(results, expected_code=0):
    for name, code, output in results:
        assert code == expected_code, f'{name} exited {code}:\n{output}'
        for bad in FORBIDDEN:
            assert bad not in output, f'{name} printed {bad!r}:\n{output}'
        if WATCHDOG in output:
            # the bounded teardown ended a middleware deadlock (common.release_middleware):
            # the user saw a clean stop, but say so in the test report
            warnings.warn(next(line for line in output.splitlines() if WATCHDOG in line))


def _kill_all(procs):
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


@pytest.mark.parametrize('stop', list(STOPS))
def test_the_launch_files_four_nodes_stop_cleanly(stop, tmp_path):
    domain = unique_domain_id(140 + list(STOPS).index(stop))
    config = default_config_path()
    listener = Listener(domain, ['platform/joint_states', 'sensation/driver/simulator'])
    try:
        for trial in range(REPEAT):
            before = dict(listener.counts)
            procs = []
            try:
                for name in EXECUTABLES:
                    cmd = executable_command(name) + ['--ros-args', '--params-file', config]
                    if name == 'vehicle_model':
                        cmd += ['-p', 'scenario_loop:=true', '-p', 'scenario_duration_s:=2.0']
                    procs.append(_start(cmd, domain, tmp_path / f'{name}_{trial}.log'))
                listener.wait_for_more(before, 20, procs)
                _stop(procs, stop)
                _check(_finish(procs))
            finally:
                _kill_all(procs)
    finally:
        listener.close()


@pytest.mark.parametrize('stop', list(STOPS))
def test_washout_graph_with_a_looping_scenario_stops_cleanly_with_its_summary(stop, tmp_path):
    domain = unique_domain_id(150 + list(STOPS).index(stop))
    listener = Listener(domain, ['platform/joint_states'])
    try:
        for trial in range(REPEAT):
            before = dict(listener.counts)
            cmd = executable_command('washout_graph') + [
                '--ros-args', '-p', 'scenario_loop:=true', '-p', 'scenario_duration_s:=2.0']
            procs = [_start(cmd, domain, tmp_path / f'graph_{trial}.log')]
            try:
                listener.wait_for_more(before, 20, procs)
                _stop(procs, stop)
                results = _finish(procs)
                _check(results)
                output = results[0][2]
                assert 'washout_graph:' in output and 'specific force MSE' in output, output
            finally:
                _kill_all(procs)
    finally:
        listener.close()


@pytest.mark.parametrize('stop', list(STOPS))
def test_recorder_stops_cleanly_and_writes_its_bag(stop, tmp_path):
    domain = unique_domain_id(160 + list(STOPS).index(stop))
    listener = Listener(domain, ['vehicle/imu'])
    try:
        for trial in range(REPEAT_FEW):
            bag = tmp_path / f'bag_{trial}'
            before = dict(listener.counts)
            procs = [
                _start(executable_command('washout_recorder') + [
                    '--ros-args', '-p', f'output:={bag}', '-p', 'topics:=[vehicle/imu]'],
                    domain, tmp_path / f'recorder_{trial}.log'),
                _start(executable_command('vehicle_model') + [
                    '--ros-args', '-p', 'scenario_loop:=true', '-p', 'start_after_subscribers:=2'],
                    domain, tmp_path / f'vehicle_{trial}.log')]
            try:
                # vehicle_model starts once the recorder and the listener subscribe
                listener.wait_for_more(before, 50, procs)
                _stop(procs, stop)
                results = _finish(procs)
                _check(results)
                assert (bag / 'metadata.yaml').is_file(), results[0][2]
                assert 'wrote' in results[0][2]
            finally:
                _kill_all(procs)
    finally:
        listener.close()


@pytest.mark.parametrize('stop', list(STOPS))
def test_optimizer_stops_cleanly_and_writes_the_best_so_far(stop, tmp_path):
    domain = unique_domain_id(170 + list(STOPS).index(stop))
    for trial in range(REPEAT_FEW):
        out = tmp_path / f'best_{trial}.yaml'
        cmd = executable_command('optimizer') + [
            '--bag', os.path.join(ROOT, 'bags', 'fig6'), '--max-iter', '100000', '--max-evals',
            '100000000', '--push', 'false', '--output', str(out), '--history',
            str(tmp_path / f'history_{trial}.json')]
        procs = [_start(cmd, domain, tmp_path / f'optimizer_{trial}.log')]
        try:
            deadline = time.monotonic() + DATA_TIMEOUT_S
            while time.monotonic() < deadline and procs[0].poll() is None:
                with open(procs[0].log_path, encoding='utf-8') as fh:
                    if 'iteration 1/' in fh.read():
                        break
                time.sleep(0.05)
            assert procs[0].poll() is None
            _stop(procs, stop)
            results = _finish(procs)
            _check(results, expected_code=130)
            assert out.is_file() and 'wrote' in results[0][2]
        finally:
            _kill_all(procs)


def test_the_executables_are_all_covered():
    # every console script that runs a ROS node is stopped above (washout_replay, make_bags,
    # experiments and demo are offline commands without a ROS context)
    covered = set(EXECUTABLES) | {'washout_graph', 'washout_recorder', 'optimizer'}
    with open(os.path.join(ROOT, 'setup.py'), encoding='utf-8') as fh:
        scripts = {line.split('=')[0].strip(" '") for line in fh
                   if '= washout_ros.nodes.' in line}
    assert scripts == covered, scripts ^ covered
