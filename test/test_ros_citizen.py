"""What a ROS user sees: parameter mistakes reported, start-up errors in one line, --help
generated from the declared parameters, the bundled defaults, configuration checks across
nodes, output file modes, the recorder's empty run and ros2_control length commands.

Executables run as subprocesses where the user's view is an exit code or a message (each on a
private ``ROS_DOMAIN_ID``); the rest builds nodes in one process with its own context. Every
wait is for a condition, with a generous timeout.
"""

import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
import types

import numpy as np
from numpy.testing import assert_allclose
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from washout_ros import conversions as cv
from washout_ros.core import config as cfg
from washout_ros.core.errors import ConfigError
from washout_ros.core.platform import LEG_NAMES
from washout_ros.nodes import common, launcher
from washout_ros.nodes.inverse_kinematics import InverseKinematicsNode
from washout_ros.nodes.processes import executable_command, unique_domain_id
from washout_ros.nodes.sensation_evaluator import SensationEvaluatorNode
from washout_ros.nodes.vehicle_model import VehicleModelNode
from washout_ros.nodes.washout_filter import WashoutFilterNode
from washout_ros.replay import atomic_write

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                  reliability=ReliabilityPolicy.RELIABLE)
TIMEOUT_S = 90.0


def _env(domain):
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')


def _run(args, domain, **kwargs):
    return subprocess.run(args, env=_env(domain), capture_output=True, text=True,
                          timeout=TIMEOUT_S, stdin=subprocess.DEVNULL, **kwargs)


def _until_output(proc, text, log_path):
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        with open(log_path, encoding='utf-8') as fh:
            out = fh.read()
        if text in out:
            return out
        assert proc.poll() is None, out
        time.sleep(0.05)
    raise AssertionError(f'{text!r} never printed')


def _interrupt(proc):
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


# ------------------------------------------------------------------------------------------
# parameters given but not declared (issue 13, item 4)
# ------------------------------------------------------------------------------------------

def test_an_undeclared_override_is_warned_about_with_the_close_match(tmp_path):
    log_path = tmp_path / 'vehicle.log'
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(executable_command('vehicle_model') + [
            '--ros-args', '-p', 'mode:=cmd_vel', '-p', 'rate_hzz:=50.0'],
            env=_env(unique_domain_id(201)), stdout=log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL)
        try:
            out = _until_output(proc, "'rate_hzz'", log_path)
        finally:
            code = _interrupt(proc)
    assert code == 0
    line = next(ln for ln in out.splitlines() if "'mode'" in ln)
    assert 'WARN' in line and 'ignored' in line and 'did you mean source' in line, line
    line = next(ln for ln in out.splitlines() if "'rate_hzz'" in ln)
    assert 'did you mean rate_hz' in line, line


def test_undeclared_names_in_the_nodes_own_section_are_reported_shared_ones_not(tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    occupants:\n      names: [driver]\n'
                      'washout_filter:\n  ros__parameters:\n    washout_positon: [1.0, 0.0, '
                      '0.0]\n')
    argv = ['washout_filter', '--ros-args', '--params-file', str(params), '-p',
            'washout_filter:washout_position_ramp:=2.0', '-p', 'other_node:anything:=1']
    ctx = Context()
    rclpy.init(args=argv, context=ctx, domain_id=unique_domain_id(202))
    try:
        node = WashoutFilterNode(context=ctx)
        warnings = common.report_undeclared([node], argv)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert len(warnings) == 2, warnings
    typo = next(w for w in warnings if "'washout_positon'" in w)
    assert 'did you mean washout_position' in typo and str(params) in typo
    ramp = next(w for w in warnings if "'washout_position_ramp'" in w)
    assert 'did you mean washout_position_ramp_s' in ramp
    assert 'start_type_description_service' not in ramp     # rclpy's own are no hint


# ------------------------------------------------------------------------------------------
# start-up errors and --help (item 7)
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize('content, match', [
    (None, 'does not exist'),
    ('bad: [\n', 'not valid YAML at line'),
    ('- a\n- b\n', 'must map node names'),
    ('/**:\n  parameters:\n    a: 1\n', 'must hold a "ros__parameters:" mapping'),
    ('/**:\n  ros__parameters:\n    a: [1.0, x]\n', 'values of one type'),
])
@pytest.mark.parametrize('executable', ['washout_filter', 'washout_graph', 'optimizer'])
def test_a_parameter_file_that_cannot_be_used_is_one_line_and_non_zero(
        tmp_path, content, match, executable):
    path = tmp_path / 'params.yaml'
    if content is not None:
        path.write_text(content)
    proc = _run(executable_command(executable) + ['--ros-args', '--params-file', str(path)],
                unique_domain_id(203))
    assert proc.returncode != 0
    assert 'Traceback' not in proc.stderr + proc.stdout
    assert proc.stderr.count('\n') == 1 and match in proc.stderr, proc.stderr


def test_help_lists_every_declared_parameter_with_default_range_and_unit():
    proc = _run(executable_command('washout_filter') + ['--help'], unique_domain_id(204))
    assert proc.returncode == 0
    out = proc.stdout
    # the bundled file's value where it sets one, the range, read-only marks
    bundled = cfg.load_parameters(cfg.default_config_path(), 'washout_filter')
    r = ', '.join(repr(float(v)) for v in bundled['washout_position'])
    assert f'washout_position (double[3]) = [{r}] (config/washout.yaml)  [-50, 50]' in out
    assert 'frame_id (string) = platform_neutral  ro' in out
    # generated from what the node declares: every parameter of a running node is listed
    ctx = Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id(205))
    try:
        node = WashoutFilterNode(context=ctx)
        declared = set(node.list_parameters([], 0).names) - {
            'use_sim_time', 'start_type_description_service'}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    listed = {ln.split(' (')[0].strip() for ln in out.splitlines() if ln.startswith('  ')
              and not ln.startswith('      ') and ' (' in ln}
    assert declared <= listed, declared - listed


# ------------------------------------------------------------------------------------------
# defaults and configuration checks across nodes (item 6)
# ------------------------------------------------------------------------------------------

def test_a_bare_node_runs_on_the_bundled_config(tmp_path):
    domain = unique_domain_id(206)
    with open(tmp_path / 'wf.log', 'w') as log:
        proc = subprocess.Popen(executable_command('washout_filter'), env=_env(domain),
                                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = rclpy.create_node('defaults_test', context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        try:
            client = AsyncParameterClient(node, 'washout_filter')
            assert client.wait_for_services(timeout_sec=TIMEOUT_S)
            future = common.answered(
                lambda: client.get_parameters(['washout_position', 'translation.scale']),
                lambda t: executor.spin_once(timeout_sec=t), TIMEOUT_S)
            assert future is not None, 'washout_filter did not answer'
            values = future.result().values
        finally:
            executor.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)
            code = _interrupt(proc)
    bundled = cfg.load_parameters(cfg.default_config_path(), 'washout_filter')
    assert list(values[0].double_array_value) == bundled['washout_position']
    assert list(values[1].double_array_value) == bundled['translation.scale']
    assert code == 0


class Harness:
    def __init__(self, salt):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=unique_domain_id(salt))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.helper = rclpy.create_node('citizen_test', context=self.context)
        self.executor.add_node(self.helper)
        self.nodes = []

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, condition, timeout_s=TIMEOUT_S):
        deadline = time.monotonic() + timeout_s
        while not condition() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        return condition()

    def close(self):
        self.executor.shutdown()
        for n in self.nodes + [self.helper]:
            n.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def ros():
    h = Harness(207)
    yield h
    h.close()


def _status(msgs, name):
    for m in reversed(msgs):
        for status_name, values in cv.diagnostic_values(m):
            if status_name == name:
                level = next(s.level for s in m.status if s.name == name)
                message = next(s.message for s in m.status if s.name == name)
                return level, message, values
    return None


def test_nodes_whose_shared_configuration_differs_say_so_on_diagnostics(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    fast = [Parameter('diagnostics_period_s', value=0.1)]
    wf = ros.add(WashoutFilterNode(context=ros.context, parameter_overrides=fast + [
        Parameter('cabin.platform_centre_m', value=[0.8, 0.0, 0.0])]))
    ik = ros.add(InverseKinematicsNode(context=ros.context, parameter_overrides=fast + [
        Parameter('platform.max_length_m', value=1.4)]))
    se = ros.add(SensationEvaluatorNode(context=ros.context, parameter_overrides=[
        Parameter('fidelity_period_s', value=0.1)]))
    vm = ros.add(VehicleModelNode(context=ros.context, parameter_overrides=[
        Parameter('start_after_subscribers', value=100)]))
    got = []
    ros.helper.create_subscription(DiagnosticArray, 'diagnostics', got.append, DEEP)

    def differs():
        s = _status(got, 'sensation_evaluator: configuration')
        return s is not None and 'cabin.platform_centre_m' in s[1] and \
            'platform.max_length_m' in s[1]

    assert ros.spin_until(differs), [_status(got, n) for n in (
        'sensation_evaluator: configuration', 'washout_filter: configuration')]
    level, message, values = _status(got, 'sensation_evaluator: configuration')
    assert level == DiagnosticStatus.WARN
    assert 'cabin.platform_centre_m is [0.0, 0.0, 0.0] here, [0.8, 0.0, 0.0] on washout_filter' \
        in message
    assert 'platform.max_length_m is' in message and 'on inverse_kinematics' in message
    assert ros.spin_until(lambda: (_status(got, 'washout_filter: configuration') or
                                   (0, ''))[1].startswith('configuration differs'))
    # the vehicle model shares only gravity and rate with the others, and they agree
    assert ros.spin_until(lambda: 'same configuration as' in (
        _status(got, 'vehicle_model: configuration') or (0, ''))[1])
    assert wf and ik and se and vm


# ------------------------------------------------------------------------------------------
# output files follow the umask (item 8)
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize('umask, mode', [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_atomic_write_follows_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        atomic_write(tmp_path / 'out.json', '{}\n')
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / 'out.json').st_mode) == mode
    assert [p.name for p in tmp_path.iterdir()] == ['out.json']     # no temporary left


def test_optimizer_and_replay_outputs_are_0644_under_umask_022(tmp_path):
    out, hist = tmp_path / 'best.yaml', tmp_path / 'history.json'
    bag = os.path.join(ROOT, 'bags', 'fig6')
    proc = _run(executable_command('optimizer') + [
        '--bag', bag, '--max-iter', '1', '--swarm-size', '4', '--push', 'false', '--output',
        str(out), '--history', str(hist)], unique_domain_id(208), umask=0o022)
    assert proc.returncode == 0, proc.stderr
    replay = _run(executable_command('washout_replay') + [bag, '--out', str(tmp_path / 'eval')],
                  unique_domain_id(208), umask=0o022)
    assert replay.returncode == 0, replay.stderr
    files = [out, hist] + sorted((tmp_path / 'eval').iterdir())
    assert len(files) >= 4
    for f in files:
        assert stat.S_IMODE(os.stat(f).st_mode) == 0o644, f
    json.loads(hist.read_text())


# ------------------------------------------------------------------------------------------
# the recorder's empty run (item 9)
# ------------------------------------------------------------------------------------------

def test_a_recorder_that_recorded_nothing_says_so_writes_no_bag_and_exits_3(tmp_path):
    bag = tmp_path / 'empty'
    log_path = tmp_path / 'recorder.log'
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(executable_command('washout_recorder') + [
            '--ros-args', '-p', f'output:={bag}', '-p', 'topics:=[no/such_topic]'],
            env=_env(unique_domain_id(209)), stdout=log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL)
        try:
            _until_output(proc, 'recording', log_path)
        finally:
            code = _interrupt(proc)
    out = log_path.read_text()
    assert code == 3, out
    assert 'nothing was recorded' in out and 'no publisher of /no/such_topic' in out
    assert not bag.exists() and list(tmp_path.iterdir()) == [log_path]   # nor a partial one
    assert 'Traceback' not in out and 'WARN' not in out


# ------------------------------------------------------------------------------------------
# ros2_control length commands (item 10)
# ------------------------------------------------------------------------------------------

def test_length_commands_for_ros2_control_follow_the_joint_list(ros):
    order = ['leg_4', 'leg_5', 'leg_6', 'leg_1', 'leg_2', 'leg_3']
    ros.add(InverseKinematicsNode(context=ros.context, parameter_overrides=[
        Parameter('publish_commands', value=True),
        Parameter('command_topic', value='/platform_position_controller/commands'),
        Parameter('command_joints', value=order), Parameter('input_timeout_s', value=60.0)]))
    commands, joints = [], []
    ros.helper.create_subscription(Float64MultiArray, '/platform_position_controller/commands',
                                   commands.append, DEEP)
    ros.helper.create_subscription(JointState, 'platform/joint_states', joints.append, DEEP)
    from geometry_msgs.msg import PoseStamped
    pub = ros.helper.create_publisher(PoseStamped, 'platform/pose', DEEP)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0
                          and ros.helper.count_publishers(
                              '/platform_position_controller/commands') > 0)
    writer = cv.PoseWriter('platform_neutral')
    for k in range(5):
        pub.publish(writer.pack(10**9 + k * 10**7, [0.01 * k, 0.0, 0.0, 0.0, 0.02 * k, 0.0]))
    assert ros.spin_until(lambda: len(commands) >= 5 and len(joints) >= 5)
    for c, j in zip(commands, joints):
        assert list(c.layout.dim) == [] and len(c.data) == 6
        by_name = dict(zip(j.name, j.position))
        assert_allclose(c.data, [by_name[n] for n in order], rtol=0, atol=1e-12)
    assert not np.allclose(commands[0].data, commands[-1].data)


def test_length_commands_are_off_by_default_and_a_bad_joint_list_is_refused(ros):
    ik = ros.add(InverseKinematicsNode(context=ros.context))
    assert ik.get_parameter('publish_commands').value is False
    assert ros.helper.count_publishers('platform/length_commands') == 0
    with pytest.raises(ConfigError, match='command_joints must name each of leg_1'):
        InverseKinematicsNode(context=ros.context, parameter_overrides=[
            Parameter('command_joints', value=list(LEG_NAMES[:5]) + ['leg_1'])])


def test_float64_array_writer_matches_rclpy():
    from rclpy.serialization import deserialize_message

    msg = deserialize_message(cv.Float64ArrayWriter(6).pack([1.0, 2.0, 3.0, 4.0, 5.0, 6.5]),
                              Float64MultiArray)
    assert list(msg.data) == [1.0, 2.0, 3.0, 4.0, 5.0, 6.5] and list(msg.layout.dim) == []
    assert msg.layout.data_offset == 0


@pytest.mark.parametrize('entry', ['vehicle_model', 'washout_filter', 'inverse_kinematics',
                                   'sensation_evaluator', 'washout_graph'])
def test_live_executables_run_their_maths_on_one_thread(entry, monkeypatch):
    # each live entry point sets one BLAS/OpenMP thread before it imports its node (and with
    # it numpy), keeping what the user set; a stand-in node reports what it was started with
    module = 'washout_ros.nodes.graph' if entry == 'washout_graph' else \
        f'washout_ros.nodes.{entry}'
    node = types.ModuleType(module)
    node.main = lambda: {v: os.environ.get(v) for v in launcher.MATHS_THREADS}
    monkeypatch.setitem(sys.modules, module, node)
    monkeypatch.setattr(launcher, '_catch', lambda: None)
    saved = {v: os.environ.get(v) for v in launcher.MATHS_THREADS}
    try:
        for v in launcher.MATHS_THREADS:
            os.environ.pop(v, None)
        os.environ['OMP_NUM_THREADS'] = '3'
        assert getattr(launcher, entry)() == {'OPENBLAS_NUM_THREADS': '1',
                                              'OMP_NUM_THREADS': '3', 'MKL_NUM_THREADS': '1'}
    finally:
        for v, value in saved.items():
            if value is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = value


#: Child-process code: a second thread, started before the code that follows runs (as the
#: middleware's threads are before a node applies its priority); its id in ``tid[0]``. The
#: code ends with ``done.set(); t.join()``.
_WITH_A_SECOND_THREAD = """
import os, threading
ready, done = threading.Event(), threading.Event()
tid = []
def worker():
    tid.append(threading.get_native_id()); ready.set(); done.wait()
t = threading.Thread(target=worker); t.start(); ready.wait()
"""


def _run_with_a_second_thread(code):
    return subprocess.run([sys.executable, '-c', _WITH_A_SECOND_THREAD + code + """
done.set(); t.join()
"""], capture_output=True, text=True, timeout=60)


def test_realtime_priority_applies_to_every_thread_of_the_process():
    # As cpu_nice: the middleware's threads exist before the node applies it. In a child
    # process (SCHED_FIFO stays with the process); where the machine refuses it (no
    # CAP_SYS_NICE, no rtprio limit), the node warns and runs on (apply_realtime), and this
    # test has nothing to check.
    out = _run_with_a_second_thread("""
from washout_ros.nodes.common import set_realtime_process
try:
    set_realtime_process(7)
except PermissionError:
    print('refused')
else:
    for task in (threading.get_native_id(), tid[0]):
        print(os.sched_getscheduler(task) == os.SCHED_FIFO, os.sched_getparam(task).sched_priority)
""")
    assert out.returncode == 0, out.stderr
    if out.stdout.strip() == 'refused':
        pytest.skip('SCHED_FIFO refused on this machine')
    assert out.stdout.split() == ['True', '7', 'True', '7']


def test_a_refused_realtime_priority_is_a_warning_and_the_node_runs_on(monkeypatch):
    from washout_ros.nodes import common

    def refuse(*_):
        raise PermissionError(1, 'Operation not permitted')

    class Node:
        warnings = []

        def has_parameter(self, name):
            return name == 'realtime_priority'

        def get_parameter(self, name):
            return type('P', (), {'value': 50})()

        def get_logger(self):
            return type('L', (), {'warning': Node.warnings.append,
                                  'info': lambda *_: None})()

    monkeypatch.setattr(common.os, 'sched_setscheduler', refuse)
    assert common.apply_realtime(Node()) == 0
    assert 'realtime_priority 50 refused' in Node.warnings[0]
    assert 'rtprio' in Node.warnings[0]


def test_cpu_nice_applies_to_every_thread_of_the_process():
    # os.nice changes only the calling thread; the middleware's threads exist before the node
    # applies cpu_nice. Raising niceness cannot be undone without root: in a child process.
    out = _run_with_a_second_thread("""
from washout_ros.nodes.common import renice_process
before = os.getpriority(os.PRIO_PROCESS, tid[0])
renice_process(3)
print(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) - before,
      os.getpriority(os.PRIO_PROCESS, tid[0]) - before)
""")
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['3', '3']


def test_parameter_services_start_once_the_node_is_ready(ros, monkeypatch):
    # rclpy starts them at the top of Node.__init__, before a node has loaded its compiled
    # kernels: a client then waited for a node that was not spinning. Each node's service is
    # now started last (common.serve_parameters), after its publishers; and it answers.
    ready_when_served = {}
    real = common.ParameterService

    def served(node):
        ready_when_served.setdefault(node.get_name(), []).append(hasattr(node, '_diag_pub'))
        return real(node)

    def early(node):
        ready_when_served.setdefault(node.get_name(), []).append(False)
        return real(node)

    monkeypatch.setattr(common, 'ParameterService', served)
    monkeypatch.setattr(rclpy.node, 'ParameterService', early)    # rclpy's own, at the top
    for make in (WashoutFilterNode, InverseKinematicsNode, SensationEvaluatorNode,
                 VehicleModelNode):
        ros.add(make(context=ros.context))
    # once each, ready
    assert ready_when_served == {name: [True] for name in (
        'washout_filter', 'inverse_kinematics', 'sensation_evaluator', 'vehicle_model')}
    client = AsyncParameterClient(ros.helper, 'inverse_kinematics')
    assert client.wait_for_services(timeout_sec=TIMEOUT_S)
    future = common.answered(lambda: client.get_parameters(['rate_hz']),
                             lambda t: ros.executor.spin_once(timeout_sec=t), TIMEOUT_S)
    assert future is not None and future.result().values[0].double_value > 0


class _Future:
    def __init__(self, done):
        self._done = done

    def done(self):
        return self._done


def test_a_request_whose_answer_is_lost_is_sent_again():
    # the first answer lost (the reply path not matched yet), the second one arrives
    sent = []

    def send():
        sent.append(_Future(done=len(sent) > 0))
        return sent[-1]

    future = common.answered(send, lambda t: None, timeout_s=60.0, resend_s=0.001)
    assert future is sent[1] and len(sent) == 2
    # an answer late rather than lost is taken when it comes
    sent.clear()

    def arrives(timeout_sec):
        if len(sent) >= 3:
            sent[0]._done = True

    assert common.answered(lambda: sent.append(_Future(False)) or sent[-1], arrives,
                           timeout_s=60.0, resend_s=0.001) is sent[0]
    # never answered: None once the time is up
    sent.clear()
    assert common.answered(lambda: sent.append(_Future(False)) or sent[-1], lambda t: None,
                           timeout_s=0.05, resend_s=0.01) is None
    assert sent


class _Logger:
    def __init__(self):
        self.lines = []
        self.said = threading.Event()

    def info(self, line):
        self.lines.append(line)
        self.said.set()


class _Node:
    def __init__(self):
        self.logger = _Logger()

    def get_logger(self):
        return self.logger


def test_a_long_warm_up_says_why_the_node_is_not_up_yet_and_a_short_one_nothing():
    slow = _Node()
    with common.loading_kernels(slow, after_s=0.0):
        assert slow.logger.said.wait(30.0)       # said while the warm-up still runs
    assert 'first start on this machine compiles it' in slow.logger.lines[0]
    assert slow.logger.lines[1].startswith('compiled maths ready after ')
    quick = _Node()
    with common.loading_kernels(quick, after_s=600.0):
        pass
    assert quick.logger.lines == []
