"""``washout_filter``: ``vehicle/imu`` -> ``platform/pose`` and ``platform/twist``.

Per message: the stamp, specific force and angular velocity go through
:class:`washout_ros.core.washout.WashoutFilter` (transfer to ``washout_position``, eq. 5, then
the classical washout, eqs. 1-4), the same object the offline tools run, so the commanded pose
equals the offline result sample for sample. Every interval comes from ``header.stamp``.

A message with NaN/Inf or a stamp not after the previous one is dropped (counted on
``diagnostics``, warned about at most once a second); the node never dies from a message.

Gaps: a stamp more than ``max_gap_s`` after the last sample (a publisher that went away and
came back, dropped messages, a clock jump) or more than ``max_gap_s`` before it (a time base
that went back: a bag restarted) resets the filters, and the sample starts them afresh: the
high-pass states at the steady state of that sample, the tilt at zero, ramping in at the tilt
rate limit (:meth:`WashoutFilter.reset`). The commanded pose thus resumes from neutral without
a jump, instead of integrating over minutes in one step or ignoring a new time base for ever.
A ramp of the washout position or a parameter crossfade in progress completes at once. A
sample whose output is not finite (an input so large that the filters overflow) is dropped
and resets the filters too. Both count on ``diagnostics`` (``resets_gap``,
``resets_not_finite``) and make it WARN. The platform side of a fault (the fade to neutral)
belongs to ``inverse_kinematics``, which owns the actuators.

Runtime changes, bumpless
-------------------------
``washout_position`` (and every filter parameter) can be set while running
(``ros2 param set``, the optimiser). The on-set callback only validates (ranges, then the
core's own constructors); an invalid set is rejected with the core's reason and changes
nothing.

A new washout position is not applied as a step. Its effect enters through the input of the
filters (eq. 5: the lever-arm terms ``dw x r + w x (w x r)`` are linear in ``r``) and, with a
platform centre apart from the washout point, through the rigid offset of the commanded point.
Both are continuous in ``r``, so the position is ramped from the value in force to the new one
over ``washout_position_ramp_s`` of stamp time along a smoothstep ``s(u) = 3u^2 - 2u^3``
(``u`` the fraction of the ramp), whose slope is zero at both ends. The filters thus see an
input that changes smoothly, and the commanded pose, velocity and acceleration (the
high-passed specific force, which a step in ``r`` would step, since the translational
channel's acceleration output has direct feedthrough) change only as the filters make of that
input: no step anywhere. A set during a ramp starts a new ramp from where the position is.

New filter parameters cannot be ramped inside one filter (its state means something else under
other coefficients), and the core restarts a filter from the current input. So a second filter
with the new parameters starts from the current sample, both run side by side, and the output
crossfades from the old to the new over the same ``washout_position_ramp_s`` with the same
smoothstep: pose ``(1 - s) q_old + s q_new`` and its exact derivative
``(1 - s) dq_old + s dq_new + ds/dt (q_new - q_old)`` as the pose rate. The new filter starts
without tilt, so the fade is stretched where needed to keep its own contribution to the
angular rate under the tilt-coordination rate limit (a sustained tilt handed over faster would
be felt as a rotation). ``0`` switches both to an immediate change.

Cueing method
-------------
``method: classical`` runs the classical washout; ``method: mpc`` the model predictive cueing
(:mod:`washout_ros.core.mpc`), with its solve budget (``mpc.budget_s``): a solve that fails or
overruns it falls back for that control period (counted on ``diagnostics`` as
``mpc_fallbacks_*``, level WARN), never with a jump. A change of ``method`` or of any ``mpc.*``
parameter crossfades like any other parameter change. The MPC needs the platform geometry
(``platform.*``, the same values as ``inverse_kinematics``; ``diagnostics`` says when they
disagree).

Topics: ``vehicle/imu`` (sub), ``platform/pose``, ``platform/twist``, ``diagnostics`` (pub).
QoS: :mod:`washout_ros.nodes.common`.
"""

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Imu

from washout_ros import conversions as cv
from washout_ros.core import config as cfg
from washout_ros.core.chain import make_cueing, SimulatorConfig
from washout_ros.core.errors import WashoutError
from washout_ros.core.mpc import MpcCueing
from washout_ros.core.safety import DEFAULT_MAX_GAP_S
from washout_ros.nodes.common import (
    ConfigConsensus,
    connections_status,
    cueing_specs,
    declare,
    DropCounter,
    loading_kernels,
    LOW_RATE_QOS,
    nice_spec,
    node_factory,
    platform_specs,
    realtime_spec,
    run,
    SENSOR_QOS,
    serve_parameters,
    Spec,
    STREAM_QOS,
    Throttle,
    validator,
    values,
    washout_specs,
)

__all__ = ['WashoutFilterNode', 'PositionRamp', 'Crossfade', 'smoothstep', 'main', 'specs']


def specs():
    """The node's parameters."""
    return washout_specs() + cueing_specs() + platform_specs() + [
        Spec('washout_position', [0.0, 0.0, 0.0], 'washout position r_w (eq. 5): vehicle body '
             'frame, m from the CG; settable at runtime (ramped, see washout_position_ramp_s)',
             -50.0, 50.0, length=3),
        Spec('washout_position_ramp_s', 1.0, 'time over which a new washout position (and new '
             'filter parameters) take over, s of stamp time (0: at once)', 0.0, 60.0),
        Spec('cabin.platform_centre_m', [0.0, 0.0, 0.0], 'the vehicle point (m from the CG) '
             'that the upper platform centre stands for', -50.0, 50.0, read_only=True,
             length=3),
        Spec('frame_id', 'platform_neutral', 'frame of platform/pose and platform/twist: the '
             'upper platform frame at its neutral pose', read_only=True),
        Spec('diagnostics_period_s', 1.0, 'period of the diagnostics message, s', 0.05, 60.0,
             read_only=True),
        Spec('max_gap_s', DEFAULT_MAX_GAP_S, 'a stamp jump larger than this (forward or back) '
             'resets the filters, s', 0.001, 3600.0, read_only=True),
        nice_spec(0),
        realtime_spec(),
    ]


#: Parameters other nodes hold copies of (:class:`~washout_ros.nodes.common.ConfigConsensus`).
_SHARED = ('cabin.platform_centre_m', 'gravity_m_s2', 'transfer.angular_acceleration_cutoff_hz') \
    + tuple(s.name for s in platform_specs())


def smoothstep(u):
    """``3u^2 - 2u^3`` on [0, 1] and its derivative ``6u(1 - u)``."""
    u = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
    return u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u)


class PositionRamp:
    """A ramp from ``start`` to ``end`` over ``duration_ns`` of stamp time (see module doc).

    It starts at the first stamp it is asked about, so its first value is ``start``: the
    change begins with the first sample after the set, never before or with a jump.
    """

    def __init__(self, start, end, duration_ns):
        self.start = [float(v) for v in start]
        self.end = [float(v) for v in end]
        self.duration_ns = int(duration_ns)
        self.t0_ns = None

    def value(self, stamp_ns):
        """``(position (3,), done)`` at ``stamp_ns``."""
        if self.t0_ns is None:
            self.t0_ns = stamp_ns
        u = (stamp_ns - self.t0_ns) / self.duration_ns if self.duration_ns > 0 else 1.0
        s, _ = smoothstep(u)
        return [a + s * (b - a) for a, b in zip(self.start, self.end)], u >= 1.0


def _source_step(source, stamp_ns, f, w):
    if isinstance(source, Crossfade):
        return source.step(stamp_ns, f, w)
    row = source.step(stamp_ns, f, w)
    return row[0:6], row[6:12]


class Crossfade:
    """Output moving from ``old`` to ``new`` over at least ``duration_ns`` of stamp time.

    ``old`` is a cueing method (:func:`~washout_ros.core.chain.make_cueing`) or another
    :class:`Crossfade` (a set during a fade fades from wherever the output is), ``new`` a
    cueing method. Both run on every sample. The
    duration is stretched, at the first sample, so that the blend alone turns the platform no
    faster than ``max_angle_rate_rad_s`` (the tilt-coordination rate limit: the new filter
    starts with no tilt, and fading a tilt out faster than the limit would be felt as a
    rotation).
    """

    def __init__(self, old, new, duration_ns, max_angle_rate_rad_s=None):
        self.old = old
        self.new = new
        self.duration_ns = int(duration_ns)
        self.max_angle_rate_rad_s = max_angle_rate_rad_s
        self.t0_ns = None
        self.done = False

    def filters(self):
        """Every filter that runs (to set the washout position on all of them)."""
        yield self.new
        if isinstance(self.old, Crossfade):
            yield from self.old.filters()
        else:
            yield self.old

    def step(self, stamp_ns, f, w):
        """``(pose (6,), pose rate (6,))`` of the blend at this sample."""
        qo, ro = _source_step(self.old, stamp_ns, f, w)
        qn, rn = _source_step(self.new, stamp_ns, f, w)
        if self.t0_ns is None:
            self.t0_ns = stamp_ns
            if self.max_angle_rate_rad_s:
                # smoothstep's steepest slope is 1.5 / duration
                gap = float(np.max(np.abs(qn[3:6] - qo[3:6])))
                self.duration_ns = max(self.duration_ns,
                                       int(1.5 * gap / self.max_angle_rate_rad_s * 1e9))
        if isinstance(self.old, Crossfade) and self.old.done:
            self.old = self.old.new
        u = (stamp_ns - self.t0_ns) / self.duration_ns
        s, ds_du = smoothstep(u)
        ds_dt = ds_du / (self.duration_ns * 1e-9)
        self.done = u >= 1.0
        return qo + s * (qn - qo), ro + s * (rn - ro) + ds_dt * (qn - qo)


class WashoutFilterNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('washout_filter', start_parameter_services=False, **kwargs)
        self._specs = specs()
        p = declare(self, self._specs)
        self._centre = cfg.platform_centre(p)
        config, r = self._build(p)
        # _filter has the parameters in force; _source is what runs (it or a crossfade)
        self._filter = self._make(config, r)
        self._source = self._filter
        # load the compiled kernels now (first and later samples), not on the stream
        with loading_kernels(self):
            scratch = self._make(config, r)
            for stamp_ns in (0, 1_000_000):
                scratch.step(stamp_ns, (0.0, 0.0, config.washout.gravity_m_s2),
                             (0.0, 0.0, 0.0))
        self._fallbacks_reported = 0
        self._ramp_ns = int(round(p['washout_position_ramp_s'] * 1e9))
        self._ramp = None
        self._last_stamp_ns = None
        self._max_gap_ns = int(round(p['max_gap_s'] * 1e9))
        self.resets = {}
        self.samples = 0
        self._drops = DropCounter(self)
        self._log = Throttle(self.get_logger(), 1.0)
        self._drops_reported = 0
        self._resets_reported = 0

        self._pose_writer = cv.PoseWriter(p['frame_id'])
        self._twist_writer = cv.TwistWriter(p['frame_id'])
        self._pose_pub = self.create_publisher(PoseStamped, 'platform/pose', STREAM_QOS)
        self._twist_pub = self.create_publisher(TwistStamped, 'platform/twist', STREAM_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', LOW_RATE_QOS)
        self._sub = self.create_subscription(Imu, 'vehicle/imu', self._on_imu, SENSOR_QOS,
                                             raw=True)
        self._consensus = ConfigConsensus(self, {k: p[k] for k in _SHARED if k in p})
        self._diag_timer = self.create_timer(p['diagnostics_period_s'],
                                             self._publish_diagnostics)
        self.add_on_set_parameters_callback(validator(self, self._specs, self._build))
        self.add_post_set_parameters_callback(self._apply)
        serve_parameters(self)

    @property
    def washout_position(self):
        """The washout position in force at the last sample, (3,) m (mid-ramp during a ramp)."""
        return self._filter.washout_position

    # -- parameters --------------------------------------------------------------------------

    @staticmethod
    def _build(candidate):
        """The core objects of a parameter set (a SimulatorConfig without occupants, and the
        washout position); raises ConfigError when it is invalid."""
        config = SimulatorConfig(washout=cfg.washout_parameters(candidate),
                                 platform=cfg.platform_geometry(candidate),
                                 platform_centre_m=cfg.platform_centre(candidate),
                                 method=cfg.cueing_method(candidate),
                                 mpc=cfg.mpc_parameters(candidate))
        return config, cfg.washout_position(candidate)

    @staticmethod
    def _make(config, r):
        return make_cueing(config, r, realtime=True)

    def _apply(self, parameters):
        names = {q.name for q in parameters}
        config, r = self._build(values(self, self._specs))
        self._ramp_ns = int(round(self.get_parameter('washout_position_ramp_s').value * 1e9))
        immediate = self._ramp_ns <= 0 or not self._filter.primed
        if names & (set(cfg.WASHOUT_PARAMETER_NAMES) | set(cfg.MPC_PARAMETER_NAMES) |
                    {'method'}):
            fresh = self._make(config, self._filter.washout_position)
            self._source = fresh if immediate else Crossfade(
                self._source, fresh, self._ramp_ns,
                float(np.min(config.washout.tilt_max_rate_rad_s)))
            self._filter = fresh
        if 'washout_position' in names:
            if immediate:
                self._ramp = None
                self._set_position(r)
            else:
                self._ramp = PositionRamp(self._filter.washout_position, r, self._ramp_ns)

    def _set_position(self, r):
        filters = self._source.filters() if isinstance(self._source, Crossfade) else \
            (self._source,)
        for filt in filters:
            filt.washout_position = r

    # -- the 1 kHz path ----------------------------------------------------------------------

    def _on_imu(self, data):
        stamp_ns, f, w = cv.imu_from_bytes(data)
        if not cv.finite(*f, *w):
            self._drops.drop('not_finite', 'NaN or Inf in vehicle/imu')
            return
        last = self._last_stamp_ns
        if last is not None:
            gap_ns = stamp_ns - last
            if gap_ns > self._max_gap_ns or gap_ns < -self._max_gap_ns:
                self._reset('gap', f'stamp jumped {gap_ns * 1e-9:.6g} s')
            elif gap_ns <= 0:
                self._drops.drop('stamp_not_increasing', f'{stamp_ns} ns is not after {last} ns')
                return
        if self._ramp is not None:
            r, done = self._ramp.value(stamp_ns)
            self._set_position(r)
            if done:
                self._ramp = None
        try:
            pose, rate = _source_step(self._source, stamp_ns, f, w)
        except WashoutError as exc:
            self._drops.drop('rejected_by_core', str(exc))
            return
        if not cv.finite(*pose, *rate):
            self._drops.drop('output_not_finite', 'the filters overflowed')
            self._reset('not_finite', 'output not finite')
            return
        if isinstance(self._source, Crossfade) and self._source.done:
            self._source = self._filter
        self._last_stamp_ns = stamp_ns
        self.samples += 1
        self._pose_pub.publish(self._pose_writer.pack(stamp_ns, pose))
        self._twist_pub.publish(self._twist_writer.pack(stamp_ns, pose, rate))

    def _reset(self, reason, detail):
        """Restart the filters from the next sample (module doc, *Gaps*)."""
        self.resets[reason] = self.resets.get(reason, 0) + 1
        self._log.warning('reset', f'filters reset: {detail}')
        if self._ramp is not None:
            self._set_position(self._ramp.end)
            self._ramp = None
        self._source = self._filter
        self._filter.reset()
        self._last_stamp_ns = None

    # -- diagnostics -------------------------------------------------------------------------

    def _publish_diagnostics(self):
        dropped = self._drops.total
        resets = sum(self.resets.values())
        fallbacks = {}
        for filt in (self._source.filters() if isinstance(self._source, Crossfade) else
                     (self._source,)):
            if isinstance(filt, MpcCueing):
                for k, v in filt.fallbacks.items():
                    fallbacks[k] = fallbacks.get(k, 0) + v
        fallen = sum(fallbacks.values())
        # a new MPC (a parameter change) counts afresh
        new_fallbacks = fallen - self._fallbacks_reported if fallen >= \
            self._fallbacks_reported else fallen
        level = 'warn' if dropped > self._drops_reported or resets > self._resets_reported \
            or new_fallbacks else 'ok'
        parts = []
        if new_fallbacks:
            parts.append(f'{new_fallbacks} MPC solves fell back (failed or over budget) since '
                         'the last report')
        self._fallbacks_reported = fallen
        if dropped > self._drops_reported:
            parts.append(f'{dropped - self._drops_reported} messages dropped since the last '
                         'report')
        if resets > self._resets_reported:
            parts.append(f'filters reset {resets - self._resets_reported} times (stamp gap or '
                         'overflow)')
        message = '; '.join(parts) or 'ok'
        self._drops_reported = dropped
        self._resets_reported = resets
        values_ = {'samples': self.samples, 'dropped': dropped, **self._drops.as_values(),
                   'washout_position_m': self._filter.washout_position.round(6).tolist(),
                   'washout_position_ramping': self._ramp is not None,
                   'parameters_crossfading': isinstance(self._source, Crossfade),
                   'method': self.get_parameter('method').value,
                   **{f'mpc_fallbacks_{k}': v for k, v in sorted(fallbacks.items())},
                   **{f'resets_{k}': v for k, v in sorted(self.resets.items())}}
        stamp = self.get_clock().now().nanoseconds
        self._consensus.update({k: v for k, v in values(self, self._specs).items()
                                if k in _SHARED})
        self._diag_pub.publish(cv.diagnostic_array(
            stamp, [(f'{self.get_name()}: washout', level, message, 'washout_filter',
                     values_), self._consensus.status(), connections_status(self)]))


def main(args=None):
    return run(node_factory(WashoutFilterNode), args, specs())


if __name__ == '__main__':
    raise SystemExit(main())
