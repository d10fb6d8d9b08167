"""``vehicle_model``: publishes the vehicle's motion at the CG on ``vehicle/imu``.

Two sources (parameter ``source``, fixed at start-up):

``scenario``
    A named scenario of :mod:`washout_ros.core.scenarios` (the paper's Fig. 5 and Fig. 6
    signals, realistic manoeuvres for tuning: ``launch_brake``, ``lane_change``,
    ``slalom_rough``, and held out from tuning: ``double_lane_change``, ``brake_in_curve``,
    ``motorway_rough``), sampled at ``rate_hz`` and played in real time once, or in a loop.
``cmd_vel``
    ``vehicle/cmd_vel`` (``geometry_msgs/Twist``: ``linear.x`` speed command in m/s,
    ``angular.z`` yaw-rate command in rad/s) through the vehicle model of
    :mod:`washout_ros.core.vehicle`. The last command is held; after ``cmd_vel_timeout_s``
    without one it falls back to zero (the vehicle coasts to a stop), as a driver who lets go.

Stamps come from the node clock (so ``use_sim_time`` works) and lie on the grid
``t0 + k / rate_hz`` of the first tick: each tick publishes every grid point up to the one
nearest the clock, so a late tick (a loaded machine, a garbage collection) sends the points it
missed as a burst with their own stamps, and the stream stays regular and complete, as an IMU
with its own clock would deliver it. Only a process more than ``MAX_BURST`` samples behind
skips ahead (with a warning). Regular stamps also keep the filters' discretisation caches at
one entry; every later node still takes its intervals from the stamps.

Topics: ``vehicle/imu`` (pub, sensor_msgs/Imu), ``vehicle/cmd_vel`` (sub, cmd_vel mode),
``diagnostics`` (pub). QoS: :mod:`washout_ros.nodes.common`.
"""

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rclpy.node import Node
from sensor_msgs.msg import Imu

from washout_ros import conversions as cv
from washout_ros.core.errors import ConfigError
from washout_ros.core.scenarios import make_scenario, scenario_names
from washout_ros.core.vehicle import VehicleModel, VehicleParameters
from washout_ros.nodes.common import (
    COMMAND_QOS,
    ConfigConsensus,
    connections_status,
    declare,
    loading_kernels,
    LOW_RATE_QOS,
    run,
    serve_parameters,
    Spec,
    STREAM_QOS,
    Throttle,
    validator,
)

__all__ = ['VehicleModelNode', 'main', 'SPECS', 'MAX_BURST']

#: Most grid points one late timer tick catches up on; beyond, the stream skips ahead.
MAX_BURST = 200

_V = VehicleParameters()

SPECS = [
    Spec('source', 'scenario', "where the motion comes from: 'scenario' or 'cmd_vel'",
         read_only=True),
    Spec('scenario', 'fig6', 'scenario name (source scenario): ' + ', '.join(scenario_names()),
         read_only=True),
    Spec('scenario_duration_s', 20.0, 'length of the scenario, s', 0.01, 3600.0,
         read_only=True),
    Spec('scenario_loop', False, 'restart the scenario at its end (else stop publishing)',
         read_only=True),
    Spec('rate_hz', 100.0, 'publishing rate of vehicle/imu, Hz', 1.0, 2000.0, read_only=True),
    Spec('frame_id', 'base_link', 'frame of vehicle/imu: the vehicle body at the CG',
         read_only=True),
    Spec('start_after_subscribers', 0, 'wait until vehicle/imu has this many subscriptions '
         'before the first sample (0: start at once)', 0, 100, read_only=True),
    Spec('start_delay_s', 0.0, 'then wait this long before the first sample, s', 0.0, 60.0,
         read_only=True),
    Spec('cmd_vel_timeout_s', 0.5, 'hold a cmd_vel command this long, then fall back to zero, '
         's (0: hold forever)', 0.0, 3600.0),
    Spec('gravity_m_s2', _V.gravity_m_s2, 'local gravity, m/s^2', 9.7, 9.9, read_only=True),
    Spec('vehicle.speed_time_constant_s', _V.speed_time_constant_s,
         'first-order speed response time constant, s', 0.01, 100.0, read_only=True),
    Spec('vehicle.yaw_rate_time_constant_s', _V.yaw_rate_time_constant_s,
         'first-order yaw-rate response time constant, s', 0.01, 100.0, read_only=True),
    Spec('vehicle.pitch_gradient_rad_per_m_s2', _V.pitch_gradient_rad_per_m_s2,
         'steady body pitch per m/s^2 of longitudinal acceleration, rad/(m/s^2) (0: off)',
         0.0, 0.1, read_only=True),
    Spec('vehicle.pitch_frequency_hz', _V.pitch_frequency_hz,
         'natural frequency of the body pitch mode, Hz', 0.05, 20.0, read_only=True),
    Spec('vehicle.pitch_damping_ratio', _V.pitch_damping_ratio,
         'damping ratio of the body pitch mode', 0.01, 5.0, read_only=True),
    Spec('vehicle.roll_gradient_rad_per_m_s2', _V.roll_gradient_rad_per_m_s2,
         'steady body roll per m/s^2 of lateral acceleration, rad/(m/s^2) (0: off)',
         0.0, 0.1, read_only=True),
    Spec('vehicle.roll_frequency_hz', _V.roll_frequency_hz,
         'natural frequency of the body roll mode, Hz', 0.05, 20.0, read_only=True),
    Spec('vehicle.roll_damping_ratio', _V.roll_damping_ratio,
         'damping ratio of the body roll mode', 0.01, 5.0, read_only=True),
]


def vehicle_parameters(params):
    """:class:`VehicleParameters` from flattened parameters (``vehicle.*``, ``gravity_m_s2``)."""
    changes = {name.split('.', 1)[1]: value for name, value in params.items()
               if name.startswith('vehicle.')}
    if 'gravity_m_s2' in params:
        changes['gravity_m_s2'] = params['gravity_m_s2']
    return VehicleParameters(**changes)


class VehicleModelNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('vehicle_model', start_parameter_services=False, **kwargs)
        p = declare(self, SPECS)
        self._source = p['source']
        if self._source not in ('scenario', 'cmd_vel'):
            raise ConfigError(f"source must be 'scenario' or 'cmd_vel', got {self._source!r}")
        self._period_ns = int(round(1e9 / p['rate_hz']))
        self._scenario = None
        self._model = None
        if self._source == 'scenario':
            self._scenario = make_scenario(p['scenario'], p['rate_hz'], p['scenario_duration_s'])
            self._loop = p['scenario_loop']
        else:
            self._model = VehicleModel(vehicle_parameters(p))
            with loading_kernels(self):
                scratch = VehicleModel(self._model.params)   # load the compiled kernel now
                scratch.step(0, 0.0, 0.0)
                scratch.step(1_000_000, 0.0, 0.0)
        self._wait_subscribers = p['start_after_subscribers']
        self._start_delay_ns = int(p['start_delay_s'] * 1e9)
        self._ready_since_ns = None
        self._t0_ns = None
        self._k = -1                 # last grid point published
        self._k0 = 0                 # grid point of scenario sample 0
        self.samples_published = 0
        self.finished = False
        self._command = (0.0, 0.0)
        self._command_ns = None
        self._timeout_ns = int(p['cmd_vel_timeout_s'] * 1e9)

        self._log = Throttle(self.get_logger(), 1.0)
        self._writer = cv.ImuWriter(p['frame_id'])
        self._pub = self.create_publisher(Imu, 'vehicle/imu', STREAM_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', LOW_RATE_QOS)
        if self._source == 'cmd_vel':
            self._cmd_sub = self.create_subscription(Twist, 'vehicle/cmd_vel', self._on_cmd,
                                                     COMMAND_QOS)
        self._consensus = ConfigConsensus(self, {k: p[k] for k in ('gravity_m_s2', 'rate_hz')})
        self._timer = self.create_timer(self._period_ns * 1e-9, self._on_tick)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        # Everything but the command timeout is read-only (rclpy rejects those itself).
        self.add_on_set_parameters_callback(validator(self, SPECS, lambda candidate: None))
        self.add_post_set_parameters_callback(self._apply)
        serve_parameters(self)

    # -- parameters --------------------------------------------------------------------------

    def _apply(self, parameters):
        for q in parameters:
            if q.name == 'cmd_vel_timeout_s':
                self._timeout_ns = int(q.value * 1e9)

    # -- callbacks ---------------------------------------------------------------------------

    def _on_cmd(self, msg):
        v, r = msg.linear.x, msg.angular.z
        if not cv.finite(v, r):
            self._log.warning('cmd_vel', 'ignored a cmd_vel with NaN or Inf')
            return
        self._command = (v, r)
        self._command_ns = self.get_clock().now().nanoseconds

    def _started(self, now_ns):
        if self._t0_ns is not None:
            return True
        if self._pub.get_subscription_count() < self._wait_subscribers:
            return False
        if self._ready_since_ns is None:
            self._ready_since_ns = now_ns
        if now_ns - self._ready_since_ns < self._start_delay_ns:
            return False
        self._t0_ns = now_ns
        return True

    def _on_tick(self):
        if self.finished:
            return
        now_ns = self.get_clock().now().nanoseconds
        if not self._started(now_ns):
            return
        # The grid point nearest now; a late tick publishes the points it missed (a burst
        # with their own stamps), so the stream stays regular and complete.
        target = (now_ns - self._t0_ns + self._period_ns // 2) // self._period_ns
        if target - self._k > MAX_BURST:
            self._log.warning('behind', f'fell {target - self._k} samples behind the clock; '
                              'skipping to the present')
            self._k = target - 1
        for k in range(self._k + 1, target + 1):
            if not self._publish(k, now_ns):
                return
            self._k = k

    def _publish(self, k, now_ns):
        """Publish grid point ``k``; False when the scenario has ended."""
        stamp_ns = self._t0_ns + k * self._period_ns
        if self._scenario is not None:
            i = k - self._k0
            if i >= self._scenario.t.size:
                if not self._loop:
                    self.finished = True
                    self.get_logger().info(f'scenario {self._scenario.name} finished: '
                                           f'{self.samples_published} samples published')
                    self._publish_diagnostics()
                    return False
                self._k0 = k
                i = 0
            f = self._scenario.specific_force[i]
            w = self._scenario.angular_velocity[i]
        else:
            v, r = self._command
            if self._timeout_ns and self._command_ns is not None and \
                    now_ns - self._command_ns > self._timeout_ns:
                v, r = 0.0, 0.0
            row = self._model.step(stamp_ns, v, r)
            f, w = row[0:3], row[3:6]
        self._pub.publish(self._writer.pack(stamp_ns, f, w))
        self.samples_published += 1
        return True

    def _publish_diagnostics(self):
        values = {'source': self._source, 'samples_published': self.samples_published,
                  'finished': self.finished}
        if self._scenario is not None:
            values['scenario'] = self._scenario.name
            values['scenario_samples'] = self._scenario.t.size
        else:
            values['speed_command_m_s'] = self._command[0]
            values['yaw_rate_command_rad_s'] = self._command[1]
        message = 'finished' if self.finished else ('running' if self._t0_ns is not None
                                                    else 'waiting for subscribers')
        stamp = self.get_clock().now().nanoseconds
        self._diag_pub.publish(cv.diagnostic_array(
            stamp, [(f'{self.get_name()}: vehicle motion', 'ok', message, 'vehicle', values),
                    self._consensus.status(), connections_status(self)]))


def main(args=None):
    return run(VehicleModelNode, args, SPECS)


if __name__ == '__main__':
    raise SystemExit(main())

