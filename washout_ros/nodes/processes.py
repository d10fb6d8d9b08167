"""The four executables as separate processes, without ``launch`` (tests and benchmarks).

:class:`GraphProcesses` starts ``vehicle_model``, ``washout_filter``, ``inverse_kinematics`` and
``sensation_evaluator`` as subprocesses (the console scripts next to the running Python, else
``python -m washout_ros.nodes.<name>``), on a given ``ROS_DOMAIN_ID``, each with the same
parameter file and ``-p`` overrides, and always stops them: ``terminate`` (SIGTERM: rclpy's
signal handler shuts the node down), then ``kill`` after a grace period. Use it as a context
manager so that a failing test or an interrupted benchmark leaves no process behind.
"""

import os
import signal
import subprocess
import sys
import time

from washout_ros.nodes.launcher import single_threaded_maths

__all__ = ['GraphProcesses', 'EXECUTABLES', 'DOWNSTREAM', 'executable_command',
           'unique_domain_id', 'DownstreamWatch']

#: The graph, in the order of the chain.
EXECUTABLES = ('vehicle_model', 'washout_filter', 'inverse_kinematics', 'sensation_evaluator')
#: Everything after the vehicle model: start these first, and the source once they are up.
DOWNSTREAM = EXECUTABLES[1:]


class DownstreamWatch:
    """Whether the downstream graph is complete, as ``node`` sees it and as its nodes say.

    A DDS participant that misses another's first announcements finds it only at the next
    periodic one (seconds later), and discovery is per pair: that ``node`` sees every endpoint
    does not mean the washout filter's publisher has found the inverse kinematics' reader, and a
    best-effort reader loses what was sent before that. So this listens to the nodes' own
    ``<node>: connections`` statuses on ``diagnostics``
    (:func:`washout_ros.nodes.common.connections_status`), and :meth:`ready` holds once every
    link of the chain is matched at both ends. A test or benchmark starts ``vehicle_model`` (or
    its own source of ``vehicle/imu``) once it holds; the source's own link is its business
    (``vehicle_model`` waits for ``start_after_subscribers``).
    """

    #: ``{node: {endpoint: count}}``: the links between the downstream nodes, at both ends.
    LINKS = {'washout_filter': {'readers./platform/pose': 1},
             'inverse_kinematics': {'writers./platform/pose': 1,
                                    'readers./platform/joint_states': 1},
             'sensation_evaluator': {'writers./platform/joint_states': 1}}

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray

        from washout_ros.nodes.common import LOW_RATE_QOS

        self._node = node
        #: the latest ``connections`` values heard from each node
        self.heard = {}
        self._sub = node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics,
                                             LOW_RATE_QOS)

    def _on_diagnostics(self, msg):
        from washout_ros import conversions as cv

        for name, values in cv.diagnostic_values(msg):
            if name.endswith(': connections'):
                self.heard[name.split(':', 1)[0]] = values

    def missing(self, extra_joint_state_readers=0, source_readers=False):
        """The links not (yet) matched, as ``node: endpoint`` texts; empty when ready.

        ``extra_joint_state_readers``: readers of ``platform/joint_states`` besides the
        evaluator (a test's own subscription). ``source_readers``: the washout filter and the
        evaluator must also have matched a publisher of ``vehicle/imu`` (a test that publishes
        it itself).
        """
        n = self._node
        out = []
        if not (n.count_subscribers('vehicle/imu') >= 2
                and n.count_publishers('platform/joint_states') >= 1
                and n.count_subscribers('platform/joint_states') >= 1 + extra_joint_state_readers
                and n.count_publishers('sensation/fidelity') >= 1):
            out.append(f'{n.get_name()}: graph endpoints')
        for name, links in self.LINKS.items():
            links = dict(links)
            if name == 'inverse_kinematics':
                links['readers./platform/joint_states'] += extra_joint_state_readers
            if source_readers and name != 'inverse_kinematics':
                links['writers./vehicle/imu'] = 1
            got = self.heard.get(name, {})
            out += [f'{name}: {key}' for key, count in links.items()
                    if int(got.get(key, 0)) < count]
        return out

    def ready(self, extra_joint_state_readers=0, source_readers=False):
        return not self.missing(extra_joint_state_readers, source_readers)

    def destroy(self):
        self._node.destroy_subscription(self._sub)


def executable_command(name):
    """How to run the executable ``name``: its console script if installed, else ``-m``."""
    script = os.path.join(os.path.dirname(sys.executable), name)
    if os.path.isfile(script) and os.access(script, os.X_OK):
        return [script]
    return [sys.executable, '-m', f'washout_ros.nodes.{name}']


def unique_domain_id(salt=0):
    """A ``ROS_DOMAIN_ID`` in 1..200 from the process id, so parallel runs do not hear each
    other (DDS domains above about 230 run out of ports)."""
    return 1 + (os.getpid() * 7 + salt) % 200


def _ros_value(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_ros_value(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


class GraphProcesses:
    """Start the graph's executables; stop them on exit.

    Parameters
    ----------
    domain_id : int
        ``ROS_DOMAIN_ID`` of every process.
    params_file : str, optional
        ``--params-file`` for every process.
    parameters : dict, optional
        ``{executable: {name: value}}`` ``-p`` overrides (``'*'`` applies to all).
    executables : sequence of str
        Which to start (default all four).
    log_dir : str, optional
        Where each process's output goes (``<name>.log``); default: discarded.
    """

    def __init__(self, domain_id, params_file=None, parameters=None, executables=EXECUTABLES,
                 log_dir=None):
        self.domain_id = int(domain_id)
        self.params_file = params_file
        self.parameters = parameters or {}
        self.executables = tuple(executables)
        self.log_dir = log_dir
        self.processes = {}
        self._logs = []

    def command(self, name):
        cmd = executable_command(name) + ['--ros-args']
        if self.params_file:
            cmd += ['--params-file', self.params_file]
        for scope in ('*', name):
            for key, value in self.parameters.get(scope, {}).items():
                cmd += ['-p', f'{key}:={_ros_value(value)}']
        return cmd

    def start(self):
        # as the console scripts do it (launcher), also for the ``-m`` fallback
        env = single_threaded_maths(dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id),
                                         PYTHONUNBUFFERED='1'))
        for name in self.executables:
            if self.log_dir:
                log = open(os.path.join(self.log_dir, f'{name}.log'), 'w')
                self._logs.append(log)
                out = log
            else:
                out = subprocess.DEVNULL
            self.processes[name] = subprocess.Popen(self.command(name), env=env, stdout=out,
                                                    stderr=subprocess.STDOUT,
                                                    stdin=subprocess.DEVNULL)
        return self

    def alive(self):
        """Names of the processes still running."""
        return [n for n, p in self.processes.items() if p.poll() is None]

    def cpu_seconds(self):
        """``{name: user + system CPU seconds}`` of the running processes (Linux /proc)."""
        out = {}
        tick = os.sysconf('SC_CLK_TCK')
        for name, p in self.processes.items():
            try:
                with open(f'/proc/{p.pid}/stat') as fh:
                    fields = fh.read().rsplit(')', 1)[1].split()
                out[name] = (int(fields[11]) + int(fields[12])) / tick
            except (OSError, IndexError, ValueError):
                pass
        return out

    def stop(self, grace_s=5.0):
        """SIGTERM every process, SIGKILL what is left after ``grace_s``; returns exit codes."""
        for p in self.processes.values():
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace_s
        for p in self.processes.values():
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in self._logs:
            log.close()
        self._logs = []
        return {n: p.returncode for n, p in self.processes.items()}

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
        return False
