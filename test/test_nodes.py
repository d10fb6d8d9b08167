"""The live nodes, each alone in its own rclpy Context, and what they are built from.

- conversions: the serialized fast path against rclpy's own serializer, the Euler/quaternion
  and twist conventions against scipy's rotations and finite differences;
- the vehicle model (core): first-order responses and the steady turn against closed forms,
  suspension signs from physics, streaming equal to batch;
- each node, built with ``parameter_overrides`` and fed by a test node over DDS: outputs equal
  the offline core on the same samples; bad messages dropped and counted; limits never left;
- runtime parameter changes through the parameter service: a new washout position takes
  effect without a step (compared with the step that an immediate change makes), new filter
  parameters crossfade and end on the new filter, invalid sets are rejected with a reason and
  change nothing.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Imu, JointState
from visualization_msgs.msg import MarkerArray

from washout_ros import conversions as cv
from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.perception import Occupant, Perception
from washout_ros.core.platform import (
    forward_kinematics,
    leg_lengths,
    LEG_NAMES,
    PlatformGeometry,
    PoseLimiter,
    rotation_matrix,
)
from washout_ros.core.scenarios import make_scenario
from washout_ros.core.vehicle import DEG_PER_G, VehicleModel, VehicleParameters
from washout_ros.core.washout import STANDARD_GRAVITY, WashoutFilter, WashoutParameters
from washout_ros.nodes.inverse_kinematics import InverseKinematicsNode
from washout_ros.nodes.processes import unique_domain_id
from washout_ros.nodes.sensation_evaluator import SensationEvaluatorNode
from washout_ros.nodes.vehicle_model import VehicleModelNode
from washout_ros.nodes.washout_filter import smoothstep, WashoutFilterNode

G = STANDARD_GRAVITY
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                  reliability=ReliabilityPolicy.RELIABLE)


# ------------------------------------------------------------------------------------------
# conversions
# ------------------------------------------------------------------------------------------

def _imu(stamp_ns, f, w, frame='base_link'):
    m = Imu()
    m.header.frame_id = frame
    cv.set_stamp(m.header.stamp, stamp_ns)
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = map(float, f)
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, w)
    return m


def _pose_msg(stamp_ns, pose, frame='platform_neutral'):
    m = PoseStamped()
    m.header.frame_id = frame
    cv.set_stamp(m.header.stamp, stamp_ns)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, pose[:3])
    q = Rotation.from_euler('ZYX', [pose[5], pose[4], pose[3]]).as_quat()   # x, y, z, w
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = \
        map(float, q)
    return m


@pytest.mark.parametrize('frame', ['', 'a', 'base_link', 'abcdefgh', 'x' * 13])
def test_serialized_writers_match_rclpy_serializer(frame):
    rng = np.random.default_rng(len(frame))
    f, w = rng.normal(size=3), rng.normal(size=3)
    stamp = 1_700_000_000_123_456_789
    data = cv.ImuWriter(frame).pack(stamp, f, w)
    assert isinstance(data, bytes)
    m = deserialize_message(data, Imu)
    assert m.header.frame_id == frame and cv.stamp_to_ns(m.header.stamp) == stamp
    assert_array_equal([m.linear_acceleration.x, m.linear_acceleration.y,
                        m.linear_acceleration.z], f)
    assert_array_equal([m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z], w)
    assert m.orientation_covariance[0] == -1.0 and m.orientation.w == 1.0
    assert len(data) == len(serialize_message(m))   # padding bytes are left undefined by rclpy

    pose = rng.uniform(-0.3, 0.3, 6)
    p = deserialize_message(cv.PoseWriter(frame).pack(stamp, pose), PoseStamped)
    q = Rotation.from_euler('ZYX', pose[[5, 4, 3]]).as_quat()
    assert_allclose([p.pose.position.x, p.pose.position.y, p.pose.position.z], pose[:3],
                    rtol=0, atol=0)
    assert_allclose(np.abs(np.dot([p.pose.orientation.x, p.pose.orientation.y,
                                   p.pose.orientation.z, p.pose.orientation.w], q)), 1.0,
                    atol=1e-15)

    rate = rng.normal(size=6)
    t = deserialize_message(cv.TwistWriter(frame).pack(stamp, pose, rate), TwistStamped)
    # angular velocity in the neutral frame by differentiating R(q + rate dt) numerically
    h = 1e-6
    r0 = Rotation.from_euler('ZYX', pose[[5, 4, 3]]).as_matrix()
    r1 = Rotation.from_euler('ZYX', (pose + h * rate)[[5, 4, 3]]).as_matrix()
    skew = (r1 - r0) / h @ r0.T
    omega = [skew[2, 1], skew[0, 2], skew[1, 0]]
    assert_allclose([t.twist.angular.x, t.twist.angular.y, t.twist.angular.z], omega,
                    atol=1e-5)
    assert_allclose(cv.twist_to_rates(t, pose)[1], rate, atol=1e-12)

    names = [f'j{i}' * (i + 1) for i in range(4)]
    j = deserialize_message(cv.JointStateWriter(names, frame).pack(stamp, [1.0, 2, 3, 4],
                                                                    [5.0, 6, 7, 8]), JointState)
    assert list(j.name) == names and list(j.position) == [1, 2, 3, 4]
    assert list(j.velocity) == [5, 6, 7, 8] and len(j.effort) == 0


@pytest.mark.parametrize('frame', ['', 'abc', 'platform_neutral'])
def test_serialized_readers_match_rclpy_deserializer(frame):
    rng = np.random.default_rng(7)
    for _ in range(5):
        f, w, pose = rng.normal(size=3), rng.normal(size=3), rng.uniform(-0.4, 0.4, 6)
        stamp = int(rng.integers(0, (2**31 - 1) * 10**9))
        imu = _imu(stamp, f, w, frame)
        assert cv.imu_from_bytes(serialize_message(imu)) == cv.imu_to_arrays(imu)
        got = cv.pose_from_bytes(serialize_message(_pose_msg(stamp, pose, frame)))
        assert got[0] == stamp
        assert_allclose(got[1], pose, atol=1e-14)   # and scipy's Euler angles are ours
        js = JointState()
        js.header.frame_id = frame
        js.name = list(reversed(LEG_NAMES))
        js.position = list(range(6))
        js.velocity = [-v for v in range(6)]
        stamp_ns, lengths, rates = cv.joint_state_from_bytes(serialize_message(js), LEG_NAMES)
        assert lengths == [5, 4, 3, 2, 1, 0] and rates == [-5, -4, -3, -2, -1, 0]
    js.name = ['leg_1']
    assert cv.joint_state_from_bytes(serialize_message(js), LEG_NAMES)[1] is None


def test_quaternion_round_trip_and_bad_input():
    rng = np.random.default_rng(3)
    for rpy in rng.uniform(-1.2, 1.2, (50, 3)):
        q = cv.euler_to_quaternion(*rpy)
        ref = Rotation.from_matrix(rotation_matrix(*rpy)).as_quat()
        assert_allclose(abs(np.dot(q, ref)), 1.0, atol=1e-14)
        assert_allclose(cv.quaternion_to_euler(*(2.0 * np.array(q))), rpy, atol=1e-13)
    assert cv.quaternion_to_euler(0.0, 0.0, 0.0, 0.0) is None
    assert cv.quaternion_to_euler(float('nan'), 0.0, 0.0, 1.0) is None
    assert cv.finite(1.0, 2.0) and not cv.finite(1.0, float('nan'))
    assert not cv.finite(float('inf'), -float('inf'))


# ------------------------------------------------------------------------------------------
# vehicle model (core)
# ------------------------------------------------------------------------------------------

def test_vehicle_speed_step_is_first_order_and_turn_is_centripetal():
    p = VehicleParameters(pitch_gradient_rad_per_m_s2=0.0, roll_gradient_rad_per_m_s2=0.0)
    t = np.arange(0, 601) * 0.01
    v_cmd = np.full(t.size, 10.0)
    out = VehicleModel(p).run(t, v_cmd, np.zeros(t.size))
    tau = p.speed_time_constant_s
    # input constant from the first sample on: FOH is exact at the samples
    assert_allclose(out.speed, 10.0 * (1.0 - np.exp(-t / tau)), atol=1e-12)
    assert_allclose(out.specific_force[1:, 0], 10.0 / tau * np.exp(-t[1:] / tau), atol=1e-9)
    assert_allclose(out.specific_force[:, 2], G, atol=1e-12)
    # steady turn: a_y = v r toward the turn, yaw rate about +z
    n = 2001
    t = np.arange(n) * 0.01
    out = VehicleModel(p).run(t, np.full(n, 8.0), np.full(n, 0.3))
    speed = 8.0 * (1.0 - np.exp(-t / tau))
    yaw_rate = 0.3 * (1.0 - np.exp(-t / p.yaw_rate_time_constant_s))
    assert_allclose(out.specific_force[:, 1], speed * yaw_rate, atol=1e-9)
    assert_allclose(out.angular_velocity[:, 2], yaw_rate, atol=1e-12)
    assert_allclose(out.angular_velocity[:, :2], 0.0, atol=0.0)


def test_vehicle_suspension_signs_and_steady_state():
    p = VehicleParameters()
    n = 8001
    t = np.arange(n) * 0.005      # 40 s: the speed lag has decayed by exp(-40 / 1.5)
    # a steady left turn: body rolls outward (right side down = positive roll, REP-103)
    out = VehicleModel(p).run(t, np.full(n, 10.0), np.full(n, 0.2))
    a_y = 10.0 * 0.2
    roll = p.roll_gradient_rad_per_m_s2 * a_y
    assert out.roll[-1] > 0.0
    assert_allclose(out.roll[-1], roll, rtol=1e-6)
    assert_allclose(p.roll_gradient_rad_per_m_s2, 5.0 * math.radians(1.0) / G)
    # f = R^T [0, a_y, g] with R = Rx(roll): the gravity component adds to the lateral force
    assert_allclose(out.specific_force[-1], [0.0, math.cos(roll) * a_y + math.sin(roll) * G,
                                             -math.sin(roll) * a_y + math.cos(roll) * G],
                    atol=1e-6)
    # braking: nose dives, which is positive pitch; accelerating squats (negative)
    t = np.arange(400) * 0.005
    acc = VehicleModel(p).run(t, np.full(400, 20.0), np.zeros(400))
    assert acc.pitch[200] < 0.0
    model = VehicleModel(p)
    model.run(np.arange(4000) * 0.005, np.full(4000, 20.0), np.zeros(4000))
    brake = model.run(20.0 + np.arange(1, 200) * 0.005, np.zeros(199), np.zeros(199))
    assert brake.pitch[100] > 0.0
    assert_allclose(DEG_PER_G, math.radians(1.0) / G)


def test_vehicle_streaming_equals_batch_and_rejects_bad_input():
    rng = np.random.default_rng(1)
    stamps = np.cumsum(rng.integers(5_000_000, 15_000_000, 300)).astype(np.int64)
    v, r = rng.uniform(0, 15, 300), rng.uniform(-0.5, 0.5, 300)
    batch = VehicleModel().run(stamps, v, r)
    model = VehicleModel()
    rows = np.array([model.step(s, a, b) for s, a, b in zip(stamps, v, r)])
    assert_array_equal(rows[:, 0:3], batch.specific_force)
    assert_array_equal(rows[:, 3:6], batch.angular_velocity)
    with pytest.raises(InputError, match='not after'):
        model.step(int(stamps[-1]), 1.0, 0.0)
    with pytest.raises(InputError, match='finite'):
        model.step(int(stamps[-1]) + 1, float('nan'), 0.0)
    with pytest.raises(ValueError, match='must be finite and > 0'):
        VehicleParameters(speed_time_constant_s=0.0)


# ------------------------------------------------------------------------------------------
# nodes
# ------------------------------------------------------------------------------------------

class Harness:
    """One Context, a helper node for publishing and subscribing, and a spinning executor."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=unique_domain_id(11))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.helper = rclpy.create_node('test_helper', context=self.context)
        self.executor.add_node(self.helper)
        self.nodes = []

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def collect(self, msg_type, topic):
        got = []
        self.helper.create_subscription(msg_type, topic, got.append, DEEP)
        return got

    def spin_until(self, condition, timeout_s=30.0):
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def wait_matched(self, publisher, subscriptions):
        assert self.spin_until(lambda: all(s.get_publisher_count() > 0 for s in subscriptions)
                               and publisher.get_subscription_count() > 0), 'no discovery'

    def feed(self, publisher, messages, processed):
        """Publish one at a time; wait until the node has taken each (``processed()`` grows)."""
        for m in messages:
            before = processed()
            publisher.publish(m)
            assert self.spin_until(lambda: processed() > before), 'message not taken'

    def set_parameters(self, node_name, parameters):
        client = AsyncParameterClient(self.helper, node_name)
        assert client.wait_for_services(timeout_sec=30.0)
        future = client.set_parameters(parameters)
        assert self.spin_until(future.done)
        return future.result().results

    def close(self):
        self.executor.shutdown()
        for n in self.nodes + [self.helper]:
            n.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def ros():
    h = Harness()
    yield h
    h.close()


def _diag_values(msgs, suffix):
    for m in reversed(msgs):
        for st in m.status:
            if st.name.endswith(suffix):
                return st.level, st.message, {v.key: v.value for v in st.values}
    return None


def test_vehicle_model_node_publishes_the_scenario_on_a_regular_grid(ros):
    rate = 200.0
    node = ros.add(VehicleModelNode(context=ros.context, parameter_overrides=[
        Parameter('rate_hz', value=rate), Parameter('scenario', value='fig5'),
        Parameter('scenario_duration_s', value=0.5),
        Parameter('start_after_subscribers', value=1)]))
    got = ros.collect(Imu, 'vehicle/imu')
    assert ros.spin_until(lambda: node.finished)
    ros.spin_for(0.1)
    sc = make_scenario('fig5', rate, 0.5)
    assert len(got) == sc.t.size == node.samples_published
    stamps = np.array([cv.stamp_to_ns(m.header.stamp) for m in got])
    assert_array_equal(np.diff(stamps), int(1e9 / rate))
    f = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                  for m in got])
    assert_array_equal(f, sc.specific_force)
    assert all(m.orientation_covariance[0] == -1.0 and m.header.frame_id == 'base_link'
               for m in got)


def test_vehicle_model_node_cmd_vel_drives_the_core_model(ros):
    node = ros.add(VehicleModelNode(context=ros.context, parameter_overrides=[
        Parameter('source', value='cmd_vel'), Parameter('rate_hz', value=100.0),
        Parameter('cmd_vel_timeout_s', value=0.0)]))
    got = ros.collect(Imu, 'vehicle/imu')
    pub = ros.helper.create_publisher(Twist, 'vehicle/cmd_vel', 10)
    ros.spin_until(lambda: pub.get_subscription_count() > 0)
    cmd = Twist()
    cmd.linear.x, cmd.angular.z = 6.0, 0.4
    bad = Twist()
    bad.linear.x = float('nan')
    pub.publish(cmd)
    ros.spin_until(lambda: node._command == (6.0, 0.4))
    pub.publish(bad)       # ignored, the command stays
    n0 = len(got)
    ros.spin_until(lambda: len(got) > n0 + 150)
    assert node._command == (6.0, 0.4)
    w = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                  for m in got])
    f = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                  for m in got])
    # after > 1 s: speeding up (f_x > 0), turning left (f_y > 0, yaw rate toward 0.4)
    assert f[-1, 0] > 0.5 and f[-1, 1] > 0.5 and 0.3 < w[-1, 2] < 0.41


def _washout_node(ros, extra=(), namespace=None):
    params = [Parameter('washout_position_ramp_s', value=1.0), *extra]
    kwargs = {'namespace': namespace} if namespace else {}
    return ros.add(WashoutFilterNode(context=ros.context, parameter_overrides=params,
                                     **kwargs))


def _pose_of(m):
    return cv.pose_to_array(m)[1]


def test_washout_node_equals_the_offline_filter_and_drops_bad_samples(ros):
    node = _washout_node(ros, [Parameter('washout_position', value=[0.5, 0.2, -0.4])])
    poses = ros.collect(PoseStamped, 'platform/pose')
    twists = ros.collect(TwistStamped, 'platform/twist')
    diags = ros.collect(DiagnosticArray, 'diagnostics')
    pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
    ros.wait_matched(pub, [])
    sc = make_scenario('fig6', 100.0, 4.0)
    stamps = (np.rint(sc.t * 1e9) + 10**9).astype(np.int64)
    msgs = [_imu(s, f, w) for s, f, w in zip(stamps, sc.specific_force, sc.angular_velocity)]
    bad_nan = _imu(int(stamps[200]) + 1, (float('nan'), 0.0, G), (0.0, 0.0, 0.0))
    bad_repeat = _imu(int(stamps[200]), (0.0, 0.0, G), (0.0, 0.0, 0.0))
    ros.feed(pub, msgs[:201], lambda: node.samples)
    for m in (bad_nan, bad_repeat):
        pub.publish(m)
    ros.feed(pub, msgs[201:], lambda: node.samples + node._drops.total)
    assert ros.spin_until(lambda: len(poses) == len(twists) == len(msgs))
    # the platform centre (cabin.platform_centre_m) defaults to the CG, apart from r_w
    ref = WashoutFilter(WashoutParameters(), [0.5, 0.2, -0.4], [0.0, 0.0, 0.0]).run(
        stamps, sc.specific_force, sc.angular_velocity)
    got = np.array([_pose_of(m) for m in poses])
    assert_array_equal([cv.stamp_to_ns(m.header.stamp) for m in poses], stamps)
    assert_allclose(got, ref.pose, rtol=0, atol=1e-12)
    rates = np.array([cv.twist_to_rates(m, q)[1] for m, q in zip(twists, ref.pose)])
    assert_allclose(rates, ref.pose_rate, rtol=0, atol=1e-12)
    # a report published after the drops (the latest one may predate them)

    def drops():
        got = _diag_values(diags, 'washout')
        return got and (got[2]['dropped_not_finite'], got[2]['dropped_stamp_not_increasing'])

    assert ros.spin_until(lambda: drops() == ('1', '1')), drops()


def test_diagnostics_say_which_inputs_and_outputs_are_matched(ros):
    _washout_node(ros, [Parameter('diagnostics_period_s', value=0.1)])
    diags = ros.collect(DiagnosticArray, 'diagnostics')

    def connections():
        got = _diag_values(diags, 'washout_filter: connections')
        return got and (got[1], got[2])

    # nothing publishes vehicle/imu yet, nothing reads platform/pose
    assert ros.spin_until(lambda: connections())
    message, values = connections()
    assert values['writers./vehicle/imu'] == '0' and values['readers./platform/pose'] == '0'
    assert message == 'no publisher matched on /vehicle/imu'
    assert not any('parameter_events' in k or 'diagnostics' in k for k in values)
    pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
    poses = ros.collect(PoseStamped, 'platform/pose')
    assert ros.spin_until(lambda: connections()[1]['writers./vehicle/imu'] == '1'
                          and connections()[1]['readers./platform/pose'] == '1', 10.0)
    assert connections()[0] == 'a publisher matched on every input'
    del pub, poses


def _turning(stamps):
    f = np.tile([0.0, 0.0, G], (stamps.size, 1))
    w = np.tile([0.0, 0.0, 0.5], (stamps.size, 1))
    return f, w


def _acceleration_jump(ros, node, twist_topic, imu_topic, change_at):
    """Feed a steady yaw-rate turn, move the washout position 1 m forward at ``change_at``;
    the largest change of the finite-difference acceleration between samples after it."""
    twists = ros.collect(TwistStamped, twist_topic)
    pub = ros.helper.create_publisher(Imu, imu_topic, DEEP)
    ros.wait_matched(pub, [])
    stamps = (np.arange(500) * 10_000_000 + 10**9).astype(np.int64)
    f, w = _turning(stamps)
    msgs = [_imu(s, a, b) for s, a, b in zip(stamps, f, w)]
    ros.feed(pub, msgs[:change_at], lambda: node.samples)
    res = ros.set_parameters(node.get_fully_qualified_name(),
                             [Parameter('washout_position', value=[1.0, 0.0, 0.0])])
    assert res[0].successful, res[0].reason
    ros.feed(pub, msgs[change_at:], lambda: node.samples)
    assert ros.spin_until(lambda: len(twists) == len(msgs))
    v = np.array([m.twist.linear.x for m in twists])
    x_acc = np.diff(v) / 0.01
    return np.max(np.abs(np.diff(x_acc[change_at - 5:]))), v, node.washout_position


def test_washout_position_change_is_bumpless(ros):
    ramped = _washout_node(ros, namespace='ramped')
    stepped = _washout_node(ros, [Parameter('washout_position_ramp_s', value=0.0)],
                            namespace='stepped')
    jump_ramp, v_ramp, r_ramp = _acceleration_jump(ros, ramped, 'ramped/platform/twist',
                                                   'ramped/vehicle/imu', 200)
    jump_step, v_step, r_step = _acceleration_jump(ros, stepped, 'stepped/platform/twist',
                                                   'stepped/vehicle/imu', 200)
    # the centripetal term at 1 m and 0.5 rad/s is -0.25 m/s^2; scaled by 0.6 it is the step
    # the acceleration command takes when the position jumps
    step = 0.6 * 0.5 ** 2 * 1.0
    assert jump_step > 0.4 * step
    assert jump_ramp < 0.05 * step
    # both took effect: the platform surges back, the position is the new one
    assert v_ramp.min() < -0.01 and v_step.min() < -0.01
    assert_allclose(r_ramp, [1.0, 0.0, 0.0])
    assert_allclose(r_step, [1.0, 0.0, 0.0])
    # a smoothstep has zero slope at both ends and its derivative integrates to one
    u = np.linspace(0.0, 1.0, 100001)
    s, ds = zip(*(smoothstep(x) for x in u))
    assert s[0] == 0.0 and s[-1] == 1.0 and ds[0] == 0.0 and ds[-1] == 0.0
    assert_allclose(np.trapezoid(ds, u), 1.0, atol=1e-9)


def test_invalid_sets_are_rejected_with_a_reason_and_change_nothing(ros):
    node = _washout_node(ros)
    poses = ros.collect(PoseStamped, 'platform/pose')
    pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
    ros.wait_matched(pub, [])
    stamps = (np.arange(300) * 10_000_000 + 10**9).astype(np.int64)
    f, w = _turning(stamps)
    f[100:, 0] += 1.0
    msgs = [_imu(s, a, b) for s, a, b in zip(stamps, f, w)]
    ros.feed(pub, msgs[:150], lambda: node.samples)
    name = node.get_fully_qualified_name()
    cases = [
        (Parameter('washout_position', value=[1.0, 2.0]), 'washout_position must have 3'),
        (Parameter('tilt.max_angle_rad', value=[1.6, 1.6]), 'tilt.max_angle_rad'),
        (Parameter('translation.cutoff_rad_s', value=[0.0, 2.5, 4.0]), '> 0 on every axis'),
        (Parameter('washout_position', value=[float('nan'), 0.0, 0.0]), 'finite'),
        (Parameter('cabin.platform_centre_m', value=[1.0, 0.0, 0.0]), 'read-only'),
        (Parameter('washout_position', value='forward'), 'type'),
    ]
    for parameter, reason in cases:
        res = ros.set_parameters(name, [parameter])
        assert not res[0].successful, parameter.name
        assert reason in res[0].reason, res[0].reason
    assert node.get_parameter('washout_position').value == [0.0, 0.0, 0.0]
    assert node.get_parameter('tilt.max_angle_rad').value == [0.2618, 0.2618]
    ros.feed(pub, msgs[150:], lambda: node.samples)
    assert ros.spin_until(lambda: len(poses) == len(msgs))
    ref = WashoutFilter(WashoutParameters(), [0.0, 0.0, 0.0]).run(stamps, f, w)
    assert_allclose(np.array([_pose_of(m) for m in poses]), ref.pose, rtol=0, atol=1e-12)


def test_filter_parameters_crossfade_to_the_new_filter(ros):
    node = _washout_node(ros)
    poses = ros.collect(PoseStamped, 'platform/pose')
    pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
    ros.wait_matched(pub, [])
    stamps = (np.arange(600) * 10_000_000 + 10**9).astype(np.int64)
    f = np.tile([1.5, 0.0, G], (stamps.size, 1))        # sustained surge: tilt builds up
    w = np.zeros((stamps.size, 3))
    msgs = [_imu(s, a, b) for s, a, b in zip(stamps, f, w)]
    k = 200
    ros.feed(pub, msgs[:k], lambda: node.samples)
    res = ros.set_parameters(node.get_fully_qualified_name(),
                             [Parameter('translation.scale', value=[0.3, 0.3, 0.3])])
    assert res[0].successful, res[0].reason
    ros.feed(pub, msgs[k:], lambda: node.samples)
    assert ros.spin_until(lambda: len(poses) == len(msgs))
    got = np.array([_pose_of(m) for m in poses])
    # no step at the change: the pitch moves at most at the tilt rate limit of each filter
    # plus that of the blend, which the fade keeps under the limit too
    limit = WashoutParameters().tilt_max_rate_rad_s[0] * 0.01      # rad per sample
    tilt_step = np.abs(np.diff(got[:, 4]))
    assert tilt_step[:k - 1].max() <= 1.01 * limit
    assert tilt_step[k - 2:].max() <= 2.01 * limit
    # after the fade the output is the new filter started at sample k
    new = WashoutParameters().replace(translation_scale=np.full(3, 0.3))
    ref = WashoutFilter(new, [0.0, 0.0, 0.0]).run(stamps[k:], f[k:], w[k:])
    # (1e-12: the pose travels as a quaternion, whose round trip costs a few 1e-17 rad)
    end = np.nonzero(np.abs(got[k:] - ref.pose).max(axis=1) > 1e-12)[0].max() + 1
    gap = np.abs(ref.pose[0, 3:] - got[k, 3:]).max()      # what the fade hands over
    stretched = 1.5 * gap / WashoutParameters().tilt_max_rate_rad_s[0] / 0.01
    assert stretched > 100                                # longer than the 1 s ramp
    assert abs(end - stretched) <= 1.0
    assert_allclose(got[k + end:], ref.pose[end:], rtol=0, atol=1e-12)
    # and a fresh filter would have dropped the tilt at once (the step the fade avoids)
    assert abs(ref.pose[0, 4] - got[k - 1, 4]) > 20 * limit


def test_inverse_kinematics_node_stays_within_limits(ros):
    node = ros.add(InverseKinematicsNode(context=ros.context, parameter_overrides=[
        Parameter('rate_hz', value=100.0), Parameter('markers_rate_hz', value=50.0),
        Parameter('diagnostics_period_s', value=0.2)]))
    joints = ros.collect(JointState, 'platform/joint_states')
    diags = ros.collect(DiagnosticArray, 'diagnostics')
    markers = ros.collect(MarkerArray, 'platform/markers')
    pub = ros.helper.create_publisher(PoseStamped, 'platform/pose', DEEP)
    ros.wait_matched(pub, [])
    n = 150
    t = np.arange(n) * 0.01
    poses = np.zeros((n, 6))
    poses[:, 0] = 0.6 * np.sin(2.0 * t)        # beyond the +-0.4 m surge workspace
    poses[:, 4] = 0.1 * np.sin(3.0 * t)
    stamps = (np.rint(t * 1e9) + 10**9).astype(np.int64)
    msgs = [_pose_msg(s, q) for s, q in zip(stamps, poses)]
    bad = _pose_msg(int(stamps[50]) + 1, [float('nan')] * 6)
    ros.feed(pub, msgs[:51], lambda: node.samples)
    pub.publish(bad)
    ros.feed(pub, msgs[51:], lambda: node.samples + node._drops.total)
    assert ros.spin_until(lambda: len(joints) == n)
    g = PlatformGeometry.default()
    lengths = np.array([m.position for m in joints])
    rates = np.array([m.velocity for m in joints])
    assert all(list(m.name) == list(LEG_NAMES) for m in joints)
    assert lengths.min() >= g.min_length_m and lengths.max() <= g.max_length_m
    assert np.abs(rates).max() <= g.max_rate_m_s
    # the scipy-made quaternions turn into the same poses; the limiter's result equals the
    # offline limiter on them
    q_in = np.array([cv.pose_to_array(m)[1] for m in msgs])
    assert_allclose(q_in, poses, atol=1e-14)
    ref = PoseLimiter(g).run(q_in, np.r_[0.01, np.diff(t)])
    assert_allclose(lengths, ref.lengths_m, rtol=0, atol=1e-12)
    assert_allclose(rates, ref.rates_m_s, rtol=0, atol=1e-9)
    assert (ref.report[:, 0] < 1.0).any()            # the test did reach the limits
    # a report published after the samples (one published before them says all is well)

    def values():
        return [v for m in diags for st in m.status for v in st.values]

    assert ros.spin_until(lambda: markers and any(
        v.key == 'cut_translation' and int(v.value) > 0 for v in values()))
    levels = [st.level for m in diags for st in m.status]
    assert max(levels) >= DiagnosticStatus.WARN
    assert any(v.key == 'dropped_not_finite' and v.value == '1' for v in values())
    legs = markers[-1].markers[2]
    assert len(markers[-1].markers) == 3 and len(legs.points) == 12 and len(legs.colors) == 12


def test_sensation_evaluator_node_equals_offline_perception(ros):
    heads = {'driver': [0.3, 0.4, 0.8], 'gunner': [-0.5, -0.2, 1.1]}
    params = [Parameter('occupants.names', value=list(heads)),
              Parameter('cabin.platform_centre_m', value=[0.5, 0.0, -0.2]),
              Parameter('block_duration_s', value=0.03),
              Parameter('fidelity_period_s', value=0.2)]
    for name, head in heads.items():
        params += [Parameter(f'occupants.{name}.role', value=name),
                   Parameter(f'occupants.{name}.head_position_m', value=head)]
    node = ros.add(SensationEvaluatorNode(context=ros.context, parameter_overrides=params))
    sim = ros.collect(Imu, 'sensation/gunner/simulator')
    veh = ros.collect(Imu, 'sensation/driver/vehicle')
    fid = ros.collect(DiagnosticArray, 'sensation/fidelity')
    imu_pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
    js_pub = ros.helper.create_publisher(JointState, 'platform/joint_states', DEEP)
    ros.wait_matched(imu_pub, [])
    ros.wait_matched(js_pub, [])
    g = PlatformGeometry.default()
    sc = make_scenario('fig6', 100.0, 3.0)
    n = sc.t.size
    stamps = (np.rint(sc.t * 1e9) + 10**9).astype(np.int64)
    poses = WashoutFilter(WashoutParameters(), [0.5, 0.0, -0.2]).run(
        stamps, sc.specific_force, sc.angular_velocity).pose
    lengths = leg_lengths(g, poses)
    for k in range(n):
        imu_pub.publish(_imu(stamps[k], sc.specific_force[k], sc.angular_velocity[k]))
        js = JointState()
        cv.set_stamp(js.header.stamp, int(stamps[k]))
        js.name = list(LEG_NAMES)
        js.position = [float(v) for v in lengths[k]]
        before = len(node._block) + node.samples
        js_pub.publish(js)
        assert ros.spin_until(lambda: len(node._block) + node.samples > before)
    assert ros.spin_until(lambda: len(sim) == n and len(veh) == n)
    # offline: the same forward kinematics (warm-started) and the same perception object
    q = np.zeros(6)
    fk = []
    for row in lengths:
        q = forward_kinematics(g, row, q)
        fk.append(q)
    assert_allclose(fk, poses, atol=1e-8)
    occupants = [Occupant(name, name, head) for name, head in heads.items()]
    ref = Perception(occupants, [0.5, 0.0, -0.2]).run(stamps, sc.specific_force,
                                                       sc.angular_velocity, np.array(fk))
    got_sim = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                         m.linear_acceleration.z] for m in sim])
    got_veh = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                        for m in veh])
    assert_array_equal([cv.stamp_to_ns(m.header.stamp) for m in sim], stamps)
    assert_allclose(got_sim, ref.perceived['gunner'][2], rtol=0, atol=1e-12)
    assert_allclose(got_veh, ref.perceived['driver'][1], rtol=0, atol=1e-12)
    assert sim[0].header.frame_id == 'gunner_head'
    assert ros.spin_until(lambda: any(st.name.endswith('gunner fidelity')
                                      and any(v.key == 'samples' and v.value == str(n)
                                              for v in st.values)
                                      for m in fid for st in m.status))


def test_start_up_values_get_the_same_checks_as_a_set(ros):
    with pytest.raises(ConfigError, match=r'translation.scale = \[5.0, 0.6, 0.6\] is outside'):
        WashoutFilterNode(context=ros.context, parameter_overrides=[
            Parameter('translation.scale', value=[5.0, 0.6, 0.6])])
    with pytest.raises(ConfigError, match='neutral pose is not strictly inside'):
        InverseKinematicsNode(context=ros.context, parameter_overrides=[
            Parameter('platform.min_length_m', value=1.5)])


@pytest.mark.parametrize('module', ['graph', 'washout_filter', 'inverse_kinematics',
                                    'sensation_evaluator', 'vehicle_model', 'recorder'])
@pytest.mark.parametrize('flag', [['--help'], ['-h'], ['--ros-args', '-p', 'a:=1', '--help']])
def test_help_explains_and_does_not_start_the_node(module, flag, capsys):
    import importlib
    mod = importlib.import_module(f'washout_ros.nodes.{module}')
    assert mod.main([module] + flag) == 0
    out = capsys.readouterr().out
    assert out.startswith(f'usage: ros2 run washout_ros {module} ')
    assert mod.__doc__.strip().splitlines()[0] in out
    assert not rclpy.ok()       # nothing was initialised, so nothing ran


def test_sensation_evaluator_waits_for_the_vehicle_sample_of_its_joint_state(ros):
    # The two topics have no order between them: a joint state that comes before the vehicle
    # sample of its stamp must wait for it, not take the previous one.
    node = ros.add(SensationEvaluatorNode(context=ros.context, parameter_overrides=[
        Parameter('block_duration_s', value=5.0)]))          # blocks run when the test says
    neutral = [float(v) for v in PlatformGeometry.default().neutral_lengths_m]

    def imu(k, fx):
        return serialize_message(_imu(10**9 + k * 10_000_000, [fx, 0.0, 9.80665], [0.0] * 3))

    def joints(k):
        js = JointState()
        cv.set_stamp(js.header.stamp, 10**9 + k * 10_000_000)
        js.name = list(LEG_NAMES)
        js.position = neutral
        return serialize_message(js)

    node._on_imu(imu(0, 0.0))
    node._on_joints(joints(0))
    node._on_joints(joints(1))                  # before its vehicle sample
    assert (len(node._block), node.pending) == (1, 2)
    node._on_imu(imu(1, 1.0))
    assert [b[1][0] for b in node._block] == [0.0, 1.0]      # its own sample, f_x = 1
    # measured lengths with stamps of their own (between vehicle samples): the latest before
    node._on_joints(serialize_message(_joint_state_at(10**9 + 15_000_000, neutral)))
    node._on_imu(imu(2, 2.0))
    assert [b[1][0] for b in node._block] == [0.0, 1.0, 1.0]
    # a stalled vehicle stream: a waiting joint state is paired with the latest vehicle sample
    # once it is vehicle_buffer_s older than the newest joint state
    node._on_joints(joints(3))
    assert node.pending == 4
    later = 3 + int(node._buffer_ns // 10_000_000) + 1
    node._on_joints(joints(later))
    assert [b[1][0] for b in node._block] == [0.0, 1.0, 1.0, 2.0] and node.pending == 5
    node.finish()                               # the end of the stream: everything is paired
    assert node.pending == 0 and node.samples == 5


def _joint_state_at(stamp_ns, lengths):
    js = JointState()
    cv.set_stamp(js.header.stamp, stamp_ns)
    js.name = list(LEG_NAMES)
    js.position = list(lengths)
    return js


def _surge_sine(n):
    """``n`` samples at 100 Hz from 1 s: stamps (ns) and a 0.5 Hz, 1 m/s^2 surge with
    gravity."""
    stamps = (np.arange(n) * 10_000_000 + 10**9).astype(np.int64)
    t = (stamps - stamps[0]) * 1e-9
    f = np.tile([0.0, 0.0, G], (stamps.size, 1))
    f[:, 0] = 1.0 * np.sin(2 * np.pi * 0.5 * t)
    return stamps, f


def test_switching_to_mpc_at_runtime_crossfades_and_then_runs_the_offline_mpc(ros):
    from washout_ros.core.chain import make_cueing, SimulatorConfig
    from washout_ros.core.mpc import MpcParameters
    # no solve budget: the result must not depend on the machine's load
    node = _washout_node(ros, [Parameter('mpc.budget_s', value=0.0)])
    poses = ros.collect(PoseStamped, 'platform/pose')
    pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
    ros.wait_matched(pub, [])
    stamps, f = _surge_sine(400)
    w = np.zeros((stamps.size, 3))
    msgs = [_imu(s, a, b) for s, a, b in zip(stamps, f, w)]
    k = 100
    ros.feed(pub, msgs[:k], lambda: node.samples)
    res = ros.set_parameters(node.get_fully_qualified_name(),
                             [Parameter('method', value='mpc')])
    assert res[0].successful, res[0].reason
    ros.feed(pub, msgs[k:], lambda: node.samples)
    assert ros.spin_until(lambda: len(poses) == len(msgs))
    got = np.array([_pose_of(m) for m in poses])
    # no jump at the switch: every step within what the two methods do per sample
    classical = WashoutFilter(WashoutParameters(), [0.0, 0.0, 0.0]).run(stamps, f, w).pose
    config = SimulatorConfig(mpc=MpcParameters(budget_s=0.0))
    mpc = make_cueing(config, [0.0, 0.0, 0.0], 'mpc').run(stamps[k:], f[k:], w[k:]).pose
    biggest = max(np.abs(np.diff(classical, axis=0)).max(), np.abs(np.diff(mpc, axis=0)).max())
    assert np.abs(np.diff(got, axis=0)).max() <= 2.0 * biggest
    # after the 1 s fade the output is the offline MPC started at sample k
    assert_allclose(got[k + 110:], mpc[110:], rtol=0, atol=1e-9)
    assert abs(got[k, 0] - mpc[0, 0]) > 1e-3          # it did fade: not the MPC at once


def test_mpc_solves_past_their_budget_fall_back_and_show_on_diagnostics(ros):
    # a budget of a microsecond: every solve runs past it (OSQP's time limit), so every control
    # period falls back; the platform keeps moving without a jump and the node says so
    node = _washout_node(ros, [Parameter('method', value='mpc'),
                               Parameter('mpc.budget_s', value=1e-6),
                               Parameter('diagnostics_period_s', value=0.2)])
    poses = ros.collect(PoseStamped, 'platform/pose')
    diags = ros.collect(DiagnosticArray, 'diagnostics')
    pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
    ros.wait_matched(pub, [])
    stamps, f = _surge_sine(100)
    msgs = [_imu(s, a, (0.0, 0.0, 0.0)) for s, a in zip(stamps, f)]
    ros.feed(pub, msgs, lambda: node.samples)
    assert ros.spin_until(lambda: len(poses) == len(msgs))
    got = np.array([_pose_of(m) for m in poses])
    assert np.all(np.isfinite(got)) and np.abs(np.diff(got, axis=0)).max() < 1e-3
    # the counts of a report made after the last sample: one made while the samples were
    # still coming in (a loaded machine takes longer than the 0.2 s period over them) counts
    # only part of the fallbacks (seen: 20); a report warns of the fallbacks new since the
    # one before
    assert ros.spin_until(lambda: int((_diag_values(diags, 'washout') or (0, '', {
        'samples': 0}))[2]['samples']) == len(msgs))
    values = _diag_values(diags, 'washout')[2]
    reports = [_diag_values([m], 'washout') for m in diags]
    warned = [r for r in reports if r is not None and r[0] == DiagnosticStatus.WARN]
    assert warned and all('MPC solves fell back' in r[1] for r in warned)
    # most of the 50 solves (one per 20 ms): a solve that OSQP finds converged at a
    # termination check returns before it looks at the clock (seen: 38 to 49)
    assert int(values['mpc_fallbacks_over_budget']) >= 25
    assert values['method'] == 'mpc'
