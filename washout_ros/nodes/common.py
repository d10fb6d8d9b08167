"""What every node shares: parameter declaration and validation, QoS, dropped-sample counts, main.

Parameters
----------
Each node lists its parameters as :class:`Spec` s and declares them in one
``declare_parameters`` call (:func:`declare`), each with a ``ParameterDescriptor``
(description, range, ``read_only`` for structure such as the platform geometry). rclpy checks
the range of scalar doubles and integers itself; it ignores ranges on arrays, so
:func:`check_specs` checks every element of an array against its spec's range, and the on-set
callback (:func:`validator`) runs that check and then the core's own constructors on the
candidate values: a rejected set returns ``SetParametersResult(successful=False, reason=...)``
with the core's message and changes nothing. State is rebuilt afterwards, in one step, by the
node's post-set callback.

QoS of every endpoint (the table for the README; all volatile, keep last N)
--------------------------------------------------------------------------
| topic | node | dir | QoS | why |
|---|---|---|---|---|
| `vehicle/imu` | vehicle_model | pub | reliable, 100 | recorders get all; 0.1 s slack at 1 kHz |
| `vehicle/imu` | washout_filter, sensation_evaluator | sub | best effort, 50 | sensor data |
| `vehicle/cmd_vel` | vehicle_model | sub | best effort, 10 | any publisher; command held |
| `platform/pose` | washout_filter | pub | reliable, 100 | as `vehicle/imu` |
| `platform/twist` | washout_filter | pub | reliable, 100 | as `vehicle/imu` |
| `platform/pose` | inverse_kinematics | sub | best effort, 50 | sensor data |
| `platform/joint_states` | inverse_kinematics | pub | reliable, 100 | as `vehicle/imu` |
| `platform/joint_states` | sensation_evaluator | sub | best effort, 50 | sensor data |
| `sensation/<o>/vehicle`, `.../simulator` | sensation_evaluator | pub | reliable, 100 | blocks |
| `sensation/fidelity` | sensation_evaluator | pub | reliable, 10 | about 1 Hz |
| `diagnostics` | all four | pub | reliable, 10 | the `/diagnostics` convention |
| `platform/markers` | inverse_kinematics | pub | reliable, 5 | RViz/Foxglove default |
| `platform/length_commands` | inverse_kinematics | pub | reliable, 10 | ros2_control input |
| `diagnostics` | all four | sub | reliable, 10 | configuration check |

``qos_profile_sensor_data`` keeps 5 samples: 5 ms at 1 kHz, less than a scheduling hiccup of a
Python process on a loaded two-core machine. Measured with ``bench/live_graph.py`` at 1 kHz:
depth 5 lost 4 and 11 of 10,001 samples in two 10 s runs, depth 50 none of 20,001. The
subscriptions therefore use the sensor-data profile with a deeper history (:data:`SENSOR_QOS`);
everything else about it (best effort, volatile) is ``qos_profile_sensor_data``. A
best-effort reader drops what arrives when its history is full, never blocks the publisher,
and never replays stale samples.
"""

import array
from contextlib import contextmanager
from dataclasses import dataclass
import difflib
import gc
import math
import os
import signal
import sys
import threading
import time

import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.parameter import Parameter
from rclpy.parameter_service import ParameterService
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    qos_profile_sensor_data,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
import yaml

from washout_ros.core.config import (
    default_config_path,
    flatten,
    METHODS,
    MPC_PARAMETER_NAMES,
    PLATFORM_PARAMETER_NAMES,
    WASHOUT_PARAMETER_NAMES,
)
from washout_ros.core.errors import ConfigError, WashoutError
from washout_ros.core.mpc import MpcParameters
from washout_ros.core.platform import PlatformGeometry
from washout_ros.core.washout import WashoutParameters
from washout_ros.nodes.watchdog import exit_later

__all__ = [
    'Spec', 'declare', 'values', 'check_specs', 'validator', 'DropCounter', 'run',
    'make_executor', 'spin_until_shutdown',
    'SENSOR_QOS', 'STREAM_QOS', 'LOW_RATE_QOS', 'MARKER_QOS', 'COMMAND_QOS', 'COMMAND_OUT_QOS',
    'washout_specs', 'cueing_specs', 'platform_specs', 'OPTIONAL_DOUBLE_ARRAY',
    'ShutdownSignals',
    'init_or_exit', 'with_default_params', 'report_undeclared', 'parameter_help',
    'print_help_if_asked', 'ConfigConsensus', 'connections_status', 'EXIT_CONFIG',
    'ros_arguments',
    'check_params_file', 'params_file_problem', 'rcl_reason', 'watch_garbage_collection',
    'Throttle', 'prime_logging',
    'nice_spec', 'apply_nice', 'node_factory', 'realtime_spec', 'set_realtime_process',
    'apply_realtime', 'release_executor', 'release_middleware', 'TEARDOWN_TIMEOUT_S',
]

RCLError = rclpy_implementation.RCLError

#: Subscriptions to the high-rate streams: ``qos_profile_sensor_data`` with depth 50.
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                        reliability=qos_profile_sensor_data.reliability,
                        durability=qos_profile_sensor_data.durability)
#: Publishers of the high-rate streams.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: Diagnostics and fidelity (about 1 Hz).
LOW_RATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
MARKER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
#: Length commands to ros2_control: what ``forward_command_controller`` subscribes with
#: (``rclcpp::SystemDefaultsQoS``: reliable, volatile, keep last 10). A stale command is never
#: worth replaying, so nothing is kept for late joiners.
COMMAND_OUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)

#: Default of a :class:`Spec` that is optional: a typed double array without a value.
OPTIONAL_DOUBLE_ARRAY = Parameter.Type.DOUBLE_ARRAY


@dataclass(frozen=True)
class Spec:
    """One declared parameter.

    Attributes
    ----------
    name : str
        Dotted ROS name (``translation.scale``).
    default : bool, int, float, str, list, or a ``Parameter.Type``
        The value when the node is given none; a ``Parameter.Type`` declares a typed parameter
        without a value (it then stays unset unless a file or an override gives one).
    description : str
        With units.
    low, high : float, optional
        Inclusive range; for arrays, of every element.
    read_only : bool
        Structure fixed at start-up (geometry, frames, topology).
    length : int, optional
        Required number of elements of an array.
    """

    name: str
    default: object
    description: str
    low: float = None
    high: float = None
    read_only: bool = False
    length: int = None

    def descriptor(self):
        d = ParameterDescriptor(name=self.name, description=self.description,
                                read_only=self.read_only)
        extra = []
        if self.length is not None:
            extra.append(f'{self.length} values')
        if self.low is not None or self.high is not None:
            low = -math.inf if self.low is None else self.low
            high = math.inf if self.high is None else self.high
            extra.append(f'each in [{low:g}, {high:g}]')
            integer = isinstance(self.default, int) and not isinstance(self.default, bool)
            if integer:
                d.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
            elif math.isfinite(low) and math.isfinite(high):
                d.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                             to_value=float(high), step=0.0)]
        if extra:
            d.additional_constraints = '; '.join(extra)
        return d


def declare(node, specs):
    """Declare ``specs`` in one ``declare_parameters`` call; returns :func:`values`.

    The start-up values get the same element-wise checks as a later set (rclpy checks the
    ranges of scalars only); a violation raises :class:`ConfigError`.
    """
    node.declare_parameters('', [(s.name, s.default, s.descriptor()) for s in specs])
    current = values(node, specs)
    reason = check_specs(specs, current)
    if reason is not None:
        raise ConfigError(reason)
    return current


def values(node, specs):
    """Current values ``{name: value}`` of the declared ``specs`` (unset optional ones left out).
    """
    out = {}
    for s in specs:
        if isinstance(s.default, Parameter.Type):
            p = node.get_parameter_or(s.name)
            if p.type_ == Parameter.Type.NOT_SET:
                continue
        else:
            p = node.get_parameter(s.name)
        out[s.name] = _python(p.value)
    return out


def _python(value):
    # Parameters set through the service arrive as array.array; the core and messages want
    # plain lists.
    return value.tolist() if isinstance(value, array.array) else value


def check_specs(specs, params):
    """Reason (str) why ``params`` break their specs' length or range, or None.

    Only the names in ``params`` are checked.
    """
    by_name = {s.name: s for s in specs}
    for name, value in params.items():
        s = by_name.get(name)
        if s is None:
            continue
        if isinstance(value, (list, tuple, np.ndarray)) and not isinstance(value, str):
            items = list(value)
            if s.length is not None and len(items) != s.length:
                return f'{name} must have {s.length} values, got {len(items)}'
        else:
            items = [value]
        for v in items:
            if isinstance(v, float) and not math.isfinite(v):
                return f'{name} must be finite, got {v}'
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                if s.low is not None and v < s.low or s.high is not None and v > s.high:
                    low = -math.inf if s.low is None else s.low
                    high = math.inf if s.high is None else s.high
                    return (f'{name} = {value} is outside [{low:g}, {high:g}]'
                            + (' (every element)' if len(items) > 1 else ''))
    return None


def validator(node, specs, build):
    """An on-set callback: range checks, then ``build(candidate)`` must not raise.

    ``candidate`` is the node's current values of ``specs`` updated with the request; ``build``
    constructs the core objects from it (raising a :class:`WashoutError` with a message that
    says what to change). Parameters not in ``specs`` are left to others.
    """
    owned = {s.name for s in specs}

    def callback(parameters):
        request = {p.name: _python(p.value) for p in parameters if p.name in owned}
        if not request:
            return SetParametersResult(successful=True)
        reason = check_specs(specs, request)
        if reason is None:
            candidate = values(node, specs)
            candidate.update(request)
            try:
                build(candidate)
            except WashoutError as exc:
                reason = str(exc)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    return callback


class Throttle:
    """At most one log line per key and ``period_s``, deciding before rclpy is called.

    rclpy's own ``throttle_duration_sec`` is decided inside the logger, after it has found the
    calling frame with ``inspect.getframeinfo`` (source lookup, ``realpath`` of every module
    on the first call): 20-100 ms the first time, tens of microseconds every time after,
    also for the calls it then drops. A node that drops every sample of a burst at 1 kHz
    (``fading_after_fault`` for two seconds) spent its time there. Here a dropped line costs
    one dictionary look-up and a clock read.
    """

    def __init__(self, logger, period_s=1.0):
        self._logger = logger
        self._period_s = float(period_s)
        self._next = {}

    def due(self, key):
        """True (and the key's next slot taken) when a line for ``key`` may be logged now."""
        now = time.monotonic()
        if now < self._next.get(key, 0.0):
            return False
        self._next[key] = now + self._period_s
        return True

    def warning(self, key, message):
        if self.due(key):
            self._logger.warning(message)

    def error(self, key, message):
        if self.due(key):
            self._logger.error(message)


def nice_spec(default):
    """The ``cpu_nice`` parameter of a node run as its own process."""
    return Spec('cpu_nice', default, 'niceness this process adds to itself at start-up when '
                'run as its own executable (0: none; below 0 needs root or CAP_SYS_NICE, and '
                'is refused with a warning otherwise): the control path (washout_filter, '
                'inverse_kinematics) may go below 0 so that it gets a core first on a busy '
                'machine; sensation_evaluator, which only monitors, goes above', -20, 19,
                read_only=True)


def _for_every_thread(apply):
    """``apply(tid)`` for every thread of this process (``/proc/self/task``; where that does
    not exist, ``apply(0)``: the calling thread). A thread that ends meanwhile is skipped;
    any other OSError (a refusal) is raised."""
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            apply(tid)
        except ProcessLookupError:
            continue          # a thread that has ended meanwhile


def renice_process(value):
    """Add ``value`` to the niceness of every thread of this process.

    Linux keeps a niceness per thread and ``os.nice`` changes only the caller's: the threads
    the middleware started with the node (Fast DDS' receive and event threads, through which
    every message reaches the executor) kept the ordinary priority and waited for a core like
    anything else on the machine. Threads started later inherit from their creator. Where
    ``/proc/self/task`` does not exist, the calling thread's. Raises OSError when refused.
    """
    def renice(tid):
        current = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, max(-20, min(19, current + value)))

    _for_every_thread(renice)


def apply_nice(node):
    """:func:`renice_process` by ``cpu_nice`` for a node that runs alone in its process (its
    ``main``)."""
    return _apply_to_process(node, 'cpu_nice', renice_process,
                             'running at the ordinary priority')


def _apply_to_process(node, name, apply, otherwise):
    """``apply(value)`` of the node's parameter ``name`` when it is set; the value applied,
    0 when unset or refused (then a warning: ``name value refused (reason); otherwise``)."""
    value = node.get_parameter(name).value
    if not value:
        return 0
    try:
        apply(value)
    except OSError as exc:
        node.get_logger().warning(f'{name} {value} refused ({exc.strerror}); {otherwise}')
        return 0
    return value


def realtime_spec():
    """The ``realtime_priority`` parameter of a control-path node run as its own process."""
    return Spec('realtime_priority', 0, 'SCHED_FIFO priority this process gives every one of '
                'its threads at start-up when run as its own executable (0: none, the ordinary '
                'scheduler; 1-99: real time, ahead of every ordinary process, as a ros2_control '
                'controller manager runs; needs CAP_SYS_NICE or an rtprio limit in '
                '/etc/security/limits.conf, and is refused with a warning otherwise)', 0, 99,
                read_only=True)


def set_realtime_process(priority):
    """Put every thread of this process under ``SCHED_FIFO`` at ``priority`` (1-99).

    As for :func:`renice_process`, the middleware's threads (through which every message
    reaches the executor) exist before the node applies it; threads started later inherit the
    policy from their creator. Raises OSError when refused (no CAP_SYS_NICE, no rtprio limit).
    """
    param = os.sched_param(int(priority))
    _for_every_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO, param))


def apply_realtime(node):
    """:func:`set_realtime_process` by ``realtime_priority`` for a node that declares it and
    runs alone in its process (its ``main``); the priority applied (0 when none or refused)."""
    if not node.has_parameter('realtime_priority'):
        return 0
    value = _apply_to_process(
        node, 'realtime_priority', set_realtime_process,
        'running under the ordinary scheduler. Give the user an rtprio limit (for example '
        '"@realtime - rtprio 99" in /etc/security/limits.conf and the user in group realtime) '
        'or CAP_SYS_NICE')
    if value:
        node.get_logger().info(f'running under SCHED_FIFO at priority {value}')
    return value


def node_factory(cls):
    """A factory for :func:`run`: the node, then its ``cpu_nice`` and ``realtime_priority``
    applied."""
    def factory():
        node = cls()
        apply_nice(node)
        apply_realtime(node)
        return node

    factory.__module__ = cls.__module__
    return factory


def prime_logging():
    """Fill ``inspect``'s module caches now, at start-up: the first log line of a node
    otherwise pays for them (about 24 ms of CPU, measured on a dropped NaN sample)."""
    import inspect
    inspect.getframeinfo(inspect.currentframe())


class DropCounter:
    """Counts dropped messages per reason and warns, throttled to one line per second and
    reason (:class:`Throttle`)."""

    def __init__(self, node):
        self._throttle = Throttle(node.get_logger(), 1.0)
        self.counts = {}

    def drop(self, reason, detail=''):
        count = self.counts.get(reason, 0) + 1
        self.counts[reason] = count
        if self._throttle.due(reason):
            self._throttle._logger.warning(
                f'dropped a message: {reason}{": " + detail if detail else ""} '
                f'({count} so far)')

    @property
    def total(self):
        return sum(self.counts.values())

    def as_values(self):
        return {f'dropped_{k}': v for k, v in sorted(self.counts.items())}


# ------------------------------------------------------------------------------------------
# Specs shared by several nodes
# ------------------------------------------------------------------------------------------

_WASHOUT_DOC = {
    'translation.scale': ('gain on specific force x, y, z (eq. 1), dimensionless; 0 switches '
                          'an axis off', 0.0, 2.0),
    'translation.cutoff_rad_s': ('natural frequency of the 2nd-order translational high-pass '
                                 '(eq. 1) per axis, rad/s', 0.0, 100.0),
    'translation.damping_ratio': ('damping ratio of the translational high-pass per axis',
                                  0.0, 10.0),
    'translation.break_rad_s': ('break frequency of the 1st-order translational high-pass '
                                '(eq. 1) per axis, rad/s', 0.0, 100.0),
    'tilt.cutoff_rad_s': ('natural frequency of the tilt-coordination low-pass (eq. 2), '
                          '[x -> pitch, y -> roll], rad/s', 0.0, 100.0),
    'tilt.damping_ratio': ('damping ratio of the tilt-coordination low-pass, [x, y]', 0.0,
                           10.0),
    'tilt.max_angle_rad': ('tilt-coordination angle limit [pitch, roll], rad (below pi/2)',
                           0.0, 1.5),
    'tilt.max_rate_rad_s': ('tilt-coordination rate limit [pitch, roll], rad/s (keep it below '
                            'the rotation perception threshold, about 3 deg/s)', 0.0, 2.0),
    'translation.limit_m_s2': ('soft limit L tanh(u/L) of the translational input per axis, '
                               'm/s^2 (0: none)', 0.0, 100.0),
    'rotation.limit_rad_s': ('soft limit L tanh(u/L) of the rotational input per axis, rad/s '
                             '(0: none)', 0.0, 20.0),
    'tilt.scale': ('gain of the tilt channel on the low-passed specific force [x, y], '
                   'dimensionless, independent of translation.scale', 0.0, 2.0),
    'tilt.max_acceleration_rad_s2': ('tilt-coordination angular-acceleration limit [pitch, '
                                     'roll], rad/s^2 (the tilt brakes in time for its target)',
                                     0.0, 100.0),
    'rotation.scale': ('gain on angular velocity [roll, pitch, yaw] (eq. 4), dimensionless',
                       0.0, 2.0),
    'rotation.cutoff_rad_s': ('natural frequency of the 2nd-order rotational high-pass (eq. 4) '
                              'per axis, rad/s', 0.0, 100.0),
    'rotation.damping_ratio': ('damping ratio of the rotational high-pass per axis', 0.0, 10.0),
    'transfer.angular_acceleration_cutoff_hz': ('corner of the band-limited derivative that '
                                                'estimates angular acceleration (eq. 5), Hz',
                                                0.1, 1000.0),
    'gravity_m_s2': ('local gravity, m/s^2', 9.7, 9.9),
    'gravity_mode': ('reid_nahon: the translational channel takes the specific force in the '
                     "cabin's attitude, less gravity (no double cue of a tilt); paper: the "
                     'body-frame specific force with g removed from z (eqs. 1-4 as printed)',
                     None, None),
    'pivot_mode': ('washout_point: the cabin moves about the washout position (it is the '
                   "cabin's motion reference point); paper: the platform rotates about its own "
                   'centre whatever the washout position (step 5 as printed)', None, None),
}


def _plain(value):
    if isinstance(value, np.ndarray):
        return [float(v) for v in value]
    if isinstance(value, (str, int)):     # an int stays an integer parameter
        return value
    return float(value)


def _field_specs(names, docs, defaults):
    """Specs of the ROS parameters ``names`` (name -> field of the dataclass ``defaults``),
    described by ``docs`` (name -> description, low, high), defaulting to its values."""
    out = []
    for name, field in names.items():
        description, low, high = docs[name]
        default = _plain(getattr(defaults, field))
        length = len(default) if isinstance(default, list) else None
        out.append(Spec(name, default, description, low, high, length=length))
    return out


def washout_specs():
    """Specs of the classical washout's parameters (names of ``WASHOUT_PARAMETER_NAMES``)."""
    return _field_specs(WASHOUT_PARAMETER_NAMES, _WASHOUT_DOC, WashoutParameters())


_MPC_DOC = {
    'mpc.control_period_s': ('time between solves of the model predictive cueing, s', 0.001,
                             1.0),
    'mpc.horizon_s': ('prediction horizon, s', 0.01, 10.0),
    'mpc.horizon_steps': ('steps over the horizon', 1, 100),
    'mpc.fine_steps': ('leading steps of one control period each (the rest share the '
                       'remainder of the horizon)', 0, 100),
    'mpc.weight.specific_force': ('weight on the perceived specific-force error [x, y, z], per '
                                  'm/s^2', 0.0, 1e4),
    'mpc.weight.angular_velocity': ('weight on the perceived angular-velocity error [roll, '
                                    'pitch, yaw], per rad/s', 0.0, 1e4),
    'mpc.weight.position': ('home pull on the pose [x, y, z, roll, pitch, yaw], per m and rad',
                            0.0, 1e4),
    'mpc.weight.velocity': ('weight on the pose rate, per m/s and rad/s', 0.0, 1e4),
    'mpc.weight.acceleration': ('weight on the commanded acceleration, per m/s^2 and rad/s^2',
                                0.0, 1e4),
    'mpc.weight.jerk': ('weight on the change of the commanded acceleration, per m/s^3 and '
                        'rad/s^3', 0.0, 1e4),
    'mpc.prediction_cutoff_hz': ('the constant prediction holds the vehicle motion below this '
                                 'frequency; what lies above fades with its time constant, Hz',
                                 0.01, 100.0),
    'mpc.prediction_decay_s': ("time constant of the held motion's decay over the horizon, s "
                               '(0: held)', 0.0, 100.0),
    'mpc.prediction_persistence_s': ('the low-passed motion that has kept its sign this long is '
                                     'held without decay (its least magnitude over that '
                                     'window), s (0: off)', 0.0, 100.0),
    'mpc.prediction_persistence_share': ('the share of what has lasted that the prediction '
                                         'holds (the odds it lasts the horizon)', 0.0, 1.0),
    'mpc.prediction_age_gain': ("per axis [x, y, z, roll, pitch, yaw]: the held motion's "
                                'decay lengthens by this many seconds per second it has kept '
                                'its sign without easing beyond prediction_age_onset_s (0: a '
                                'fixed decay)', 0.0, 100.0),
    'mpc.prediction_age_onset_s': ('per axis: how long the motion must have kept its sign '
                                   'without easing before its predicted decay lengthens, s',
                                   0.0, 100.0),
    'mpc.terminal_weight': ('scale of the terminal cost: the cost-to-go of bringing the '
                            'platform home from where the horizon ends (0: none)', 0.0, 1e3),
    'mpc.split_hz': ('frequency split per axis [x, y, z, roll, pitch, yaw]: the classical '
                     'filter renders the motion above it, the MPC below, Hz (0 on every axis: '
                     'the MPC renders everything)', 0.0, 100.0),
    'mpc.budget_s': ('time budget of one solve; a solve past it falls back (counted on '
                     'diagnostics), s (0: none)', 0.0, 1.0),
    'mpc.length_margin_m': ('actuator length margin the MPC keeps inside the stroke, m', 0.0,
                            1.0),
    'mpc.rate_margin': ('fraction of the actuator rate limit the MPC keeps in reserve', 0.0,
                        0.99),
    'mpc.max_iter': ('OSQP iteration limit per solve', 1, 100000),
    'mpc.head_position_m': ('the head whose perception the MPC models (the head_position_m of '
                            'the master occupant): relative to the upper platform centre, '
                            'platform frame, m', -10.0, 10.0),
}


def cueing_specs():
    """Specs of the cueing method (``method``) and of the MPC (``MPC_PARAMETER_NAMES``)."""
    return [Spec('method', METHODS[0], 'cueing method: classical (the washout filter, eqs. 1-4) '
                 'or mpc (model predictive cueing); a change crossfades like other '
                 'parameters')] + _field_specs(MPC_PARAMETER_NAMES, _MPC_DOC, MpcParameters())


_PLATFORM_DOC = {
    'platform.base_radius_m': ('radius of the base joint circle, m', 0.05, 20.0),
    'platform.base_joint_spacing_rad': ('angle between the two base joints of a pair, rad',
                                        0.0, 2.0944),
    'platform.platform_radius_m': ('radius of the upper platform joint circle, m', 0.05, 20.0),
    'platform.platform_joint_spacing_rad': ('angle between the two platform joints of a pair, '
                                            'rad', 0.0, 2.0944),
    'platform.neutral_height_m': ('height of the upper platform centre above the base centre '
                                  'at neutral, m', 0.01, 20.0),
    'platform.min_length_m': ('shortest actuator length, joint to joint (eq. 7), m', 0.01,
                              50.0),
    'platform.max_length_m': ('longest actuator length, joint to joint (eq. 7), m', 0.01, 50.0),
    'platform.max_rate_m_s': ('largest actuator speed, m/s', 1e-3, 20.0),
}


def platform_specs():
    """Read-only specs of the platform geometry (``PLATFORM_PARAMETER_NAMES``; default layout:
    ``PlatformGeometry.default()``), plus the optional explicit joint arrays."""
    g = PlatformGeometry.default()
    defaults = {
        'platform.base_radius_m': 1.0, 'platform.base_joint_spacing_rad': math.radians(20.0),
        'platform.platform_radius_m': 0.7,
        'platform.platform_joint_spacing_rad': math.radians(20.0),
        'platform.neutral_height_m': float(g.neutral_height_m),
        'platform.min_length_m': float(g.min_length_m),
        'platform.max_length_m': float(g.max_length_m),
        'platform.max_rate_m_s': float(g.max_rate_m_s),
    }
    out = []
    for name in PLATFORM_PARAMETER_NAMES:
        description, low, high = _PLATFORM_DOC[name]
        out.append(Spec(name, defaults[name], description, low, high, read_only=True))
    out += [Spec('platform.base_joints_m', OPTIONAL_DOUBLE_ARRAY,
                 'explicit base joints instead of the radii layout: 18 numbers, x, y, z of '
                 'leg_1 ... leg_6 in the base frame, m', -50.0, 50.0, read_only=True, length=18),
            Spec('platform.platform_joints_m', OPTIONAL_DOUBLE_ARRAY,
                 'explicit platform joints: 18 numbers, x, y, z of leg_1 ... leg_6 in the '
                 'platform frame, m', -50.0, 50.0, read_only=True, length=18)]
    return out


# ------------------------------------------------------------------------------------------
# Configuration shared between nodes
# ------------------------------------------------------------------------------------------

def _config_text(value):
    value = _python(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return '[' + ', '.join(_config_text(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


class ConfigConsensus:
    """What this node's configuration shares with the other nodes of the graph, compared.

    Several nodes hold copies of the same configuration: the platform geometry
    (``inverse_kinematics``, ``sensation_evaluator``), ``cabin.platform_centre_m``, gravity
    and the derivative corner (``washout_filter``, ``sensation_evaluator``), the rate
    (``vehicle_model``, ``inverse_kinematics``). Started with different parameter files, they
    would each work and the fidelity they report would be wrong without a word. So each node
    publishes its copies on ``diagnostics`` (status ``<node>: configuration``, keys
    ``config.<parameter>``), reads the other nodes' statuses there, and reports WARN naming
    every parameter on which another node of the same namespace holds another value.
    """

    PREFIX = 'config.'

    def __init__(self, node, shared):
        from diagnostic_msgs.msg import DiagnosticArray

        self._name = node.get_name()
        self.own = {self.PREFIX + k: _config_text(v) for k, v in sorted(shared.items())}
        self.heard = set()
        #: ``{(other node, parameter): (value here, value there)}``
        self.disagreements = {}
        self._sub = node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics,
                                             LOW_RATE_QOS)

    def update(self, shared):
        """New values of (some of) this node's shared parameters (after a set)."""
        changed = set()
        for k, v in shared.items():
            text = _config_text(v)
            if self.own.get(self.PREFIX + k) != text:
                self.own[self.PREFIX + k] = text
                changed.add(k)
        # what was compared against the old values is compared again at the next message
        if changed:
            self.disagreements = {key: v for key, v in self.disagreements.items()
                                  if key[1] not in changed}

    def _on_diagnostics(self, msg):
        from washout_ros import conversions as cv

        for name, values in cv.diagnostic_values(msg):
            if not name.endswith(': configuration'):
                continue
            other = name.split(':', 1)[0]
            if other == self._name:
                continue
            self.heard.add(other)
            for key, theirs in values.items():
                mine = self.own.get(key)
                if mine is None:
                    continue
                parameter = key[len(self.PREFIX):]
                if mine != theirs:
                    self.disagreements[other, parameter] = (mine, theirs)
                else:
                    self.disagreements.pop((other, parameter), None)

    def status(self):
        """A ``(name, level, message, hardware_id, values)`` status for ``diagnostics``."""
        if self.disagreements:
            level = 'warn'
            message = 'configuration differs from other nodes: ' + '; '.join(
                f'{p} is {mine} here, {theirs} on {other}'
                for (other, p), (mine, theirs) in sorted(self.disagreements.items()))
        elif self.heard:
            level, message = 'ok', 'same configuration as ' + ', '.join(sorted(self.heard))
        else:
            level, message = 'ok', 'no other node of the graph heard yet'
        values = dict(self.own)
        values['disagreements'] = len(self.disagreements)
        return (f'{self._name}: configuration', level, message, 'washout_ros', values)


def connections_status(node):
    """What ``node``'s own endpoints are matched with: a status for ``diagnostics``.

    Values ``readers.<topic>`` (subscriptions matched with each of its publishers) and
    ``writers.<topic>`` (publishers matched with each of its subscriptions), fully resolved
    topic names, ``diagnostics`` and ``/parameter_events`` left out. A graph seen from a third
    node (``ros2 topic info``) only says that both ends exist; whether *they* have found each
    other (DDS discovery is per pair, and a best-effort reader loses what a writer sent before
    the match) only the two ends know. Tests and benchmarks wait for this before they start a
    source (:class:`washout_ros.nodes.processes.DownstreamWatch`); a user reads why a topic is
    silent.
    """
    skip = {node.resolve_topic_name('diagnostics'), '/parameter_events'}
    values, idle = {}, []
    for pub in node.publishers:
        if pub.topic_name not in skip:
            values[f'readers.{pub.topic_name}'] = pub.get_subscription_count()
    for sub in node.subscriptions:
        if sub.topic_name not in skip:
            count = sub.get_publisher_count()
            values[f'writers.{sub.topic_name}'] = count
            if count == 0:
                idle.append(sub.topic_name)
    message = ('no publisher matched on ' + ', '.join(idle)) if idle else \
        'a publisher matched on every input'
    return (f'{node.get_name()}: connections', 'ok', message, 'ros_graph', values)


# ------------------------------------------------------------------------------------------
# Start-up: arguments, parameter files, help
# ------------------------------------------------------------------------------------------

#: Exit code of a start-up error (a parameter file, value or type that cannot work).
EXIT_CONFIG = 2

# ROS arguments that take a value (rcl's arguments.c), besides -p and --params-file
_ROS_VALUE_FLAGS = {'-r', '--remap', '-e', '--enclave', '--log-level', '--log-config-file',
                    '--log-file-name'}


def ros_arguments(argv):
    """``(overrides, params_files)`` given in the ``--ros-args`` sections of ``argv``.

    ``overrides``: ``[(node or None, name, text)]`` of every ``-p [node:]name:=value``;
    ``params_files``: the ``--params-file`` paths, in order.
    """
    overrides, files = [], []
    inside = False
    items = list(argv[1:])
    i = 0
    while i < len(items):
        a = items[i]
        i += 1
        if a == '--ros-args':
            inside = True
        elif a == '--':
            inside = False
        elif inside and a in ('-p', '--param') and i < len(items):
            rule = items[i]
            i += 1
            lhs, sep, value = rule.partition(':=')
            if not sep:
                continue
            node, _, name = lhs.rpartition(':')
            overrides.append((node or None, name, value))
        elif inside and a == '--params-file' and i < len(items):
            files.append(items[i])
            i += 1
        elif inside and a in _ROS_VALUE_FLAGS:
            i += 1
    return overrides, files


def _check_parameter_tree(tree, where):
    for key, value in tree.items():
        if isinstance(value, dict):
            reason = _check_parameter_tree(value, f'{where}.{key}')
            if reason:
                return reason
        elif isinstance(value, list):
            kinds = {type(v) for v in value}
            if any(isinstance(v, (dict, list)) for v in value) or len(kinds) > 1 and \
                    kinds != {int, float}:
                return (f'{where}.{key} must be a list of values of one type (a double array '
                        'needs a decimal point on every element: 1.0, not 1)')
    return None


def check_params_file(path):
    """Reason (one line) why ``path`` cannot be a ROS 2 parameter file, or None.

    The checks rcl would make, made first so that the user gets one line instead of rcl's
    error log and rclpy's traceback: the file exists and is readable, is YAML, maps node
    names to ``ros__parameters`` mappings, and its lists hold values of one type.
    """
    if not os.path.exists(path):
        return f'parameter file {path} does not exist'
    if os.path.isdir(path):
        return f'parameter file {path} is a directory'
    try:
        with open(path, encoding='utf-8') as fh:
            doc = yaml.safe_load(fh)
    except (OSError, UnicodeDecodeError) as exc:
        return f'cannot read parameter file {path}: {exc}'
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        return f'parameter file {path} is not valid YAML{where}'
    if doc is None:
        return None
    if not isinstance(doc, dict):
        return f'parameter file {path} must map node names to ros__parameters'
    for section, body in doc.items():
        if not isinstance(body, dict) or not isinstance(body.get('ros__parameters'), dict):
            return (f'parameter file {path}: section {section!r} must hold a '
                    '"ros__parameters:" mapping')
        reason = _check_parameter_tree(body['ros__parameters'], f'{section}')
        if reason:
            return f'parameter file {path}: {reason}'
    return None


def rcl_reason(exc):
    """rcl's error text on one line, without the C source location it appends."""
    text = ' '.join(str(exc).split())
    return text.split(', at /')[0]


def params_file_problem(argv):
    """The reason the first unusable ``--params-file`` of ``argv`` cannot be used, or None."""
    for path in ros_arguments(argv)[1]:
        reason = check_params_file(path)
        if reason is not None:
            return reason
    return None


def init_or_exit(argv, prog, context=None):
    """``rclpy.init`` without rclpy's signal handlers (:class:`ShutdownSignals`).

    A parameter file that cannot be used, or ROS arguments rcl refuses, are reported in one
    line on stderr; returns False then (the caller exits with :data:`EXIT_CONFIG`).
    """
    reason = params_file_problem(argv)
    if reason is not None:
        print(f'{prog}: {reason}', file=sys.stderr)
        return False
    try:
        rclpy.init(args=argv, context=context,
                   signal_handler_options=SignalHandlerOptions.NO)
    except (RCLError, RuntimeError, ValueError) as exc:
        print(f'{prog}: {rcl_reason(exc)}', file=sys.stderr)
        return False
    return True


def with_default_params(argv):
    """``argv`` with the bundled ``config/washout.yaml`` as the first parameter file.

    A node started without a parameter file then runs on the same values as the launch file
    and ``washout_graph``; a file given on the command line comes after it and overrides it
    (ROS applies parameter files in order).
    """
    argv = list(argv)
    try:
        path = default_config_path()
    except WashoutError:
        return argv
    return argv[:1] + ['--ros-args', '--params-file', path, '--'] + argv[1:]


#: Parameters every rclpy node declares: never a useful hint for a misspelt name.
_RCLPY_PARAMETERS = {'use_sim_time', 'start_type_description_service'}


def _close_matches(name, value, declared, descriptions):
    found = difflib.get_close_matches(name, sorted(set(declared) - _RCLPY_PARAMETERS), n=3,
                                      cutoff=0.4)
    # a value that one parameter documents as a choice (``-p mode:=cmd_vel`` for source)
    quoted = f"'{value}'"
    for other in sorted(declared):
        if quoted in descriptions.get(other, '') and other not in found:
            found.append(other)
    return found


def _node_sections(node):
    name = node.get_name()
    full = node.get_fully_qualified_name()
    return {name, '/' + name, full, full.lstrip('/')}


def report_undeclared(nodes, argv):
    """Warn about every parameter given to ``nodes`` that none of them declares.

    ROS silently drops an override of a parameter the node never declares, so a typo or a
    wrong name (``-p mode:=cmd_vel`` where the parameter is ``source``) would leave the node
    on its default without a word. Checked: each ``-p`` override (without a node prefix: by
    any of ``nodes``; with one, by that node) and the entries of each parameter file's section
    for the node by name (the ``/**`` sections are shared by every node and hold other nodes'
    parameters, so they are not checked). Returns the warnings.
    """
    overrides, files = ros_arguments(argv)
    declared = {}
    descriptions = {}
    for n in nodes:
        names = set(n.list_parameters([], 0).names)
        declared[n.get_name()] = names
        for p in names:
            d = n.describe_parameter(p)
            descriptions[p] = d.description
    everything = set().union(*declared.values()) if declared else set()
    warnings = []

    def warn(node, name, value, source, scope):
        if name in scope or name.startswith('qos_overrides.'):
            return
        hint = _close_matches(name, value, scope, descriptions)
        text = (f'parameter {name!r} ({source}) is not a parameter of {node} and is ignored'
                + (f'; did you mean {", ".join(hint)}?' if hint else '')
                + ' (--help lists the parameters)')
        warnings.append(text)

    for target, name, value in overrides:
        if target is None:
            warn('/'.join(sorted(declared)), name, value, f'-p {name}:={value}', everything)
        elif target.lstrip('/').rsplit('/', 1)[-1] in declared:
            short = target.lstrip('/').rsplit('/', 1)[-1]
            warn(short, name, value, f'-p {target}:{name}:={value}', declared[short])
    for path in files:
        try:
            with open(path, encoding='utf-8') as fh:
                doc = yaml.safe_load(fh) or {}
        except (OSError, yaml.YAMLError):
            continue
        for n in nodes:
            for section in _node_sections(n) & set(doc):
                body = doc[section].get('ros__parameters') or {}
                for name, value in flatten(body).items():
                    warn(n.get_name(), name, value, f'section {section} of {path}',
                         declared[n.get_name()])
    if nodes:
        logger = nodes[0].get_logger()
        for text in warnings:
            logger.warning(text)
    return warnings


def _range_text(s):
    if s.low is None and s.high is None:
        return ''
    low = -math.inf if s.low is None else s.low
    high = math.inf if s.high is None else s.high
    return f'[{low:g}, {high:g}]'


def _type_text(value):
    if isinstance(value, Parameter.Type):
        return {Parameter.Type.DOUBLE_ARRAY: 'double[]'}.get(value, str(value))
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'int'
    if isinstance(value, float):
        return 'double'
    if isinstance(value, str):
        return 'string'
    if isinstance(value, (list, tuple)):
        inner = _type_text(value[0]) if value else 'double'
        return f'{inner}[]'
    return type(value).__name__


def parameter_help(specs, node_name=None):
    """The parameter list of ``--help``, generated from the specs the node declares.

    Per parameter: name, type, default (the bundled ``config/washout.yaml``'s value where it
    sets one, which is what the node starts with; else the code default), range (rclpy enforces
    it at start-up and on every set), read-only, and the description with its unit.
    """
    try:
        from washout_ros.core.config import load_parameters
        bundled = load_parameters(default_config_path(), node_name)
    except WashoutError:
        bundled = {}
    lines = ['Parameters (default: the bundled config/washout.yaml where it sets the '
             'parameter, else the built-in value; ro: read-only at runtime):']
    seen = set()
    for s in specs:
        if s.name in seen:
            continue
        seen.add(s.name)
        if s.name in bundled:
            default = f'{_config_text(bundled[s.name])} (config/washout.yaml)'
        elif isinstance(s.default, Parameter.Type):
            default = 'unset'
        else:
            default = _config_text(s.default)
        type_text = _type_text(s.default)
        if s.length is not None:
            type_text = type_text.replace('[]', f'[{s.length}]')
        extra = ', '.join(t for t in (_range_text(s), 'ro' if s.read_only else '') if t)
        lines.append(f'  {s.name} ({type_text}) = {default}' + (f'  {extra}' if extra else ''))
        lines.append(f'      {s.description}')
    return '\n'.join(lines)


def print_help_if_asked(args, doc, specs=None, node_name=None):
    """True (after printing ``doc`` and the parameters of ``specs``) if the non-ROS arguments
    ask for ``-h``/``--help``.

    A ROS node ignores arguments outside ``--ros-args``, so without this ``--help`` would start
    the node (and, for ``washout_graph``, drive a simulation) instead of explaining it.
    """
    from rclpy.utilities import remove_ros_args
    argv = list(sys.argv if args is None else args)
    try:
        user = remove_ros_args(argv)[1:]
    except RuntimeError:    # malformed ROS arguments (rclpy.init reports them), --help inside
        user = argv[1:]
    if not any(a in ('-h', '--help') for a in user):
        return False
    name = os.path.basename(argv[0]) if argv else 'node'
    print(f'usage: ros2 run washout_ros {name} [--ros-args -p NAME:=VALUE ... '
          '--params-file FILE]\n')
    print((doc or '').strip())
    if specs:
        print()
        print(parameter_help(specs, node_name))
    return True


# ------------------------------------------------------------------------------------------
# Shutdown and main
# ------------------------------------------------------------------------------------------

#: Longest time the main loop waits for an event before it looks at the stop request, s.
SPIN_TIMEOUT_S = 0.1


class ShutdownSignals:
    """SIGINT and SIGTERM as a request to stop, never as an exception.

    rclpy's own handlers shut the context down inside the signal handler, then Python raises
    ``KeyboardInterrupt`` wherever the main thread is. In a callback that the EventsExecutor
    called from C++ that exception escapes through pybind11 and aborts the process
    (``terminate called after throwing ... error_already_set``); elsewhere a callback that was
    already due publishes on the dead context (``Failed to publish: publisher's context is
    invalid``), and a second SIGINT (``ros2 launch`` sends one to the process group while the
    terminal's Ctrl-C reaches it too) raises in the clean-up. So the nodes run with rclpy's
    handlers off (``SignalHandlerOptions.NO``) and with these instead: the first signal sets
    :attr:`signum`; the main loop sees it between two callbacks (within
    :data:`SPIN_TIMEOUT_S`) and stops; later signals change nothing. Nodes are destroyed and
    the context shut down only after the last callback has returned, so nothing publishes on
    an invalid context, and summaries are printed with everything still valid.
    """

    def __init__(self):
        self.signum = None

    def install(self):
        """Install the handlers; a signal the entry point caught during the imports
        (:mod:`washout_ros.nodes.launcher`) counts as received."""
        from washout_ros.nodes.launcher import early_request

        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._handler)
        if self.signum is None:
            self.signum = early_request()
        return self

    def _handler(self, signum, frame):
        if self.signum is None:
            self.signum = signum

    @staticmethod
    def ignore_from_now_on():
        """Ignore SIGINT and SIGTERM for the rest of the process (call it last in ``main``).

        At exit the interpreter puts ``SIG_DFL`` back for every signal that has a Python
        handler, so a second Ctrl-C arriving while the process finalises (launch's SIGINT 50 ms
        after the terminal's) would kill it with -2 after a clean shutdown. An ignored signal
        is left ignored; SIGKILL, launch's last resort, still works.
        """
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)

    def __bool__(self):
        return self.signum is not None


@contextmanager
def loading_kernels(node, after_s=2.0):
    """Around a node's warm-up (the first call of each compiled kernel): if it takes longer
    than ``after_s``, say on the log why the node is not up yet, and when it is.

    numba caches what it compiles (``__pycache__`` beside the package, or ``NUMBA_CACHE_DIR``);
    a first start on a machine compiles it: measured here, four nodes started together on
    2 cores, the washout_filter 42.5 s, the others 2-11 s, against 1.6-4.3 s once cached
    (the README, *The live graph*). A warm start logs nothing.
    """
    log = node.get_logger()
    timer = threading.Timer(after_s, log.info, (
        'loading the compiled maths; the first start on this machine compiles it (up to a '
        'minute), later starts load it from the cache',))
    timer.daemon = True
    t0 = time.monotonic()
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        took = time.monotonic() - t0
        if took > after_s:
            log.info(f'compiled maths ready after {took:.1f} s')


def serve_parameters(node):
    """Start ``node``'s parameter services: the last line of a node's ``__init__``, whose
    ``Node.__init__`` was given ``start_parameter_services=False``.

    rclpy starts them in ``Node.__init__``, before the node has loaded its compiled kernels
    (seconds on a loaded machine, more on a first run that compiles them) and long before
    anything spins it, so a client (``ros2 param get``, the optimizer's push, a launch file
    waiting for the graph) saw a service that did not answer. Started last, a visible
    parameter service means a node that is ready.
    """
    node._parameter_service = ParameterService(node)


def answered(send, spin_once, timeout_s, resend_s=2.0):
    """The future of a service request once answered, or None after ``timeout_s``.

    ``send()`` sends the request and returns its future (``lambda: client.get_parameters(
    names)``); ``spin_once(timeout_sec)`` spins whatever executor serves the client. A request
    unanswered after ``resend_s`` is sent again: a server that answers before the client's
    reply reader has matched it drops the answer (rmw_fastrtps waits 100 ms for the match,
    then logs "failed to send response (timeout): client will not receive response";
    ros2/rmw_fastrtps#467), and ``wait_for_service`` does not wait for that match. A node that
    has just started answers at once, so the first request after ``wait_for_service`` is the
    one that loses its answer (measured: CI's optimizer push test, twice). Use it for requests
    whose repetition is harmless: reads, and sets of the same values. The first of the requests
    sent to be answered is returned (an answer late rather than lost counts).
    """
    deadline = time.monotonic() + timeout_s
    sent = []
    while True:
        sent.append(send())
        resend = min(deadline, time.monotonic() + resend_s)
        while time.monotonic() < resend:
            for future in sent:
                if future.done():
                    return future
            spin_once(0.02)
        for future in sent:
            if future.done():
                return future
        if time.monotonic() >= deadline:
            return None


def make_executor(context=None):
    """The executor the nodes spin in: ``WASHOUT_ROS_EXECUTOR`` = ``events`` (default) or
    ``single``.

    rclpy's ``EventsExecutor`` (``rclpy.experimental``, in Jazzy) dispatches in C++; the
    ``SingleThreadedExecutor`` rebuilds its wait set in Python for every callback, which costs
    more than the whole cueing step (see ``bench/live_graph.py``). ``single`` is the fallback
    for an rclpy without it, or to rule the executor out when chasing a problem. The
    EventsExecutor aborted the process on Ctrl-C only because rclpy's signal handler raised
    ``KeyboardInterrupt`` inside its C++ dispatch; :class:`ShutdownSignals` never raises, and
    ``test/test_shutdown.py`` stops every executable by SIGINT (once, and twice 50 ms apart)
    and SIGTERM with this executor.
    """
    kwargs = {} if context is None else {'context': context}
    if os.environ.get('WASHOUT_ROS_EXECUTOR', 'events') == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor(**kwargs)
    return SingleThreadedExecutor(**kwargs)


def release_executor(executor):
    """Shut ``executor`` down (None: nothing), before the nodes it spins are destroyed.

    The EventsExecutor registers a callback with the middleware on every entity of its nodes
    and unregisters them when it shuts down, which its destructor does if nobody did. Left to
    the destructor, that ran when the entry point returned, after the nodes had been destroyed
    and the context shut down, and now and then it never returned: ``inverse_kinematics`` hung
    there after SIGTERM in a CI run (the stack, from SIGUSR1, ended in rclpy's
    ``EventHandler.__exit__`` called by that teardown), and ``vehicle_model`` after a double
    SIGINT in another. Shut down first, the executor lets go of live entities.
    """
    if executor is not None:
        executor.shutdown()


#: How long stopping the middleware may take before the process ends without it
#: (:func:`release_middleware`): less than the 5 s ``sigterm_timeout`` after which ``launch``
#: escalates to SIGTERM and SIGKILL. It normally takes milliseconds.
TEARDOWN_TIMEOUT_S = 3.0


def release_middleware(executor, nodes, code, prog):
    """Shut ``executor`` down, destroy ``nodes``, shut rclpy down; bounded in time.

    Call it when the nodes' own work is done (last commands sent, bags closed, summaries
    printed): what is left is the middleware's. If that has not returned after
    :data:`TEARDOWN_TIMEOUT_S`, the process prints one line to stderr and ends with ``code``
    (:func:`~washout_ros.nodes.watchdog.exit_later`): Fast DDS 2.14 now and then deadlocks
    destroying its participant while other participants leave (README, *Shutdown tests*),
    holding the GIL, and nothing else could end the process. The node has already left the
    ROS graph by then (``rmw_destroy_node`` publishes that before the participant goes); the
    other participants drop the participant itself when its lease runs out.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    disarm = exit_later(
        TEARDOWN_TIMEOUT_S, code,
        f'{prog}: the middleware did not finish stopping within {TEARDOWN_TIMEOUT_S:g} s (a '
        'known Fast DDS 2.14 deadlock; README, Shutdown tests); exiting without it, code '
        f'{code}')
    try:
        release_executor(executor)
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    finally:
        disarm()


def spin_until_shutdown(executor, condition=None, stop=None, context=None):
    """Spin until ``stop`` is set (:class:`ShutdownSignals`), the context shuts down, or
    ``condition()`` holds.

    ``spin_once`` in a loop rather than ``spin()``: the EventsExecutor's ``spin()`` of this
    rclpy neither dispatches timers nor returns when the context shuts down. With
    ``WASHOUT_ROS_SLOW_CALLBACK_MS`` set, every ``spin_once`` that used more CPU than that is
    printed to stderr (to find a callback that stalls the stream). A callback that was
    already due when someone else shut the context down may fail on its invalidated
    publisher; that is the shutdown, not an error.
    """
    ok = rclpy.ok if context is None else context.ok
    slow_ms = float(os.environ.get('WASHOUT_ROS_SLOW_CALLBACK_MS') or 0.0)
    if slow_ms:
        import time
        spin_once = executor.spin_once

        def spin_and_time(timeout_sec):
            # CPU time of this thread, not wall time: a callback that computes for long, as
            # opposed to one that waits for a core or for a message
            t0 = time.thread_time()
            spin_once(timeout_sec=timeout_sec)
            ms = (time.thread_time() - t0) * 1e3
            if ms >= slow_ms:
                print(f'slow callback: {ms:.1f} ms of CPU at {time.monotonic():.3f}',
                      file=sys.stderr, flush=True)
    else:
        spin_and_time = executor.spin_once
    while ok() and not stop and not (condition is not None and condition()):
        try:
            spin_and_time(timeout_sec=SPIN_TIMEOUT_S)
        except RCLError:
            if ok() and not stop:
                raise
            break


def watch_garbage_collection(threshold_ms=None):
    """With ``WASHOUT_ROS_GC_LOG_MS`` set (or ``threshold_ms``), print every garbage
    collection longer than that many ms to stderr: to tell a collection from other stalls
    when chasing a latency peak (``bench/soak.py``). Off by default."""
    if threshold_ms is None:
        text = os.environ.get('WASHOUT_ROS_GC_LOG_MS')
        if not text:
            return
        threshold_ms = float(text)
    import time
    started = {}

    def callback(phase, info):
        if phase == 'start':
            started['t'] = time.perf_counter()
        elif 't' in started:
            ms = (time.perf_counter() - started.pop('t')) * 1e3
            if ms >= threshold_ms:
                print(f'gc: generation {info["generation"]} took {ms:.1f} ms '
                      f'({info["collected"]} collected) at {time.monotonic():.3f}',
                      file=sys.stderr, flush=True)

    gc.callbacks.append(callback)


def run(factory, args=None, specs=None, default_params=True, until=None, finish=None):
    """Start the node(s) of ``factory``, spin until Ctrl-C, SIGTERM or ``until(nodes)``, clean
    up; returns the exit code.

    - ``-h``/``--help``: the docstring of the factory's module and the parameters of ``specs``
      (:func:`parameter_help`); exit 0.
    - ``default_params``: the bundled ``config/washout.yaml`` is the first parameter file
      (:func:`with_default_params`).
    - A parameter file that cannot be used, ROS arguments rcl refuses, or a configuration
      error at start-up (a :class:`WashoutError`: a geometry that cannot work, a parameter out
      of its declared range or of the wrong type) are printed in one line without a traceback;
      exit :data:`EXIT_CONFIG`.
    - Parameters given but not declared are warned about (:func:`report_undeclared`).
    - SIGINT (any number of times) and SIGTERM stop it cleanly (:class:`ShutdownSignals`);
      exit 0.
    - ``finish(nodes)``, when given, runs after the spin and before the middleware stops
      (:func:`release_middleware`): the nodes' last work. A non-zero int it returns is the
      exit code, unless an error set one.
    """
    argv = list(sys.argv if args is None else args)
    prog = os.path.basename(argv[0]) if argv else 'node'
    if print_help_if_asked(argv, sys.modules[factory.__module__].__doc__, specs):
        return 0
    stop = ShutdownSignals().install()
    if stop:                       # Ctrl-C while the imports ran: nothing to stop yet
        stop.ignore_from_now_on()
        return 0
    if default_params:
        argv = with_default_params(argv)
    if not init_or_exit(argv, prog):
        stop.ignore_from_now_on()
        return EXIT_CONFIG
    nodes = []
    code = 0
    ex = None
    try:
        built = factory()
        nodes = list(built) if isinstance(built, (list, tuple)) else [built]
        report_undeclared(nodes, argv)
        prime_logging()
        # what the constructors allocated stays; later collections need not scan it
        gc.collect()
        gc.freeze()
        watch_garbage_collection()
        ex = make_executor()
        for n in nodes:
            ex.add_node(n)
        spin_until_shutdown(ex, None if until is None else (lambda: until(nodes)), stop)
    except (WashoutError, ParameterException) as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        code = EXIT_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            if finish is not None and nodes:
                override = finish(nodes)
                if code == 0 and override:
                    code = override
        finally:
            release_middleware(ex, nodes, code, prog)
            stop.ignore_from_now_on()
    return code
