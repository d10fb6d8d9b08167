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

``qos_profile_sensor_data`` keeps 5 samples: 5 ms at 1 kHz, less than a scheduling hiccup of a
Python process on a loaded two-core machine. Measured with ``bench/live_graph.py`` at 1 kHz:
depth 5 lost 4 and 11 of 10,001 samples in two 10 s runs, depth 50 none of 20,001. The
subscriptions therefore use the sensor-data profile with a deeper history (:data:`SENSOR_QOS`);
everything else about it (best effort, volatile) is ``qos_profile_sensor_data``. A
best-effort reader drops what arrives when its history is full, never blocks the publisher,
and never replays stale samples.
"""

import array
from dataclasses import dataclass
import gc
import math
import os
import sys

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
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    qos_profile_sensor_data,
    QoSProfile,
    ReliabilityPolicy,
)

from washout_ros.core.config import PLATFORM_PARAMETER_NAMES, WASHOUT_PARAMETER_NAMES
from washout_ros.core.errors import ConfigError, WashoutError
from washout_ros.core.platform import PlatformGeometry
from washout_ros.core.washout import WashoutParameters

__all__ = [
    'Spec', 'declare', 'values', 'check_specs', 'validator', 'DropCounter', 'run',
    'make_executor', 'spin_until_shutdown',
    'SENSOR_QOS', 'STREAM_QOS', 'LOW_RATE_QOS', 'MARKER_QOS', 'COMMAND_QOS',
    'washout_specs', 'platform_specs', 'OPTIONAL_DOUBLE_ARRAY',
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


class DropCounter:
    """Counts dropped messages per reason and warns, throttled to one line per second."""

    def __init__(self, node):
        self._logger = node.get_logger()
        self.counts = {}

    def drop(self, reason, detail=''):
        self.counts[reason] = self.counts.get(reason, 0) + 1
        self._logger.warning(f'dropped a message: {reason}{": " + detail if detail else ""} '
                             f'({self.counts[reason]} so far)', throttle_duration_sec=1.0)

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
    if isinstance(value, str):
        return value
    return float(value)


def washout_specs():
    """Specs of the classical washout's parameters (names of ``WASHOUT_PARAMETER_NAMES``)."""
    defaults = WashoutParameters()
    out = []
    for name, field in WASHOUT_PARAMETER_NAMES.items():
        description, low, high = _WASHOUT_DOC[name]
        default = _plain(getattr(defaults, field))
        length = len(default) if isinstance(default, list) else None
        out.append(Spec(name, default, description, low, high, length=length))
    return out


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
# main
# ------------------------------------------------------------------------------------------

def make_executor(context=None):
    """The executor the nodes spin in: ``WASHOUT_ROS_EXECUTOR`` = ``events`` (default) or
    ``single``.

    rclpy's ``EventsExecutor`` (``rclpy.experimental``, in Jazzy) dispatches in C++; the
    ``SingleThreadedExecutor`` rebuilds its wait set in Python for every callback, which costs
    more than the whole cueing step (see ``bench/live_graph.py``). ``single`` is the fallback
    for an rclpy without it, or to rule the executor out when chasing a problem.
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


def spin_until_shutdown(executor, condition=None):
    """Spin until the context shuts down (Ctrl-C, SIGTERM) or ``condition()`` holds.

    ``spin_once`` in a loop rather than ``spin()``: the EventsExecutor's ``spin()`` of this
    rclpy neither dispatches timers nor returns on SIGTERM. A callback that was already due when
    the signal came may fail on its invalidated publisher; that is the shutdown, not an error.
    """
    while rclpy.ok() and not (condition is not None and condition()):
        try:
            executor.spin_once(timeout_sec=0.1)
        except RCLError:
            if rclpy.ok():
                raise
            break


def print_help_if_asked(args, doc):
    """True (after printing ``doc``) if the non-ROS arguments ask for ``-h``/``--help``.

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
    return True


def run(factory, args=None):
    """``rclpy.init``, build the node(s), spin until Ctrl-C or shutdown, clean up.

    ``factory()`` returns a node or a list of nodes. A configuration error at start-up (a
    :class:`WashoutError`, e.g. a geometry that cannot work, or a parameter out of its declared
    range or of the wrong type) is printed without a traceback and gives exit code 2. ``-h`` or
    ``--help`` prints the docstring of the factory's module and exits 0.
    """
    if print_help_if_asked(args, sys.modules[factory.__module__].__doc__):
        return 0
    rclpy.init(args=args)
    nodes = []
    try:
        built = factory()
        nodes = list(built) if isinstance(built, (list, tuple)) else [built]
        # what the constructors allocated stays; later collections need not scan it
        gc.collect()
        gc.freeze()
        ex = make_executor()
        for n in nodes:
            ex.add_node(n)
        spin_until_shutdown(ex)
    except (WashoutError, ParameterException) as exc:
        print(f'{sys.argv[0]}: {exc}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return 0
