"""Safety envelope (issue 7, live half): bad input never moves the platform outside its limits.

- core, property-based (hypothesis): :class:`PoseLimiter` keeps every length in
  ``[l_min, l_max]`` and every length step within ``max_rate * dt`` for any input (NaN, Inf,
  1e6-sized poses, zero/negative/NaN/minutes-long intervals), and its lengths are those of its
  pose by an independent (scipy) inverse kinematics; :class:`WashoutFilter` gives finite output
  or a clean :class:`InputError` for absurd, repeated, backward and jumping samples;
  :class:`FaultMonitor` and :class:`NeutralFade` against their definitions;
- anti-windup: heave and surge saturated for seconds, released: no lurch (rates within the
  limit), no pumping (each leg moves monotonically from its saturated length to the command's,
  then equals the command bit for bit);
- nodes in one process with their own Context: a fuzzed stream (NaN/Inf, 1e6 m/s^2, stamps
  repeating, going back, jumping by minutes, bursts, drops, a publisher that goes away and comes
  back) through washout_filter, inverse_kinematics and sensation_evaluator, and hypothesis
  pose streams into a running inverse_kinematics: no NaN/Inf
  published, joint states within limits and rates against their stamps, every node still
  answering afterwards; faults (timeout, gap, invalid run) fade to neutral along the documented
  raised cosine and show as ERROR on ``diagnostics``; the command fades back in smoothly;
- parameters: invalid values rejected with a reason while the node runs on; atomic sets all or
  nothing; a geometry with an unreachable neutral refused at start-up;
- cross-process: ``bench/soak.py`` for a few seconds on the four-process graph.
"""

import math
import os
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
from numpy.testing import assert_allclose
import pytest
import rclpy
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Imu, JointState

from washout_ros import conversions as cv
from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.platform import PlatformGeometry, PoseLimiter
from washout_ros.core.safety import DROP, FAULT, FaultMonitor, NeutralFade, OK, raised_cosine
from washout_ros.core.washout import STANDARD_GRAVITY, WashoutFilter
from washout_ros.nodes.inverse_kinematics import FADE, FOLLOW, InverseKinematicsNode
from washout_ros.nodes.processes import unique_domain_id
from washout_ros.nodes.sensation_evaluator import SensationEvaluatorNode
from washout_ros.nodes.washout_filter import WashoutFilterNode

G = STANDARD_GRAVITY
GEOM = PlatformGeometry.default()
LMIN, LMAX, RMAX = GEOM.min_length_m, GEOM.max_length_m, GEOM.max_rate_m_s
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                  reliability=ReliabilityPolicy.RELIABLE)
HERE = os.path.dirname(os.path.abspath(__file__))


def ik_lengths(poses):
    """Independent inverse kinematics (scipy rotations): (N, 6) poses -> (N, 6) lengths."""
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    r = Rotation.from_euler('ZYX', q[:, [5, 4, 3]]).as_matrix()          # (N, 3, 3)
    p = q[:, :3] + np.array([0.0, 0.0, GEOM.neutral_height_m])
    legs = p[:, None, :] + np.einsum('nij,kj->nki', r, GEOM.platform_joints_m) \
        - GEOM.base_joints_m[None]
    return np.linalg.norm(legs, axis=-1)


def assert_length_steps_within_rate(lengths, dt_s):
    """``|l[k] - l[k-1]| <= max_rate * dt[k]`` (rounding of the difference allowed)."""
    step = np.abs(np.diff(lengths, axis=0))
    bound = RMAX * np.asarray(dt_s)[:, None]
    assert np.all(step <= bound * (1 + 1e-12) + 1e-15), float(np.max(step - bound))


# ------------------------------------------------------------------------------------------
# core: PoseLimiter
# ------------------------------------------------------------------------------------------

_absurd = st.sampled_from([math.nan, math.inf, -math.inf, 1e6, -1e6, 1e300, 0.0])
_component = st.one_of(st.floats(-0.5, 0.5), st.floats(-5.0, 5.0), _absurd)
_interval = st.one_of(st.sampled_from([1e-3, 1e-2]), st.floats(1e-9, 1.0),
                      st.sampled_from([0.0, -1e-3, math.nan, math.inf, 600.0]))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.lists(_component, min_size=6, max_size=6), _interval),
                min_size=1, max_size=40))
def test_limiter_never_leaves_the_limits_whatever_it_is_given(samples):
    limiter = PoseLimiter(GEOM)
    prev = GEOM.neutral_lengths_m.copy()
    for pose, dt in samples:
        out = limiter.step(pose, dt)
        assert np.all(np.isfinite(out.pose)) and np.all(np.isfinite(out.rates_m_s))
        lengths = out.lengths_m
        assert np.all(lengths >= LMIN) and np.all(lengths <= LMAX)
        assert np.all(np.abs(out.rates_m_s) <= RMAX)
        usable = math.isfinite(dt) and dt > 0 and all(math.isfinite(v) for v in pose)
        if usable:
            assert np.all(np.abs(lengths - prev) <= RMAX * dt * (1 + 1e-12) + 1e-15)
        else:                                        # NaN input or unusable interval: hold
            assert np.array_equal(lengths, prev) and not np.any(out.rates_m_s)
            assert out.report[3] == 1.0
        # the reported lengths are those of the reported pose
        assert_allclose(lengths, ik_lengths(out.pose)[0], rtol=0, atol=1e-12)
        prev = lengths.copy()


# ------------------------------------------------------------------------------------------
# core: WashoutFilter
# ------------------------------------------------------------------------------------------

_signal = st.one_of(st.floats(-20.0, 20.0), st.sampled_from([1e6, -1e6, 1e3, math.nan,
                                                             math.inf]))
_gap_ns = st.one_of(st.sampled_from([1_000_000, 1_000_000, 0, -1_000_000, 120 * 10**9,
                                     -120 * 10**9]), st.integers(1, 50_000_000))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(_gap_ns, st.lists(_signal, min_size=6, max_size=6)),
                min_size=1, max_size=40))
def test_washout_filter_is_finite_or_rejects_cleanly(samples):
    filt = WashoutFilter()
    stamp = 10**12
    last = None
    for gap_ns, v in samples:
        stamp += gap_ns
        f, w = v[:3], v[3:]
        bad_value = not all(math.isfinite(x) for x in v)
        bad_stamp = last is not None and stamp <= last
        if bad_value or bad_stamp:
            with pytest.raises(InputError):
                filt.step(stamp, f, w)
            continue
        row = filt.step(stamp, f, w)
        assert np.all(np.isfinite(row)), (stamp, f, w, row)
        # the tilt never leaves its limit, whatever the input
        assert np.all(np.abs(row[21:23]) <= np.max(filt.params.tilt_max_angle_rad) + 1e-12)
        last = stamp


# ------------------------------------------------------------------------------------------
# core: fault monitor and fade
# ------------------------------------------------------------------------------------------

def test_fade_is_the_documented_raised_cosine():
    q0 = np.array([0.3, -0.2, 0.1, 0.05, -0.1, 0.2])
    T = 2 * 10**9
    fade = NeutralFade(q0, T)
    t = np.linspace(0, T, 2001)
    poses = np.array([fade.value(int(k)) for k in t])
    assert_allclose(poses, np.outer(0.5 * (1 + np.cos(np.pi * t / T)), q0), atol=1e-15)
    assert np.array_equal(poses[0], q0) and not np.any(poses[-1])
    assert not np.any(fade.value(3 * T)) and fade.done(T) and not fade.done(T - 1)
    ln = GEOM.neutral_lengths_m
    to_lengths = NeutralFade(ln + 0.1, T, ln)
    assert np.array_equal(to_lengths.value(0), ln + 0.1) and np.array_equal(
        to_lengths.value(T), ln)
    # monotone toward neutral in every coordinate, zero slope at both ends, peak rate pi q0/2T
    assert np.all(np.diff(np.abs(poses), axis=0) <= 0)
    rate = np.abs(np.diff(poses, axis=0)) / (np.diff(t)[:, None] * 1e-9)
    assert_allclose(rate.max(axis=0), fade.peak_rate(), rtol=1e-5)
    peak = fade.peak_rate()
    assert np.all(rate[0] < 1e-2 * peak) and np.all(rate[-1] < 1e-2 * peak)
    assert raised_cosine(-1.0) == 0.0 and raised_cosine(2.0) == 1.0
    assert math.isclose(raised_cosine(0.5), 0.5)
    with pytest.raises(ConfigError):
        NeutralFade([math.nan] * 6, T)
    with pytest.raises(ConfigError):
        NeutralFade(q0, 0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.one_of(st.integers(-3, 3), st.sampled_from([10**11, -10**11])),
                          st.booleans()), max_size=60))
def test_fault_monitor_follows_its_definition(events):
    gap, k_invalid = 10, 3
    mon = FaultMonitor(input_timeout_ns=100, max_gap_ns=gap, max_invalid=k_invalid)
    stamp, last_valid, run = 0, None, 0
    for step, valid in events:
        stamp += step
        verdict = mon.sample(stamp, valid, clock_ns=0)
        if valid and last_valid is not None and abs(stamp - last_valid) > gap:
            assert verdict == FAULT and mon.reason == 'gap'
            last_valid, run = stamp, 0
            continue
        if valid and (last_valid is None or stamp > last_valid):
            assert verdict == OK
            last_valid, run = stamp, 0
            continue
        run += 1
        if run == k_invalid:
            assert verdict == FAULT and mon.reason == 'invalid'
            run = 0
        else:
            assert verdict == DROP
    assert mon.last_stamp_ns == last_valid


def test_fault_monitor_timeout_only_after_input_and_once_per_silence():
    mon = FaultMonitor(100, 10, 3)
    assert not mon.timed_out(10**9)                   # no input yet: nothing to time out
    assert mon.sample(5, True, clock_ns=1000) == OK
    assert not mon.timed_out(1100)
    assert mon.timed_out(1101) and mon.reason == 'timeout'
    assert not mon.timed_out(5000)                   # one fault per silence
    assert mon.sample(6, True, clock_ns=6000) == OK and mon.timed_out(6101)
    with pytest.raises(ConfigError):
        FaultMonitor(0, 10, 3)


# ------------------------------------------------------------------------------------------
# anti-windup
# ------------------------------------------------------------------------------------------

def _check_release(lengths, command_lengths, k_release, dt_s):
    """After the release at ``k_release``: each leg moves monotonically from its saturated
    length to the command's, without passing it, and then equals it bit for bit."""
    target = command_lengths[-1]
    after = lengths[k_release - 1:]
    start = after[0]
    lo, hi = np.minimum(start, target), np.maximum(start, target)
    assert np.all(after >= lo - 1e-12) and np.all(after <= hi + 1e-12)          # no overshoot
    d = np.diff(after, axis=0) * np.sign(target - start)
    assert np.all(d >= -1e-12)                                                   # no pumping
    # caught up within the time the rate limit needs (plus a sample)
    k_catch = k_release + int(np.max(np.abs(target - start)) / (RMAX * dt_s)) + 2
    assert np.array_equal(lengths[k_catch:], command_lengths[k_catch:])


@pytest.mark.parametrize('axis, far', [(2, 3.0), (2, -3.0), (0, 2.0)])
def test_saturated_heave_or_surge_released_without_lurch_or_pumping(axis, far):
    dt = 1e-3
    n_sat, n_after = 4000, 3000                       # 4 s far outside the workspace, then 3 s
    inside = 0.05 * np.sign(far)
    cmd = np.zeros((n_sat + n_after, 6))
    cmd[:n_sat, axis] = far
    cmd[n_sat:, axis] = inside
    out = PoseLimiter(GEOM).run(cmd, np.full(len(cmd), dt))
    lengths = np.vstack([GEOM.neutral_lengths_m, out.lengths_m])
    assert_length_steps_within_rate(lengths, np.full(len(cmd), dt))
    assert np.all(out.lengths_m >= LMIN) and np.all(out.lengths_m <= LMAX)
    # saturated: some leg held at a limit
    sat = out.lengths_m[n_sat - 1]
    assert np.isclose(sat.max(), LMAX, atol=1e-9) or np.isclose(sat.min(), LMIN, atol=1e-9)
    _check_release(out.lengths_m, ik_lengths(cmd), n_sat, dt)


def test_washout_chain_saturated_for_seconds_has_no_windup():
    """The filters run before the limits, with no feedback from them, so they cannot wind up:
    a surge specific force that drives the command far beyond the workspace for seconds, then
    stops, gives a limited output that equals the unlimited command as soon as the command is
    back inside and the rate limit has caught up, and never overshoots it on the way."""
    dt_ns = 1_000_000
    n = 12000
    stamps = 10**9 + np.arange(n, dtype=np.int64) * dt_ns
    f = np.tile([0.0, 0.0, G], (n, 1))
    f[1000:2000, 0] = 60.0                            # a 1 s, 6 g surge kick
    w = np.zeros((n, 3))
    filt = WashoutFilter()
    cmd = filt.run(stamps, f, w).pose
    # the command leaves the workspace for seconds (the surge workspace is about +-0.4 m)
    outside = np.abs(cmd[:, 0]) > 0.45
    assert outside.sum() * dt_ns * 1e-9 > 2.0
    out = PoseLimiter(GEOM).run(cmd, np.full(n, dt_ns * 1e-9))
    assert np.all(out.lengths_m >= LMIN) and np.all(out.lengths_m <= LMAX)
    lengths = np.vstack([GEOM.neutral_lengths_m, out.lengths_m])
    assert_length_steps_within_rate(lengths, np.full(n, 1e-3))
    # after the last saturated sample the output converges onto the command and then is it
    k_last = int(np.nonzero(out.report[:, 0] < 1.0)[0][-1])
    cmd_l = ik_lengths(cmd)
    gap = np.abs(out.lengths_m - cmd_l).max(axis=1)
    k_equal = k_last + int(gap[k_last] / (RMAX * 1e-3)) + 200
    assert k_equal < n - 1000
    assert np.all(gap[k_equal:] < 1e-12)
    # no pumping: after the release the output's distance from the command only shrinks
    # (up to the command's own motion per sample)
    own = np.abs(np.diff(cmd_l, axis=0)).max(axis=1)
    assert np.all(np.diff(gap[k_last:k_equal]) <= own[k_last:k_equal - 1] + 1e-12)


# ------------------------------------------------------------------------------------------
# nodes, in one process
# ------------------------------------------------------------------------------------------

class Harness:
    def __init__(self, salt):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=unique_domain_id(salt))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.helper = rclpy.create_node('safety_test', context=self.context)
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
            self.executor.spin_once(timeout_sec=0.005)
        return True

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def close(self):
        self.executor.shutdown()
        for n in self.nodes + [self.helper]:
            n.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def ros(request):
    h = Harness(31 + len(request.node.name) % 50)
    yield h
    h.close()


def _imu(stamp_ns, f, w):
    m = Imu()
    m.header.frame_id = 'base_link'
    cv.set_stamp(m.header.stamp, int(stamp_ns))
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = map(float, f)
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, w)
    return m


def _pose(stamp_ns, pose):
    m = PoseStamped()
    m.header.frame_id = 'platform_neutral'
    cv.set_stamp(m.header.stamp, int(stamp_ns))
    m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, pose[:3])
    if all(math.isfinite(a) for a in pose[3:]):
        q = cv.euler_to_quaternion(*pose[3:])
    else:                            # a non-finite angle: a non-finite quaternion
        q = (math.nan, 0.0, 0.0, 1.0)
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = \
        map(float, q)
    return m


def _joint_arrays(msgs):
    stamps = np.array([cv.stamp_to_ns(m.header.stamp) for m in msgs], dtype=np.int64)
    return stamps, np.array([m.position for m in msgs]), np.array([m.velocity for m in msgs])


def assert_joint_stream_safe(msgs):
    """Finite, within the length limits, stamps strictly increasing, and each length step
    within ``max_rate`` times its stamp interval."""
    stamps, lengths, rates = _joint_arrays(msgs)
    assert np.all(np.isfinite(lengths)) and np.all(np.isfinite(rates))
    assert lengths.min() >= LMIN and lengths.max() <= LMAX
    assert np.abs(rates).max() <= RMAX
    assert np.all(np.diff(stamps) > 0), 'joint state stamps not strictly increasing'
    assert_length_steps_within_rate(lengths, np.diff(stamps) * 1e-9)


def _status(msgs, suffix):
    out = []
    for m in msgs:
        for s in m.status:
            if s.name.endswith(suffix):
                out.append((s.level, s.message, {v.key: v.value for v in s.values}))
    return out


def _fuzz_stream(rng, t0_ns, n):
    """A fuzzed vehicle/imu mix: (stamp_ns, f, w, in_burst) with every kind of bad input."""
    out = []
    stamp = t0_ns
    k = 0
    while k < n:
        kind = rng.choice(['ok'] * 30 + ['nan', 'inf', 'huge', 'repeat', 'back', 'jump',
                                         'jump_back', 'burst', 'drop'])
        f = [rng.normal(0, 2), rng.normal(0, 2), G + rng.normal(0, 1)]
        w = list(rng.normal(0, 0.3, 3))
        if kind == 'nan':
            f[rng.integers(3)] = math.nan
        elif kind == 'inf':
            w[rng.integers(3)] = -math.inf
        elif kind == 'huge':
            f = list(rng.choice([-1e6, 1e6], 3))
        if kind == 'repeat':
            pass
        elif kind == 'back':
            stamp -= int(rng.integers(1, 50)) * 1_000_000
        elif kind == 'jump':
            stamp += int(rng.integers(60, 300)) * 10**9
        elif kind == 'jump_back':
            stamp -= int(rng.integers(60, 300)) * 10**9
        elif kind == 'drop':
            stamp += int(rng.integers(2, 400)) * 1_000_000
        else:
            stamp += 1_000_000
        if kind == 'burst':
            for _ in range(int(rng.integers(5, 40))):
                out.append((stamp, f, w, True))
                stamp += 1_000_000
                k += 1
        else:
            out.append((stamp, f, w, False))
            k += 1
    return out


def test_graph_survives_a_fuzzed_stream(ros):
    wf = ros.add(WashoutFilterNode(context=ros.context, parameter_overrides=[
        Parameter('diagnostics_period_s', value=0.2)]))
    ik = ros.add(InverseKinematicsNode(context=ros.context, parameter_overrides=[
        Parameter('rate_hz', value=1000.0), Parameter('markers_rate_hz', value=0.0),
        Parameter('diagnostics_period_s', value=0.2), Parameter('input_timeout_s', value=0.3),
        Parameter('fault_fade_s', value=0.3)]))
    se = ros.add(SensationEvaluatorNode(context=ros.context, parameter_overrides=[
        Parameter('fidelity_period_s', value=0.2)]))
    joints = ros.collect(JointState, 'platform/joint_states')
    poses = ros.collect(PoseStamped, 'platform/pose')
    twists = ros.collect(TwistStamped, 'platform/twist')
    sens = ros.collect(Imu, 'sensation/driver/simulator')
    diags = ros.collect(DiagnosticArray, 'diagnostics')
    pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
    assert ros.spin_until(lambda: pub.get_subscription_count() >= 2)
    rng = np.random.default_rng(7)
    t0 = 10**15
    stream = _fuzz_stream(rng, t0, 700)
    def taken():
        return wf.samples + wf._drops.total

    for i, (stamp, f, w, in_burst) in enumerate(stream):
        before = taken()
        pub.publish(_imu(stamp, f, w))
        if not in_burst:             # bursts arrive all at once (and may overflow a queue)
            ros.spin_until(lambda: taken() > before, 0.05)
        if i == 350:
            # clean input until the graph follows again, then the publisher goes away for
            # longer than the timeout and comes back
            # (the deadline only guards against a hang: each sample is spun until the filter
            # took it, so a loaded machine takes longer but does not lose samples)
            stamp = max(s for s, *_ in stream[:i + 1]) + 10**9
            deadline = time.monotonic() + 60.0
            while ik.state != FOLLOW and time.monotonic() < deadline:
                stamp += 1_000_000
                before = taken()
                pub.publish(_imu(stamp, [0.5, 0.0, G], [0.0, 0.0, 0.0]))
                ros.spin_until(lambda: taken() > before, 0.05)
                ros.spin_until(lambda: False, 0.001)
            assert ik.state == FOLLOW
            ros.helper.destroy_publisher(pub)
            ros.spin_for(0.6)
            pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
            assert ros.spin_until(lambda: pub.get_subscription_count() >= 2)
    ros.spin_for(0.5)
    # the nodes still answer: a clean stream comes through end to end
    n_before = len(joints)
    last = max(s for s, *_ in stream)
    for k in range(1, 1200):       # longer than the fade that the jump to it starts
        pub.publish(_imu(last + 10**9 + k * 1_000_000, [0.5, 0.0, G], [0.0, 0.0, 0.1]))
        if k % 5 == 0:
            ros.executor.spin_once(timeout_sec=0)
        if k % 50 == 0:
            ros.spin_for(0.03)
    assert ros.spin_until(lambda: ik.state == FOLLOW and len(joints) > n_before + 100)
    ros.spin_for(0.3)

    assert len(joints) > 250 and len(poses) > 450 and len(sens) > 100, (
        wf.samples, wf._drops.counts, wf.resets, ik.samples, ik._drops.counts, ik.faults)
    assert_joint_stream_safe(joints)
    for m in poses:
        v = [m.pose.position.x, m.pose.position.y, m.pose.position.z, m.pose.orientation.x,
             m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w]
        assert all(math.isfinite(x) for x in v)
    for m in twists:
        assert all(math.isfinite(x) for x in (m.twist.linear.x, m.twist.linear.y,
                                              m.twist.linear.z, m.twist.angular.x,
                                              m.twist.angular.y, m.twist.angular.z))
    for m in sens:
        assert all(math.isfinite(x) for x in (m.linear_acceleration.x, m.linear_acceleration.y,
                                              m.linear_acceleration.z, m.angular_velocity.x,
                                              m.angular_velocity.y, m.angular_velocity.z))
    # the faults happened and were reported; the filter reset on the jumps
    assert ik.faults.get('timeout', 0) >= 1 and ik.faults.get('gap', 0) >= 1
    assert sum(wf.resets.values()) >= 2 and wf._drops.total > 0
    levels = [lv for lv, *_ in _status(diags, 'actuator limits')]
    assert DiagnosticStatus.ERROR in levels
    # every node's parameter service still answers
    for name in ('washout_filter', 'inverse_kinematics', 'sensation_evaluator'):
        client = AsyncParameterClient(ros.helper, name)
        assert client.wait_for_services(timeout_sec=30.0)
        future = client.get_parameters(['platform.max_rate_m_s' if name != 'washout_filter'
                                        else 'washout_position'])
        assert ros.spin_until(future.done)
    assert se.samples > 0


@pytest.fixture(scope='module')
def ik_harness():
    h = Harness(83)
    node = h.add(InverseKinematicsNode(context=h.context, parameter_overrides=[
        Parameter('rate_hz', value=1000.0), Parameter('markers_rate_hz', value=0.0),
        Parameter('fault_fade_s', value=0.05), Parameter('max_invalid_samples', value=5)]))
    joints = h.collect(JointState, 'platform/joint_states')
    pub = h.helper.create_publisher(PoseStamped, 'platform/pose', DEEP)
    assert h.spin_until(lambda: pub.get_subscription_count() > 0)
    yield h, node, joints, pub, {'stamp': 10**13}
    h.close()


_pose_component = st.one_of(st.floats(-1.0, 1.0), st.sampled_from([math.nan, math.inf, 1e6,
                                                                   -1e6]))
_stamp_step = st.one_of(st.just(1_000_000), st.integers(-5_000_000, 5_000_000),
                        st.sampled_from([0, 300 * 10**9, -300 * 10**9]))


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(_stamp_step, st.lists(_pose_component, min_size=6, max_size=6)),
                min_size=1, max_size=60))
def test_inverse_kinematics_node_output_is_safe_for_any_pose_stream(ik_harness, samples):
    """Hypothesis drives the running node: one stream continued over all examples (the
    properties must hold for any concatenation), every message taken before the next."""
    h, node, joints, pub, state = ik_harness
    for step, pose in samples:
        state['stamp'] += step
        before = node.samples + node._drops.total
        pub.publish(_pose(state['stamp'], pose))
        assert h.spin_until(lambda: node.samples + node._drops.total > before)
    h.spin_for(0.01)
    if len(joints) > 1:
        assert_joint_stream_safe(joints)


def _ik(ros, **extra):
    # the input timeout is wall-clock time: long enough that a loaded machine's stall between
    # two published poses is not taken for a fault (at 0.4 s a CI run beside a benchmark
    # faulted on 'timeout' while a test was still feeding poses); a test of the timeout
    # passes its own
    params = {'rate_hz': 100.0, 'markers_rate_hz': 0.0, 'diagnostics_period_s': 0.1,
              'input_timeout_s': 30.0, 'fault_fade_s': 1.0, 'fault_rate_hz': 200.0,
              'max_gap_s': 0.25, 'max_invalid_samples': 10, **extra}
    return ros.add(InverseKinematicsNode(context=ros.context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()]))


def _feed_poses(ros, pub, node, stamps, poses):
    for s, q in zip(stamps, poses):
        before = node.samples + node._drops.total
        pub.publish(_pose(s, q))
        assert ros.spin_until(lambda: node.samples + node._drops.total > before)


# far from neutral, inside the workspace (leg_6 at 1.50 of 1.55 m)
Q_FAR = 0.8 * np.array([0.25, -0.1, 0.08, 0.05, -0.08, 0.15])


@pytest.mark.parametrize('fault', ['timeout', 'gap', 'invalid', 'jump_back'])
def test_fault_fades_to_neutral_and_resumes_smoothly(ros, fault):
    node = _ik(ros, **({'input_timeout_s': 2.0} if fault == 'timeout' else {}))
    joints = ros.collect(JointState, 'platform/joint_states')
    diags = ros.collect(DiagnosticArray, 'diagnostics')
    pub = ros.helper.create_publisher(PoseStamped, 'platform/pose', DEEP)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0)
    # move out to a far (reachable) pose and hold it: 1.2 s at 100 Hz of stamp time
    t0 = 5 * 10**12
    n = 120
    stamps = t0 + np.arange(n) * 10_000_000
    ramp = np.minimum(np.arange(n) / 60.0, 1.0)[:, None] * Q_FAR
    _feed_poses(ros, pub, node, stamps, ramp)
    assert node.state == FOLLOW
    assert ros.spin_until(lambda: len(joints) == n)
    k_fault = len(joints)
    last = int(stamps[-1])
    if fault == 'gap':
        _feed_poses(ros, pub, node, [last + 300 * 10**9], [Q_FAR])
    elif fault == 'jump_back':
        _feed_poses(ros, pub, node, [last - 300 * 10**9], [Q_FAR])
    elif fault == 'invalid':
        _feed_poses(ros, pub, node, [last + 10_000_000] * 10, [[math.nan] * 6] * 10)
    # (timeout: just stop sending)
    assert ros.spin_until(lambda: node.state == FADE)
    # reaches neutral; how fast is checked on the stamps below, not on this (loaded) machine's
    # wall clock
    done = ros.spin_until(lambda: len(joints) > k_fault and np.allclose(
        joints[-1].position, GEOM.neutral_lengths_m, atol=0, rtol=0))
    assert done, 'did not reach neutral'
    ros.spin_for(0.1)                                 # neutral is held (published on)
    k_last = [cv.stamp_to_ns(m.header.stamp) for m in joints].index(last)
    fade_msgs = joints[k_last:]
    assert len(fade_msgs) > 50
    stamps_f, lengths_f, _ = _joint_arrays(fade_msgs)
    # each actuator monotonically to neutral
    ln = GEOM.neutral_lengths_m
    sign = np.sign(ln - lengths_f[0])
    assert np.all(np.diff(lengths_f, axis=0) * sign >= -1e-9)
    assert_allclose(lengths_f[0], ik_lengths(Q_FAR)[0], atol=1e-12)
    # along the documented raised cosine of stamp time (stamps continue at node-clock speed);
    # 1 s is slow enough for the rate limit not to cut it
    elapsed = (stamps_f[1:] - stamps_f[0]) * 1e-9
    w = 0.5 * (1 + np.cos(np.pi * np.minimum(elapsed / 1.0, 1.0)))
    assert_allclose(lengths_f[1:], ln + np.outer(w, lengths_f[0] - ln), rtol=0, atol=1e-9)
    assert np.array_equal(lengths_f[-1], ln)
    # ERROR on diagnostics with the reason
    reason = 'gap' if fault == 'jump_back' else fault
    assert ros.spin_until(lambda: any(
        lv == DiagnosticStatus.ERROR and f'fault ({reason})' in msg
        for lv, msg, _ in _status(diags, 'actuator limits')))
    assert any('holding neutral' in msg for _, msg, _ in _status(diags, 'actuator limits'))

    # input returns (a new time base after a backward jump): the command fades back in
    base = last + 400 * 10**9 if fault != 'jump_back' else last - 300 * 10**9
    base += 10_000_000
    back = base + np.arange(150) * 10_000_000
    _feed_poses(ros, pub, node, back, [Q_FAR] * 150)
    assert node.state == FOLLOW
    ros.spin_for(0.05)
    assert_joint_stream_safe(joints)
    # the sample that jumped to the new time base starts it and is not used itself
    used = 150 if fault == 'jump_back' else 149
    st_r, l_r, _ = _joint_arrays(joints[-used:])
    assert_allclose(l_r[-1], ik_lengths(Q_FAR)[0], atol=1e-12)
    offset = set((st_r - back[-used:]).tolist())
    assert len(offset) == 1 and np.all(st_r > stamps_f[-1])
    # output stamps are the input's, except after a time base that went back: then a
    # constant offset keeps them strictly increasing
    assert (offset.pop() > 0) == (fault == 'jump_back')
    # the command comes back along the raised cosine (weight 0 -> 1 over fault_fade_s)
    w_in = 0.5 * (1 - np.cos(np.pi * np.minimum((back[-used:] - back[-used]) * 1e-9, 1.0)))
    expected = ik_lengths(w_in[:, None] * Q_FAR)
    assert_allclose(l_r, expected, rtol=0, atol=1e-9)
    # the fade-in is smooth: the rate limit never had to cut it
    assert any(lv == DiagnosticStatus.WARN and 'resuming' in msg
               for lv, msg, _ in _status(diags, 'actuator limits'))


def test_washout_filter_resets_after_a_gap_and_resumes_from_neutral(ros):
    node = ros.add(WashoutFilterNode(context=ros.context, parameter_overrides=[
        Parameter('max_gap_s', value=0.25)]))
    poses = ros.collect(PoseStamped, 'platform/pose')
    pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0)

    def feed(stamps, f):
        for s in stamps:
            before = node.samples + node._drops.total + sum(node.resets.values())
            pub.publish(_imu(s, f, [0.0, 0.0, 0.0]))
            assert ros.spin_until(lambda: node.samples + node._drops.total
                                  + sum(node.resets.values()) > before, 2.0)

    t0 = 10**12
    feed(t0 + np.arange(300) * 10_000_000, [3.0, 0.0, G])      # 3 s of sustained surge
    assert ros.spin_until(lambda: len(poses) == node.samples)
    q_before = cv.pose_to_array(poses[-1])[1]
    assert abs(q_before[4]) > 0.05                    # tilted (pitch) and displaced
    for jump in (120 * 10**9, -600 * 10**9):
        assert ros.spin_until(lambda: len(poses) == node.samples)
        k = len(poses)
        start = cv.stamp_to_ns(poses[-1].header.stamp) + jump
        feed(start + np.arange(3) * 10_000_000, [3.0, 0.0, G])
        assert ros.spin_until(lambda: len(poses) >= k + 3)
        # the first sample after the gap starts the filters afresh: at neutral; the tilt
        # then grows at most at the tilt rate limit
        first = cv.pose_to_array(poses[k])[1]
        assert_allclose(first, 0.0, atol=1e-12)
        rate = float(np.max(node._filter.params.tilt_max_rate_rad_s))
        for j in (1, 2):
            q = cv.pose_to_array(poses[k + j])[1]
            assert np.all(np.abs(q[3:5]) <= rate * 0.01 * j + 1e-12)
            assert np.all(np.abs(q[:3]) < 1e-6)
    assert node.resets['gap'] == 2
    # a small step back is only dropped
    assert ros.spin_until(lambda: len(poses) == node.samples)
    drops = node._drops.total
    feed([cv.stamp_to_ns(poses[-1].header.stamp) - 5_000_000], [3.0, 0.0, G])
    assert node._drops.total == drops + 1 and node.resets['gap'] == 2


# ------------------------------------------------------------------------------------------
# parameters
# ------------------------------------------------------------------------------------------

def _set(ros, name, params, atomic=False):
    client = AsyncParameterClient(ros.helper, name)
    assert client.wait_for_services(timeout_sec=30.0)
    future = (client.set_parameters_atomically if atomic else client.set_parameters)(params)
    assert ros.spin_until(future.done)
    return future.result().results if not atomic else [future.result().result]


INVALID_SETS = [
    ('washout_position', [math.nan, 0.0, 0.0], 'finite'),
    ('washout_position', [math.inf, 0.0, 0.0], 'finite'),
    ('washout_position', [0.1, 0.2], '3 values'),
    ('washout_position', [0.0, 0.0, 100.0], 'outside'),
    ('translation.scale', [0.5, 0.5, math.nan, ], 'finite'),
    ('translation.scale', [0.5, 0.5], '3 values'),
    ('translation.cutoff_rad_s', [1.0, 1.0, -1.0], 'outside'),
    ('tilt.max_angle_rad', [0.1, 3.0], 'outside'),
    ('washout_position_ramp_s', math.nan, 'nan'),
    ('gravity_m_s2', 1.0, ''),
    ('max_gap_s', 1.0, 'read-only'),
]


def test_invalid_values_are_rejected_with_a_reason_and_the_node_runs_on(ros):
    node = ros.add(WashoutFilterNode(context=ros.context))
    poses = ros.collect(PoseStamped, 'platform/pose')
    pub = ros.helper.create_publisher(Imu, 'vehicle/imu', DEEP)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0)
    before = {n: node.get_parameter(n).value for n, *_ in INVALID_SETS}
    params_obj = node._filter.params
    for name, value, why in INVALID_SETS:
        (result,) = _set(ros, 'washout_filter', [Parameter(name, value=value)])
        assert not result.successful, (name, value)
        assert result.reason and why.lower() in result.reason.lower(), (name, result.reason)
    for name, value in before.items():
        now = node.get_parameter(name).value
        assert list(np.atleast_1d(now)) == list(np.atleast_1d(value)), name
    assert node._filter.params is params_obj          # nothing rebuilt
    # the node runs on
    for k in range(3):
        pub.publish(_imu(10**12 + k * 10**6, [0.0, 0.0, G], [0.0, 0.0, 0.0]))
    assert ros.spin_until(lambda: len(poses) == 3)

    # atomic: one invalid value and nothing changes; all valid and all change in one step
    (res,) = _set(ros, 'washout_filter', [Parameter('washout_position', value=[0.3, 0.0, 0.0]),
                                          Parameter('translation.scale',
                                                    value=[0.5, 0.5, math.nan])], atomic=True)
    assert not res.successful and 'finite' in res.reason
    assert list(node.get_parameter('washout_position').value) == [0.0, 0.0, 0.0]
    (res,) = _set(ros, 'washout_filter', [Parameter('washout_position', value=[0.3, 0.0, 0.0]),
                                          Parameter('translation.scale',
                                                    value=[0.5, 0.5, 0.5])], atomic=True)
    assert res.successful, res.reason
    assert list(node.get_parameter('washout_position').value) == [0.3, 0.0, 0.0]
    assert list(node._filter.params.translation_scale) == [0.5, 0.5, 0.5]


@pytest.mark.parametrize('override, match', [
    (('platform.min_length_m', 1.4), 'neutral pose is not strictly inside'),
    (('platform.max_length_m', 1.2), 'neutral'),
    (('platform.neutral_height_m', 3.0), 'neutral'),
    (('fault_fade_s', math.nan), 'fault_fade_s'),
    (('platform.platform_joints_m', [0.0] * 17), '18 values'),
])
def test_unusable_start_up_values_are_refused_with_a_reason(ros, override, match):
    # rclpy's own range check raises ParameterException; ``run`` prints either and exits 2
    with pytest.raises((ConfigError, ParameterException), match=match):
        InverseKinematicsNode(context=ros.context,
                              parameter_overrides=[Parameter(override[0], value=override[1])])


def test_inverse_kinematics_parameters_are_read_only_at_runtime(ros):
    ros.add(_ik(ros))
    for name, value in (('platform.min_length_m', 1.4), ('fault_fade_s', 0.0),
                        ('max_gap_s', math.nan)):
        (result,) = _set(ros, 'inverse_kinematics', [Parameter(name, value=value)])
        assert not result.successful and result.reason


# ------------------------------------------------------------------------------------------
# cross-process: the soak benchmark for a few seconds
# ------------------------------------------------------------------------------------------

def test_soak_benchmark_short_run_has_no_violations():
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    proc = subprocess.run([sys.executable, os.path.join(HERE, '..', 'bench', 'soak.py'),
                           '--duration-s', '3', '--rate-hz', '500',
                           '--warmup-s', '1', '--event-period-s', '1.0'], env=env,
                          capture_output=True, text=True, timeout=90)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = dict(kv.split('=', 1) for kv in proc.stdout.strip().splitlines()[-1].split())
    assert int(summary['violations']) == 0
    assert int(summary['nonfinite']) == 0
    assert int(summary['joint_states_out']) > 200 and int(summary['imu_in']) > 500
    assert summary['alive'] == '4/4'

