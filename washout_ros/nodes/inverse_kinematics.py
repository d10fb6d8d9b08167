"""``inverse_kinematics``: ``platform/pose`` -> ``platform/joint_states``, always within limits.

Per message the commanded pose goes through :class:`washout_ros.core.platform.PoseLimiter`
(length limits of eq. 7 and the actuator rate limit, the policy documented there), with the
interval from the stamps; the lengths and rates it returns are published as ``leg_1`` ...
``leg_6``. The limiter guarantees every published length lies in ``[min_length_m,
max_length_m]`` and every rate within ``max_rate_m_s``. The first sample has no previous stamp:
its interval is the nominal ``1 / rate_hz`` (the limiter starts at rest at neutral).

A pose with NaN/Inf or an unusable quaternion, or a stamp not after the previous one, is dropped
(counted, warned about at most once a second); nothing is published for it.

``diagnostics`` (every ``diagnostics_period_s``): samples, samples whose pose the limits cut
(translation scaled, rotation scaled, rate-limited) since the last report, the smallest scales,
each actuator's closest approach to a limit, dropped messages; level WARN when anything was cut
or dropped in the period.

Faults: fade to neutral
-----------------------
A :class:`washout_ros.core.safety.FaultMonitor` watches the input. A fault is (1) no valid pose
for ``input_timeout_s`` of node-clock time (checked by a timer on the node clock, so it works
under ``use_sim_time`` too; never before the first valid pose), (2) a stamp more than
``max_gap_s`` after or before the last valid one (the sample is not used: it starts a new time
base), or (3) ``max_invalid_samples`` invalid poses in a row (NaN/Inf, unusable quaternion,
repeated or backward stamp). A single invalid pose is only dropped.

On a fault the node stops following ``platform/pose`` and moves every actuator from the length
it has to its neutral length along a raised cosine,
``l_i(t) = l_i,n + (l_i,0 - l_i,n) (1 + cos(pi t / T)) / 2`` with ``T = fault_fade_s`` (default
2 s): each actuator moves monotonically, with zero velocity at both ends and a peak rate of
``pi |l_i,0 - l_i,n| / (2 T)`` (at most 0.18 m/s for the default half-stroke of 0.225 m over
2 s, against a 0.5 m/s limit). The pose of those lengths comes from forward kinematics
(warm-started from the previous pose; should it fail, the pose itself is faded along the same
cosine), and every sample still goes through the limiter, so lengths and rates stay within
limits whatever ``T`` is. The fade is published by a timer on the node clock every
``1 / fault_rate_hz`` and, once at neutral, the node keeps publishing neutral at that rate
until input returns. Fade samples are stamped
``t_last + (clock - clock_at_fault)``: the output stamps continue from the last published one at
node-clock speed, strictly increasing. The fault shows on ``diagnostics`` at once and in every
report while it lasts: level ERROR with the reason (``fault (timeout|gap|invalid): fading to
neutral over T s`` / ``...: holding neutral``).

Resumption: once the fade has reached neutral, the first valid pose whose stamp follows the
previous valid one within ``max_gap_s`` resumes; the command is weighted in along the same
raised cosine over ``fault_fade_s`` of stamp time (``w(t) q_cmd``, level WARN meanwhile), so the
platform leaves neutral smoothly even when the command is far from it. Output stamps are the
input stamps; only when the input's time base now lies before the last published stamp (a
bag restarted) is a constant offset added so that ``platform/joint_states`` stays strictly
increasing (``stamp_offset_s`` on ``diagnostics``; 0 otherwise).

Anti-windup: the limits act here, after the washout filters, and nothing flows back, so the
filters' states never see the cut and cannot wind up; the limiter itself keeps only the
previous limited pose (for the rate limit), so once the command is back inside the workspace
the output reaches it at the rate limit and then equals it bit for bit. ``test_safety.py``
checks both.

``platform/markers`` (every ``1 / markers_rate_hz``, 0 switches it off): the base, the moving
platform and the six actuators in ``base_frame_id``, actuators coloured by how close they are
to a limit (:mod:`washout_ros.nodes.markers`).

Length commands for ros2_control (``publish_commands``, off by default): every published
sample's lengths also go out as ``std_msgs/Float64MultiArray`` on ``command_topic``, ``data[i]``
the length of ``command_joints[i]`` (a permutation of ``leg_1`` ... ``leg_6``), empty layout:
the input of ``forward_command_controller`` (``~/commands``). Off by default because a forward
command controller moves hardware on whatever arrives: starting the graph for a demo or a
replay must not drive a platform that happens to listen.

QoS: :mod:`washout_ros.nodes.common`.
"""

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from washout_ros import conversions as cv
from washout_ros.core import config as cfg
from washout_ros.core.errors import ConfigError, WashoutError
from washout_ros.core.platform import forward_kinematics, LEG_NAMES, PoseLimiter
from washout_ros.core.safety import (
    DEFAULT_MAX_GAP_S,
    DROP,
    FAULT,
    FaultMonitor,
    NeutralFade,
    raised_cosine,
)
from washout_ros.nodes import markers
from washout_ros.nodes.common import (
    COMMAND_OUT_QOS,
    ConfigConsensus,
    connections_status,
    declare,
    DropCounter,
    loading_kernels,
    LOW_RATE_QOS,
    MARKER_QOS,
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
)

__all__ = ['InverseKinematicsNode', 'main', 'specs', 'FOLLOW', 'FADE', 'RESUME']


def specs():
    """The node's parameters."""
    return platform_specs() + [
        Spec('rate_hz', 100.0, "nominal rate of platform/pose, Hz: only the first sample's "
             'interval comes from it (later ones from the stamps)', 1.0, 10000.0,
             read_only=True),
        Spec('markers_rate_hz', 20.0, 'rate of platform/markers, Hz (0: off)', 0.0, 100.0,
             read_only=True),
        Spec('base_frame_id', 'platform_base', 'frame of platform/markers: the base, origin at '
             'the centre of the base joints, z up', read_only=True),
        Spec('diagnostics_period_s', 1.0, 'period of the diagnostics message, s', 0.05, 60.0,
             read_only=True),
        Spec('input_timeout_s', 0.5, 'fault when no valid platform/pose came for this long, s '
             'of node clock', 0.01, 60.0, read_only=True),
        Spec('max_gap_s', DEFAULT_MAX_GAP_S, 'fault when a stamp jumps more than this forward '
             'or back, s',
             0.001, 3600.0, read_only=True),
        Spec('max_invalid_samples', 20, 'fault after this many invalid poses in a row', 1,
             100000, read_only=True),
        Spec('fault_fade_s', 2.0, 'duration of the raised-cosine fade to neutral on a fault and '
             'of the fade-in on resumption, s', 0.05, 60.0, read_only=True),
        Spec('fault_rate_hz', 100.0, 'rate of the fault timer: timeout checks, and the fade and '
             'neutral-hold samples, Hz', 1.0, 2000.0, read_only=True),
        Spec('publish_commands', False, 'also publish every length command as '
             'std_msgs/Float64MultiArray on command_topic (for ros2_control); off by default so '
             'that starting the graph never moves a real platform that happens to listen',
             read_only=True),
        Spec('command_topic', 'platform/length_commands', 'topic of the length commands, e.g. '
             '/platform_position_controller/commands (a forward_command_controller)',
             read_only=True),
        Spec('command_joints', list(LEG_NAMES), "order of the values in a length command: the "
             "controller's joints list, a permutation of leg_1 ... leg_6", read_only=True),
        nice_spec(0),
        realtime_spec(),
    ]


#: States of the node (``fault_state`` on diagnostics).
FOLLOW, FADE, RESUME = 'following', 'fault', 'resuming'


class InverseKinematicsNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('inverse_kinematics', start_parameter_services=False, **kwargs)
        self._specs = specs()
        p = declare(self, self._specs)
        self.geometry = cfg.platform_geometry(p)
        self._limiter = PoseLimiter(self.geometry)
        # load the compiled kernels now, not on the first sample of the stream
        with loading_kernels(self):
            PoseLimiter(self.geometry).step([0.0] * 6, 0.01)
            markers.platform_joints_in_base(self.geometry, [0.0] * 6)
            forward_kinematics(self.geometry, self.geometry.neutral_lengths_m)  # the fault fade
            # ... exactly as the fade calls it (array lengths, warm start), and the fade itself
            warm = NeutralFade(self.geometry.neutral_lengths_m, 10**9,
                               self.geometry.neutral_lengths_m)
            forward_kinematics(self.geometry, warm.value(5 * 10**8), np.zeros(6))
            warm.done(0)
        self._first_dt_s = 1.0 / p['rate_hz']
        self._last_stamp_ns = None
        self._latest = None           # (stamp_ns, pose, lengths) of the last sample
        self._marker_stamp_ns = None
        self._base_frame = p['base_frame_id']
        self.samples = 0
        self.limited_samples = 0
        self._drops = DropCounter(self)
        self._log = Throttle(self.get_logger(), 1.0)
        self._drops_reported = 0
        self._reset_period()
        self._monitor = FaultMonitor(int(round(p['input_timeout_s'] * 1e9)),
                                     int(round(p['max_gap_s'] * 1e9)),
                                     p['max_invalid_samples'])
        self._fade_ns = int(round(p['fault_fade_s'] * 1e9))
        self._period_ns = int(round(1e9 / p['rate_hz']))
        self.state = FOLLOW
        self.faults = {}
        self._fade = None
        self._fade_clock0_ns = 0
        self._fade_stamp0_ns = 0
        self._resume_t0_ns = 0
        self._offset_ns = 0
        self._last_out_ns = None

        joints = [str(j) for j in p['command_joints']]
        if sorted(joints) != sorted(LEG_NAMES):
            raise ConfigError(f'command_joints must name each of {", ".join(LEG_NAMES)} once, '
                              f'got {joints}')
        self._command_order = [LEG_NAMES.index(j) for j in joints]
        self._writer = cv.JointStateWriter(LEG_NAMES)
        self._pub = self.create_publisher(JointState, 'platform/joint_states', STREAM_QOS)
        self._command_pub = None
        if p['publish_commands']:
            self._command_writer = cv.Float64ArrayWriter(len(joints))
            self._command_pub = self.create_publisher(Float64MultiArray, p['command_topic'],
                                                      COMMAND_OUT_QOS)
        self._consensus = ConfigConsensus(self, {s.name: p[s.name] for s in platform_specs()
                                                 if s.name in p} | {'rate_hz': p['rate_hz']})
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', LOW_RATE_QOS)
        self._sub = self.create_subscription(PoseStamped, 'platform/pose', self._on_pose,
                                             SENSOR_QOS, raw=True)
        self._diag_timer = self.create_timer(p['diagnostics_period_s'],
                                             self._publish_diagnostics)
        self._fault_timer = self.create_timer(1.0 / p['fault_rate_hz'], self._on_fault_tick)
        if p['markers_rate_hz'] > 0.0:
            self._marker_pub = self.create_publisher(MarkerArray, 'platform/markers', MARKER_QOS)
            self._marker_timer = self.create_timer(1.0 / p['markers_rate_hz'],
                                                   self._publish_markers)
        # every parameter but the ones rclpy already guards as read-only is informational
        self.add_on_set_parameters_callback(validator(self, self._specs, lambda c: None))
        serve_parameters(self)

    def _reset_period(self):
        self._cut = [0, 0, 0]                      # translation, rotation, rate
        self._min_scale = [1.0, 1.0, 1.0]
        self._period_samples = 0

    # -- the 1 kHz path ----------------------------------------------------------------------

    def _on_pose(self, data):
        now_ns = self.get_clock().now().nanoseconds
        stamp_ns, pose = cv.pose_from_bytes(data)
        last = self._monitor.last_stamp_ns
        verdict = self._monitor.sample(stamp_ns, pose is not None, now_ns)
        if verdict == DROP or verdict == FAULT:
            if pose is None:
                self._drops.drop('not_finite', 'NaN/Inf position or unusable quaternion')
            elif verdict == DROP:
                self._drops.drop('stamp_not_increasing', f'{stamp_ns} ns is not after {last} ns')
            else:
                self._drops.drop('stamp_gap', f'{stamp_ns} ns after {last} ns')
            if verdict == FAULT:
                self._enter_fault(now_ns)
            return
        if self.state == FADE:
            if not self._fade.done(now_ns - self._fade_clock0_ns):
                self._drops.drop('fading_after_fault')
                return
            self._resume(stamp_ns)
        if self.state == RESUME:
            w = raised_cosine((stamp_ns - self._resume_t0_ns) / self._fade_ns)
            if w >= 1.0:
                self.state = FOLLOW
            else:
                pose = [w * v for v in pose]
        out_ns = stamp_ns + self._offset_ns
        last_out = self._last_out_ns
        dt_s = (out_ns - last_out) * 1e-9 if last_out is not None else self._first_dt_s
        self._publish(out_ns, self._limiter.step(pose, dt_s))

    def _publish(self, stamp_ns, out):
        self._last_out_ns = stamp_ns
        self.samples += 1
        self._pub.publish(self._writer.pack(stamp_ns, out.lengths_m, out.rates_m_s))
        if self._command_pub is not None:
            lengths = out.lengths_m.tolist()
            self._command_pub.publish(self._command_writer.pack(
                [lengths[i] for i in self._command_order]))
        self._latest = (stamp_ns, out.pose, out.lengths_m)
        self._period_samples += 1
        report = out.report.tolist()
        if report[0] < 1.0 or report[1] < 1.0 or report[2] < 1.0:
            self.limited_samples += 1
        for i in range(3):
            if report[i] < 1.0:
                self._cut[i] += 1
                if report[i] < self._min_scale[i]:
                    self._min_scale[i] = report[i]

    @property
    def limited_share(self):
        """Share of the published samples whose pose the limits cut (0 before any)."""
        return self.limited_samples / self.samples if self.samples else 0.0

    # -- faults ------------------------------------------------------------------------------

    def _enter_fault(self, now_ns):
        reason = self._monitor.reason
        self.faults[reason] = self.faults.get(reason, 0) + 1
        if self.state == FADE:
            return
        self.state = FADE
        self._fade = NeutralFade(self._limiter.lengths_m, self._fade_ns,
                                 self.geometry.neutral_lengths_m)
        self._fade_pose = NeutralFade(self._limiter.pose, self._fade_ns)
        self._fade_clock0_ns = now_ns
        self._fade_stamp0_ns = self._last_out_ns if self._last_out_ns is not None else now_ns
        self._log.error('fault', f'fault ({reason}): fading to neutral over '
                        f'{self._fade_ns * 1e-9:g} s')
        self._publish_diagnostics(reset=False)

    def _resume(self, stamp_ns):
        self.state = RESUME
        self._resume_t0_ns = stamp_ns
        last_out = self._last_out_ns
        # the output stays strictly increasing even when the input's time base went back
        self._offset_ns = 0 if last_out is None or stamp_ns > last_out else \
            last_out + self._period_ns - stamp_ns
        self._log.warning('resume', 'valid input again: resuming from neutral')
        self._publish_diagnostics(reset=False)

    def _on_fault_tick(self):
        now_ns = self.get_clock().now().nanoseconds
        if self.state != FADE:
            if not self._monitor.timed_out(now_ns):
                return
            self._enter_fault(now_ns)
        elapsed_ns = now_ns - self._fade_clock0_ns
        out_ns = self._fade_stamp0_ns + elapsed_ns
        last_out = self._last_out_ns
        if last_out is not None and out_ns <= last_out:
            return
        dt_s = (out_ns - last_out) * 1e-9 if last_out is not None else self._first_dt_s
        if self._fade.done(elapsed_ns):
            pose = [0.0] * 6
        else:
            try:
                pose = forward_kinematics(self.geometry, self._fade.value(elapsed_ns),
                                          self._limiter.pose)
            except WashoutError:
                pose = self._fade_pose.value(elapsed_ns)
        self._publish(out_ns, self._limiter.step(pose, dt_s))

    # -- low rate ----------------------------------------------------------------------------

    def _closeness(self):
        return markers.limit_closeness(self.geometry, self._latest[2])

    def _publish_diagnostics(self, reset=True):
        dropped = self._drops.total
        new_drops = dropped - self._drops_reported
        self._drops_reported = dropped
        cut = sum(1 for c in self._cut if c)
        level = 'warn' if cut or new_drops else 'ok'
        parts = []
        if self.state == FADE:
            level = 'error'
            done = self._fade.done(self.get_clock().now().nanoseconds - self._fade_clock0_ns)
            parts.append(f'fault ({self._monitor.reason}): '
                         + ('holding neutral until valid input returns' if done else
                            f'fading to neutral over {self._fade_ns * 1e-9:g} s'))
        elif self.state == RESUME:
            level = 'warn'
            parts.append(f'resuming after a fault ({self._monitor.reason}): fading the command '
                         f'in over {self._fade_ns * 1e-9:g} s')
        if cut:
            parts.append('limits cut the commanded pose: '
                         + ', '.join(f'{name} {n}' for name, n in
                                     zip(('translation', 'rotation', 'rate'), self._cut) if n)
                         + f' of {self._period_samples} samples')
        if new_drops:
            parts.append(f'{new_drops} messages dropped')
        values = {'samples': self.samples, 'period_samples': self._period_samples,
                  'cut_translation': self._cut[0], 'cut_rotation': self._cut[1],
                  'cut_rate': self._cut[2], 'min_translation_scale': self._min_scale[0],
                  'min_rotation_scale': self._min_scale[1],
                  'min_rate_fraction': self._min_scale[2], 'dropped': dropped,
                  **self._drops.as_values(), 'fault_state': self.state,
                  'fault_reason': self._monitor.reason or '', 'stamp_offset_s':
                  self._offset_ns * 1e-9, 'stamp_offset_ns': self._offset_ns,
                  **{f'faults_{k}': v for k, v in sorted(self.faults.items())}}
        if self._latest is not None:
            for name, c in zip(LEG_NAMES, self._closeness()):
                values[f'{name}_limit_closeness'] = float(c)
        stamp = self.get_clock().now().nanoseconds
        self._diag_pub.publish(cv.diagnostic_array(
            stamp, [(f'{self.get_name()}: actuator limits', level,
                     '; '.join(parts) or 'within limits', 'stewart_platform', values),
                    self._consensus.status(), connections_status(self)]))
        if reset:
            self._reset_period()

    def _publish_markers(self):
        if self._latest is None or self._latest[0] == self._marker_stamp_ns:
            return
        stamp_ns, pose, _ = self._latest
        self._marker_stamp_ns = stamp_ns
        colors = markers.closeness_colors(self._closeness())
        top = markers.platform_joints_in_base(self.geometry, pose)
        self._marker_pub.publish(cv.platform_markers(
            stamp_ns, self._base_frame, self.geometry.base_joints_m, top, colors))


def main(args=None):
    return run(node_factory(InverseKinematicsNode), args, specs())


if __name__ == '__main__':
    raise SystemExit(main())
