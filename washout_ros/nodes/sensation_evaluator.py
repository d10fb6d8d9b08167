"""``sensation_evaluator``: what each occupant feels, in the vehicle and in the simulator.

Inputs: ``vehicle/imu`` (vehicle motion at the CG) and ``platform/joint_states`` (actuator
lengths). The platform pose comes from the lengths by forward kinematics
(:func:`washout_ros.core.platform.forward_kinematics`, warm-started from the previous pose), so
the node works the same on a real platform's measured lengths as on the commanded ones.

Pairing: each joint state is paired with the vehicle sample of the same stamp (the chain
copies stamps from ``vehicle/imu`` through ``platform/pose`` to ``platform/joint_states``);
when there is none (measured lengths with stamps of their own) with the latest vehicle sample
before it. The two topics arrive on separate subscriptions with no order between them, and under
load a joint state can come before the vehicle sample of its own stamp; so a joint state newer
than every vehicle sample received waits until a vehicle sample at or after its stamp arrives
(or, if the vehicle stream has stalled, until it is ``vehicle_buffer_s`` older than the newest
joint state), and is paired then. The pairs go through
:class:`washout_ros.core.perception.Perception`, the object the offline tools run, in blocks:
every ``block_duration_s`` the samples collected so far are run at once. The result is the same
as sample by sample (the core's blocks continue their state), and a block costs a fraction of
the per-call overhead of ``Perception.step`` (about 0.3-0.6 ms per call on this machine, too
much at 1 kHz), at the price of ``block_duration_s`` of latency on the sensation topics, which
are for monitoring, not for control.

Outputs, per occupant ``<o>`` (``occupants.names``): ``sensation/<o>/vehicle`` and
``sensation/<o>/simulator`` (``sensor_msgs/Imu`` in frame ``<o>_head``: perceived specific
force in ``linear_acceleration``, perceived angular velocity in ``angular_velocity``, stamped
with the sample's stamp), and every ``fidelity_period_s`` the running fidelity (MSE of eq. 6 per
unit time and correlation, :mod:`washout_ros.core.fidelity`) on ``sensation/fidelity``
(``diagnostic_msgs/DiagnosticArray``, one status per occupant). Dropped messages (NaN, stamps
not increasing, forward kinematics not converging, no vehicle sample yet) are counted on
``diagnostics``.

Time bases: a stamp that steps back by at most ``vehicle_buffer_s`` is dropped; one that steps
back further is a new time base (a bag restarted): the vehicle buffer is cleared, or, on
``platform/joint_states``, the collected block is run and the perception model restarts
(:meth:`Perception.reset`, which restarts the fidelity too). A block whose perceived motion
is not finite (an absurd input overflowed) is not published and restarts the model as well, so
no NaN/Inf leaves the node and one bad burst does not poison it for ever.

Parameters: the platform geometry (``platform.*``), ``cabin.platform_centre_m`` and the
occupants (``occupants.names``, then ``occupants.<o>.role`` and ``occupants.<o>.head_position_m``
for each name) are read-only. The per-occupant names depend on ``occupants.names``, so they are
declared in a second ``declare_parameters`` call, once the names are known.

QoS: :mod:`washout_ros.nodes.common`.
"""

from collections import deque

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from washout_ros import conversions as cv
from washout_ros.core import config as cfg
from washout_ros.core.errors import WashoutError
from washout_ros.core.perception import Perception
from washout_ros.core.platform import forward_kinematics, LEG_NAMES
from washout_ros.core.washout import STANDARD_GRAVITY
from washout_ros.nodes.common import (
    ConfigConsensus,
    connections_status,
    declare,
    DropCounter,
    loading_kernels,
    LOW_RATE_QOS,
    nice_spec,
    node_factory,
    platform_specs,
    run,
    SENSOR_QOS,
    serve_parameters,
    Spec,
    STREAM_QOS,
)

__all__ = ['SensationEvaluatorNode', 'main', 'specs', 'occupant_specs']

#: Default head of an occupant without one: seated, 0.85 m above the platform centre.
DEFAULT_HEAD_M = [0.0, 0.0, 0.85]


def specs():
    """The node's fixed parameters (the per-occupant ones: :func:`occupant_specs`)."""
    return platform_specs() + [
        Spec('cabin.platform_centre_m', [0.0, 0.0, 0.0], 'the vehicle point (m from the CG) '
             'that the upper platform centre stands for', -50.0, 50.0, read_only=True,
             length=3),
        Spec('occupants.names', ['driver'], 'occupants (valid ROS name tokens); each has '
             'occupants.<name>.role and occupants.<name>.head_position_m', read_only=True),
        Spec('gravity_m_s2', STANDARD_GRAVITY, 'local gravity, m/s^2', 9.7, 9.9,
             read_only=True),
        Spec('transfer.angular_acceleration_cutoff_hz', 20.0, 'corner of the band-limited '
             'derivatives (vehicle angular acceleration, simulator head motion), Hz', 0.1,
             1000.0, read_only=True),
        Spec('block_duration_s', 0.05, 'samples are run through the perception model in '
             'blocks of this much node-clock time, s (latency of the sensation topics)',
             0.001, 5.0, read_only=True),
        Spec('fidelity_period_s', 1.0, 'period of sensation/fidelity and diagnostics, s', 0.05,
             60.0, read_only=True),
        Spec('vehicle_buffer_s', 2.0, 'how long vehicle samples wait for their joint state, s '
             '(stamp time)', 0.01, 60.0, read_only=True),
        # Pairing a time base's worth of waiting joint states (a bag restarted, a clock
        # jump) runs forward kinematics on up to vehicle_buffer_s of samples at once: tens of
        # ms of CPU, during which, on two cores, the washout filter and the inverse kinematics
        # queued behind it (bench/soak.py). Lowering one's own priority needs no privilege.
        nice_spec(10),
    ]


def occupant_specs(names):
    out = []
    for name in names:
        out += [Spec(f'occupants.{name}.role', 'crew', f'role of {name}: driver, commander, '
                     'gunner, pilot, passenger or crew', read_only=True),
                Spec(f'occupants.{name}.head_position_m', list(DEFAULT_HEAD_M),
                     f'head (vestibular centre) of {name} relative to the upper platform '
                     'centre, platform frame, m', -10.0, 10.0, read_only=True, length=3)]
    return out


class SensationEvaluatorNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('sensation_evaluator', start_parameter_services=False, **kwargs)
        p = declare(self, specs())
        names = [str(n) for n in p['occupants.names']]
        p.update(declare(self, occupant_specs(names)))
        self.geometry = cfg.platform_geometry(p)
        self.occupants = cfg.occupants(p)
        self.perception = Perception(self.occupants, cfg.platform_centre(p), p['gravity_m_s2'],
                                     p['transfer.angular_acceleration_cutoff_hz'])
        with loading_kernels(self):
            self._warm_up(p)
        self._buffer_ns = int(p['vehicle_buffer_s'] * 1e9)
        self._vehicle = deque()        # (stamp_ns, f, w), stamps increasing
        self._held = None              # latest vehicle sample before the front of _vehicle
        self._block = []               # (stamp_ns, f, w, pose)
        self._waiting = deque()        # (stamp_ns, lengths): joint states awaiting their Imu
        self._last_imu_ns = None
        self._last_joint_ns = None
        self._pose = np.zeros(6)
        self.samples = 0
        self.restarts = 0
        self._drops = DropCounter(self)
        self._drops_reported = 0

        self._pubs = {}
        self._writers = {}
        for o in self.occupants:
            for side in ('vehicle', 'simulator'):
                self._pubs[o.name, side] = self.create_publisher(
                    Imu, f'sensation/{o.name}/{side}', STREAM_QOS)
                self._writers[o.name, side] = cv.ImuWriter(f'{o.name}_head')
        self._fidelity_pub = self.create_publisher(DiagnosticArray, 'sensation/fidelity',
                                                   LOW_RATE_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', LOW_RATE_QOS)
        self._imu_sub = self.create_subscription(Imu, 'vehicle/imu', self._on_imu, SENSOR_QOS,
                                                 raw=True)
        self._joint_sub = self.create_subscription(JointState, 'platform/joint_states',
                                                   self._on_joints, SENSOR_QOS, raw=True)
        shared = [s.name for s in platform_specs()] + [
            'cabin.platform_centre_m', 'gravity_m_s2', 'transfer.angular_acceleration_cutoff_hz']
        self._consensus = ConfigConsensus(self, {k: p[k] for k in shared if k in p})
        self._block_timer = self.create_timer(p['block_duration_s'], self.flush)
        self._fidelity_timer = self.create_timer(p['fidelity_period_s'], self._publish_fidelity)
        serve_parameters(self)

    def _warm_up(self, p):
        # The first call of each compiled kernel loads it (tens of ms); do that now, on a
        # throwaway copy, rather than on the first samples of the stream.
        scratch = Perception(self.occupants, cfg.platform_centre(p), p['gravity_m_s2'],
                             p['transfer.angular_acceleration_cutoff_hz'])
        # Every path a live block can take: the first (unprimed) block, then blocks of one
        # sample and of several (the vestibular model has a separate one-sample path).
        g = p['gravity_m_s2']
        for stamps in ([0, 1_000_000], [2_000_000], [3_000_000, 4_000_000, 5_000_000]):
            n = len(stamps)
            scratch.run(np.array(stamps, dtype=np.int64), [[0.0, 0.0, g]] * n,
                        [[0.0] * 3] * n, [np.zeros(6)] * n)
        forward_kinematics(self.geometry, list(self.geometry.neutral_lengths_m), np.zeros(6))

    # -- inputs ------------------------------------------------------------------------------

    def _on_imu(self, data):
        stamp_ns, f, w = cv.imu_from_bytes(data)
        if not cv.finite(*f, *w):
            self._drops.drop('imu_not_finite', 'NaN or Inf in vehicle/imu')
            return
        last = self._last_imu_ns
        if last is not None and stamp_ns <= last:
            if last - stamp_ns <= self._buffer_ns:
                self._drops.drop('imu_stamp_not_increasing')
                return
            # a new time base: what waits belongs to the old one
            self._pair_waiting(everything=True)
            self._vehicle.clear()
            self._held = None
        self._last_imu_ns = stamp_ns
        self._vehicle.append((stamp_ns, f, w))
        self._pair_waiting()
        while self._vehicle and stamp_ns - self._vehicle[0][0] > self._buffer_ns:
            self._held = self._vehicle.popleft()

    def _vehicle_at(self, stamp_ns):
        """The vehicle sample of ``stamp_ns``, else the latest before it, else None."""
        q = self._vehicle
        while q and q[0][0] < stamp_ns:
            self._held = q.popleft()
        if q and q[0][0] == stamp_ns:
            return q[0]
        return self._held

    def _on_joints(self, data):
        stamp_ns, lengths, _ = cv.joint_state_from_bytes(data, LEG_NAMES)
        if lengths is None:
            self._drops.drop('joints_unusable', 'missing leg names or NaN/Inf lengths')
            return
        last = self._last_joint_ns
        if last is not None and stamp_ns <= last:
            if last - stamp_ns <= self._buffer_ns:
                self._drops.drop('joints_stamp_not_increasing')
                return
            self._pair_waiting(everything=True)
            self.flush()
            self.perception.reset()
            self.restarts += 1
        self._last_joint_ns = stamp_ns
        self._waiting.append((stamp_ns, lengths))
        self._pair_waiting()

    def _pair_waiting(self, everything=False):
        """Pair the waiting joint states whose vehicle sample can no longer come (module doc,
        *Pairing*), in stamp order; ``everything``: all of them, as they stand."""
        while self._waiting:
            stamp_ns, lengths = self._waiting[0]
            if not everything and (self._last_imu_ns is None or self._last_imu_ns < stamp_ns) \
                    and self._last_joint_ns - stamp_ns <= self._buffer_ns:
                return
            self._waiting.popleft()
            vehicle = self._vehicle_at(stamp_ns)
            if vehicle is None:
                self._drops.drop('no_vehicle_sample', 'no vehicle/imu sample at or before '
                                 f'{stamp_ns} ns')
                continue
            try:
                pose = forward_kinematics(self.geometry, lengths, self._pose)
            except WashoutError as exc:
                self._drops.drop('forward_kinematics_failed', str(exc))
                continue
            self._pose = pose
            self._block.append((stamp_ns, vehicle[1], vehicle[2], pose))

    def finish(self):
        """Pair every waiting joint state as it stands and run everything collected (the end
        of a stream)."""
        self._pair_waiting(everything=True)
        self.flush()

    # -- perception, in blocks ---------------------------------------------------------------

    def flush(self):
        """Run the collected samples through the perception model and publish them."""
        if not self._block:
            return
        block, self._block = self._block, []
        stamps = np.array([b[0] for b in block], dtype=np.int64)
        try:
            out = self.perception.run(stamps, [b[1] for b in block], [b[2] for b in block],
                                      [b[3] for b in block])
        except WashoutError as exc:
            # cannot happen with the checks above; counted rather than fatal all the same
            self._drops.drop('perception_rejected_block', str(exc))
            return
        if not all(np.isfinite(a).all() for v in out.perceived.values() for a in v):
            self._drops.drop('perception_not_finite', 'an absurd input overflowed the model')
            self.perception.reset()
            self.restarts += 1
            return
        self.samples += stamps.size
        for name in self.perception.names:
            pvf, pvw, psf, psw = out.perceived[name]
            pv, ps = self._pubs[name, 'vehicle'], self._pubs[name, 'simulator']
            wv, ws = self._writers[name, 'vehicle'], self._writers[name, 'simulator']
            for k, s in enumerate(stamps.tolist()):
                pv.publish(wv.pack(s, pvf[k], pvw[k]))
                ps.publish(ws.pack(s, psf[k], psw[k]))

    @property
    def pending(self):
        """Samples collected and not yet run through the perception model (waiting for their
        vehicle sample or in the block)."""
        return len(self._block) + len(self._waiting)

    def fidelity(self):
        """``{occupant: Fidelity}`` of everything evaluated so far."""
        return {name: acc.result() for name, acc in self.perception.fidelity.items()}

    def _publish_fidelity(self):
        stamp = self.get_clock().now().nanoseconds
        statuses = []
        for o in self.occupants:
            fid = self.perception.fidelity[o.name].result()
            values = {'role': o.role, 'samples': fid.samples, 'duration_s': fid.duration_s,
                      'mse_specific_force_m2_s4': fid.mse_specific_force,
                      'mse_angular_velocity_rad2_s2': fid.mse_angular_velocity,
                      'correlation_specific_force': fid.correlation_specific_force,
                      'correlation_angular_velocity': fid.correlation_angular_velocity,
                      'still_mse_specific_force_m2_s4': fid.still_mse_specific_force,
                      'still_mse_angular_velocity_rad2_s2': fid.still_mse_angular_velocity,
                      'ratio_to_still_specific_force': fid.ratio_specific_force,
                      'ratio_to_still_angular_velocity': fid.ratio_angular_velocity,
                      'delay_specific_force_s': fid.delay_specific_force_s,
                      'delay_angular_velocity_s': fid.delay_angular_velocity_s,
                      'false_cue_share_specific_force': fid.false_cue_share_specific_force,
                      'false_cue_share_angular_velocity': fid.false_cue_share_angular_velocity}
            for i, axis in enumerate(('f_x', 'f_y', 'f_z', 'w_x', 'w_y', 'w_z')):
                values[f'mse_{axis}'] = float(fid.mse[i])
                values[f'correlation_{axis}'] = float(fid.correlation[i])
            worse = fid.ratio_specific_force > 1.0
            statuses.append((f'{self.get_name()}: {o.name} fidelity', 'warn' if worse else 'ok',
                             (f'WORSE THAN STANDING STILL (MSE ratio '
                              f'{fid.ratio_specific_force:.3f}), ' if worse else
                              f'MSE ratio to standing still {fid.ratio_specific_force:.3f}, ')
                             + f'{fid.samples} samples', o.name, values))
        self._fidelity_pub.publish(cv.diagnostic_array(stamp, statuses))
        dropped = self._drops.total
        level = 'warn' if dropped > self._drops_reported else 'ok'
        self._drops_reported = dropped
        self._diag_pub.publish(cv.diagnostic_array(stamp, [(
            f'{self.get_name()}: inputs', level, f'{dropped} messages dropped in all',
            'sensation_evaluator', {'samples': self.samples, 'dropped': dropped,
                                    'restarts': self.restarts, **self._drops.as_values()}),
            self._consensus.status(), connections_status(self)]))


def main(args=None):
    return run(node_factory(SensationEvaluatorNode), args, specs() + occupant_specs(['<o>']))


if __name__ == '__main__':
    raise SystemExit(main())
