"""Classical washout (eqs. 1-4) against analytic results and scipy.signal.lsim."""

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest
import scipy.signal

from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.scenarios import make_scenario
from washout_ros.core.washout import (
    STANDARD_GRAVITY,
    washout_system,
    WashoutFilter,
    WashoutParameters,
)

G = STANDARD_GRAVITY


def rot_zyx(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def fig5(rate_hz=100.0, duration_s=60.0):
    return make_scenario('fig5', rate_hz, duration_s)


def run(scenario, params=None, r=(0.0, 0.0, 0.0)):
    return WashoutFilter(params, r).run(scenario.t, scenario.specific_force,
                                        scenario.angular_velocity)


def test_high_pass_channels_have_zero_dc_gain():
    gain = washout_system(WashoutParameters()).dc_gain()
    # outputs: pos 0-2, vel 3-5, acc 6-8, low-pass 9-10, angle 11-13, rate 14-16
    assert_allclose(gain[np.r_[0:9, 11:17]], 0.0, atol=1e-12)
    assert_allclose(gain[9:11, 3:5], np.diag([0.6, 0.6]), rtol=1e-12)


def test_platform_returns_to_neutral_after_sustained_surge_step():
    s = fig5()
    out = run(s)
    x = out.pose[:, 0]
    assert 0.02 < x.max() < 0.2          # the onset is rendered by a real surge
    after = s.t > 50.0
    assert np.abs(out.pose[after, :3]).max() < 1e-3     # back within 1 mm
    assert np.abs(out.pose[after, 3:]).max() < 1e-4
    during = (s.t > 10.0) & (s.t < 12.0)
    assert np.abs(x[during]).max() < 0.5 * x.max()      # washing out while the step lasts


@pytest.mark.parametrize('rate_hz', [100.0, 1000.0])
def test_tilt_settles_at_gravity_angle_no_faster_than_rate_limit(rate_hz):
    p = WashoutParameters()
    s = fig5(rate_hz, 30.0)
    out = run(s, p)
    pitch = out.tilt[:, 1]
    expected = -np.arcsin(p.translation_scale[0] * 1.0 / G)   # nose up for forward accel
    settled = (s.t > 10.0) & (s.t < 12.0)
    assert_allclose(pitch[settled], expected, atol=2e-4)
    rate = np.abs(np.diff(pitch)) / np.diff(s.t)
    assert rate.max() <= p.tilt_max_rate_rad_s[0] * (1 + 1e-9)
    # and it cannot arrive before the rate limit allows
    first = s.t[np.argmax(np.abs(pitch - expected) < 1e-3)]
    assert first >= 2.0 + abs(expected) / p.tilt_max_rate_rad_s[0] - 0.05


def test_tilt_rate_limit_is_active_for_a_fast_tilt():
    p = WashoutParameters(tilt_cutoff_rad_s=[20.0, 20.0], translation_scale=[1.0, 1.0, 1.0])
    s = fig5(1000.0, 20.0)
    out = run(s, p)
    rate = np.abs(np.diff(out.tilt[:, 1])) / np.diff(s.t)
    assert_allclose(rate.max(), p.tilt_max_rate_rad_s[0], rtol=1e-9)


def test_roll_tilt_sign_reproduces_lateral_specific_force():
    s = fig5(100.0, 30.0)
    f = s.specific_force.copy()
    f[:, 1], f[:, 0] = f[:, 0], 0.0          # the step on y
    out = WashoutFilter().run(s.t, f, s.angular_velocity)
    roll = out.tilt[(s.t > 10.0) & (s.t < 12.0), 0]
    felt = G * np.sin(roll)                  # R^T [0, 0, g] has g sin(roll) on y
    assert_allclose(felt, 0.6, rtol=1e-3)


def test_occupant_low_frequency_specific_force_matches_input():
    """Fig. 5d: tilt plus residual translation give the (scaled) input specific force (the
    paper's form: linear gravity handling, rate-limited tilt without an acceleration limit)."""
    s = fig5(100.0, 30.0)
    out = run(s, WashoutParameters(gravity_mode='paper', tilt_scale=[0.6, 0.6],
                                   tilt_max_acceleration_rad_s2=[1e6, 1e6]))
    felt = np.empty((s.t.size, 3))
    for k in range(s.t.size):
        r = rot_zyx(*out.pose[k, 3:])
        felt[k] = r.T @ (out.acceleration[k] + [0.0, 0.0, G])
    target = 0.6 * s.specific_force[:, 0]
    sustained = (s.t > 6.0) & (s.t < 12.0)
    assert_allclose(felt[sustained, 0], target[sustained], atol=0.03)
    assert np.corrcoef(felt[:, 0], target)[0, 1] > 0.9
    # the onset is felt at once, not only after the tilt has built up
    onset = (s.t > 2.0) & (s.t < 2.3)
    assert felt[onset, 0].max() > 0.4


def lti_pos(p, i, u, t):
    # eq. 1 followed by a double integration: k s^3 / (den2 * (s + wb)) / s^2 = k s / (...)
    wn, z, wb, k = (p.translation_cutoff_rad_s[i], p.translation_damping_ratio[i],
                    p.translation_break_rad_s[i], p.translation_scale[i])
    den = np.polymul([1.0, 2 * z * wn, wn ** 2], [1.0, wb])
    return scipy.signal.lsim(([k, 0.0], den), u, t)[1]


@pytest.mark.parametrize('rate_hz', [100.0, 1000.0])
def test_discrete_step_responses_match_continuous_transfer_functions(rate_hz):
    # the linear form (gravity_mode 'paper'), no tilt limits: every channel is an LTI system
    p = WashoutParameters(tilt_max_rate_rad_s=[100.0, 100.0], tilt_max_angle_rad=[1.5, 1.5],
                          tilt_max_acceleration_rad_s2=[1e6, 1e6], gravity_mode='paper')
    s = make_scenario('fig6', rate_hz, 25.0)
    out = run(s, p)
    u = s.specific_force[:, 0]
    assert_allclose(out.pose[:, 0], lti_pos(p, 0, u, s.t), atol=1e-6)
    # rotation: eq. 4 then an integrator
    wn, z, k = p.rotation_cutoff_rad_s[1], p.rotation_damping_ratio[1], p.rotation_scale[1]
    hp_angle = scipy.signal.lsim(([k, 0.0], [1.0, 2 * z * wn, wn ** 2]),
                                 s.angular_velocity[:, 1], s.t)[1]
    # tilt: eq. 2 then the gravity angle (the rate limit is out of reach here)
    wl, zl, kt = p.tilt_cutoff_rad_s[0], p.tilt_damping_ratio[0], p.tilt_scale[0]
    lp = scipy.signal.lsim(([kt * wl ** 2], [1.0, 2 * zl * wl, wl ** 2]), u, s.t)[1]
    assert_allclose(out.tilt[:, 1], -np.arcsin(lp / G), atol=1e-6)
    assert_allclose(out.pose[:, 4], hp_angle - np.arcsin(lp / G), atol=1e-6)


def test_streaming_equals_batch_bit_for_bit_with_irregular_stamps():
    rng = np.random.default_rng(3)
    s = make_scenario('fig6', 200.0, 10.0)
    stamps = np.cumsum(rng.integers(3_000_000, 7_000_000, s.t.size)).astype(np.int64)
    f = s.specific_force + rng.normal(0, 0.2, s.specific_force.shape)
    w = s.angular_velocity + rng.normal(0, 0.02, s.angular_velocity.shape)
    r = (0.8, -0.3, 1.1)
    batch = WashoutFilter(None, r).run(stamps, f, w)
    stream_filter = WashoutFilter(None, r)
    stream = np.array([stream_filter.step(st, fi, wi) for st, fi, wi in zip(stamps, f, w)])
    assert np.array_equal(stream[:, :6], batch.pose)
    assert np.array_equal(stream[:, 6:12], batch.pose_rate)
    # a batch split in two blocks continues seamlessly
    split = WashoutFilter(None, r)
    a = split.run(stamps[:700], f[:700], w[:700])
    b = split.run(stamps[700:], f[700:], w[700:])
    assert np.array_equal(np.vstack([a.pose, b.pose]), batch.pose)


def test_washout_position_enters_through_eq5():
    s = make_scenario('fig6', 100.0, 20.0)
    r = np.array([1.5, 0.0, 0.8])
    out = run(s, r=r)
    dw, w = out.angular_acceleration, s.angular_velocity
    expected = (s.specific_force + np.cross(dw, r) + np.cross(w, np.cross(w, r)))
    assert_allclose(out.specific_force_at_washout, expected, atol=1e-12)


def test_starting_in_a_sustained_manoeuvre_does_not_kick_the_platform():
    t = np.arange(0.0, 30.0, 0.01)
    f = np.tile([3.0, 0.0, G], (t.size, 1))
    paper = WashoutFilter(WashoutParameters(gravity_mode='paper')).run(
        t, f, np.zeros((t.size, 3)))
    assert np.abs(paper.pose[:, :3]).max() < 1e-12
    assert paper.tilt[-1, 1] < -0.1            # the sustained part arrives as tilt
    # Reid & Nahon: as the tilt ramps in, the translational channel hands the force it now
    # renders over to the tilt, so the platform moves, but smoothly and below the otolith's
    # threshold (0.17 m/s^2, fidelity.PERCEPTION_THRESHOLDS), and comes back
    out = WashoutFilter().run(t, f, np.zeros((t.size, 3)))
    assert np.abs(out.pose[:20, :3]).max() < 1e-3
    assert np.abs(out.acceleration).max() < 0.17
    assert np.abs(out.pose[-100:, :3]).max() < 2e-3
    assert out.tilt[-1, 1] < -0.1


def test_rotation_starts_settled_in_yaw_and_at_rest_in_roll_and_pitch():
    # A bag that starts on a rough road (zero-mean roll and pitch rates, 0.1 rad/s in its
    # first sample) in a curve (a yaw rate held since before the bag). Roll and pitch: the
    # high-pass from rest, as lsim from zero state; yaw: settled on the first sample, so only
    # the deviation from it is washed out (lsim of w - w0). Settled on the noisy first sample
    # instead, the roll would carry a transient of 0.1 / (e omega_n) = 3.4 deg.
    t = np.arange(0.0, 20.0, 0.01)
    rng = np.random.default_rng(5)
    w = np.column_stack([0.1 * np.cos(2 * np.pi * 3.0 * t), 0.05 * np.cos(2 * np.pi * 5.0 * t),
                         np.full(t.size, 0.2) + 0.01 * rng.normal(size=t.size)])
    f = np.tile([0.0, 0.0, G], (t.size, 1))
    p = WashoutParameters(rotation_cutoff_rad_s=[0.62, 1.0, 0.8])
    out = WashoutFilter(p).run(t, f, w)

    def hp_angle(axis, u):
        wn, z, k = (p.rotation_cutoff_rad_s[axis], p.rotation_damping_ratio[axis],
                    p.rotation_scale[axis])
        return scipy.signal.lsim(([k, 0.0], [1.0, 2 * z * wn, wn ** 2]), u, t)[1]

    assert_allclose(out.pose[:, 3], hp_angle(0, w[:, 0]), atol=1e-5)
    assert_allclose(out.pose[:, 4], hp_angle(1, w[:, 1]), atol=1e-5)
    assert_allclose(out.pose[:, 5], hp_angle(2, w[:, 2] - w[0, 2]), atol=1e-5)
    # the physics: the roll stays at the size of the vehicle's own (0.1 / (2 pi 3) rad)
    assert np.abs(out.pose[:, 3]).max() < 1.5 * 0.1 / (2 * np.pi * 3.0)


@pytest.mark.parametrize('bad, match', [
    ({'f_nan': True}, 'specific_force has NaN or Inf'),
    ({'w_inf': True}, 'angular_velocity has NaN or Inf'),
    ({'f_shape': True}, r'specific_force must have shape \(50, 3\)'),
    ({'t_repeat': True}, 'time must increase strictly'),
    ({'t_back': True}, 'time must increase strictly'),
    ({'t_2d': True}, 't must be a 1-D array'),
    ({'t_nan': True}, 't has NaN or Inf'),
])
def test_bad_batch_input_is_refused_clearly(bad, match):
    t = np.arange(50) * 0.01
    f = np.tile([0.0, 0.0, G], (50, 1))
    w = np.zeros((50, 3))
    if bad.get('f_nan'):
        f[7, 0] = np.nan
    if bad.get('w_inf'):
        w[3, 2] = np.inf
    if bad.get('f_shape'):
        f = f[:, :2]
    if bad.get('t_repeat'):
        t[10] = t[9]
    if bad.get('t_back'):
        t[10] = 0.0
    if bad.get('t_2d'):
        t = t.reshape(5, 10)
    if bad.get('t_nan'):
        t[4] = np.nan
    with pytest.raises(ValueError, match=match):
        WashoutFilter().run(t, f, w)


def test_bad_streaming_input_is_refused_and_state_kept():
    wf = WashoutFilter()
    wf.step(1_000_000_000, [0.5, 0, G], [0, 0.1, 0])
    before = wf.step(1_010_000_000, [0.5, 0, G], [0, 0.1, 0])
    with pytest.raises(InputError, match='not after the previous one'):
        wf.step(1_010_000_000, [0.5, 0, G], [0, 0.1, 0])
    with pytest.raises(InputError, match='NaN or Inf'):
        wf.step(1_020_000_000, [np.nan, 0, G], [0, 0.1, 0])
    with pytest.raises(InputError, match='3 numbers each'):
        wf.step(1_020_000_000, 1.0, [0, 0.1, 0])
    with pytest.raises(InputError, match='3 numbers each'):
        wf.step(1_020_000_000, [0.5, 0, G, 1.0], [0, 0.1, 0])
    again = WashoutFilter()
    again.step(1_000_000_000, [0.5, 0, G], [0, 0.1, 0])
    assert np.array_equal(again.step(1_010_000_000, [0.5, 0, G], [0, 0.1, 0]), before)
    assert np.array_equal(wf.step(1_020_000_000, [0.5, 0, G], [0, 0.1, 0]),
                          again.step(1_020_000_000, [0.5, 0, G], [0, 0.1, 0]))


@pytest.mark.parametrize('change, match', [
    ({'translation_cutoff_rad_s': [2.5, -1.0, 4.0]}, 'must be > 0'),
    ({'translation_scale': [0.5, 0.5]}, 'must have 3 values'),
    ({'tilt_max_rate_rad_s': [np.nan, 0.05]}, 'must be finite'),
    ({'tilt_max_angle_rad': [2.0, 0.2]}, 'below pi/2'),
    ({'gravity_m_s2': 0.0}, 'positive finite'),
    ({'rotation_scale': 'abc'}, 'must be 3 numbers'),
])
def test_bad_parameters_are_refused_clearly(change, match):
    with pytest.raises(ConfigError, match=match):
        WashoutParameters(**change)


def test_bad_washout_position_is_refused():
    with pytest.raises(ConfigError, match='three finite numbers'):
        WashoutFilter(None, [1.0, np.nan, 0.0])
    with pytest.raises(ConfigError, match='three finite numbers'):
        WashoutFilter(None, [1.0, 2.0])


# -- the complete classical washout: per-axis tilt gains, tilt acceleration, gravity, pivot --

def steps_xy(rate_hz=100.0, duration_s=30.0, fx=2.0, fy=-1.5):
    t = np.arange(int(duration_s * rate_hz) + 1) / rate_hz
    f = np.tile([0.0, 0.0, G], (t.size, 1))
    on = (t >= 1.0) & (t < 20.0)
    f[on, 0] += fx
    f[on, 1] += fy
    return t, f, np.zeros((t.size, 3))


def tilt_rates(out, t):
    return np.diff(out.tilt, axis=0) / np.diff(t)[:, None]     # [roll, pitch] rad/s


def test_per_axis_tilt_rate_and_acceleration_limits_hold_each_axis():
    # unequal limits: a limit read from the other axis fails one of the two bounds
    deg = np.pi / 180.0
    p = WashoutParameters(tilt_cutoff_rad_s=[30.0, 30.0], tilt_scale=[1.0, 1.0],
                          tilt_max_rate_rad_s=[2.0 * deg, 5.0 * deg],
                          tilt_max_acceleration_rad_s2=[1.0 * deg, 8.0 * deg])
    t, f, w = steps_xy(1000.0)
    out = WashoutFilter(p).run(t, f, w)
    rate = tilt_rates(out, t)
    acc = np.diff(rate, axis=0) / np.diff(t)[1:, None]
    # pitch (x) is column 1, roll (y) column 0; limits are given (pitch, roll)
    assert np.abs(rate[:, 1]).max() == pytest.approx(2.0 * deg, rel=1e-6)
    assert np.abs(rate[:, 0]).max() == pytest.approx(5.0 * deg, rel=1e-6)
    assert np.abs(acc[:, 1]).max() <= 1.0 * deg * (1 + 1e-6)
    assert np.abs(acc[:, 0]).max() <= 8.0 * deg * (1 + 1e-6)
    assert np.abs(acc[:, 0]).max() > 7.9 * deg          # the roll limit is reached
    # and the tilt still arrives where gravity reproduces the force, without overshoot
    settled = (t > 15.0) & (t < 20.0)
    assert_allclose(out.tilt[settled, 1], -np.arcsin(2.0 / G), atol=1e-4)
    assert out.tilt[:, 1].min() > -np.arcsin(2.0 / G) - 1e-4


def test_tilt_rate_reverses_no_faster_than_the_acceleration_limit():
    # a surge that reverses while the tilt is at full rate: before the limit the rate went from
    # +rate_max to -rate_max in one sample (a -10 m/s^2 head spike at 100 Hz)
    p = WashoutParameters()
    t = np.arange(0, 20.0, 0.01)
    f = np.tile([0.0, 0.0, G], (t.size, 1))
    f[(t > 1.0) & (t < 3.0), 0] = 3.0
    f[(t >= 3.0) & (t < 5.0), 0] = -3.0
    out = WashoutFilter(p).run(t, f, np.zeros((t.size, 3)))
    rate = tilt_rates(out, t)[:, 1]
    acc = np.diff(rate) / 0.01
    assert np.abs(acc).max() <= p.tilt_max_acceleration_rad_s2[0] * (1 + 1e-9)
    assert rate.max() > 0.5 * p.tilt_max_rate_rad_s[0]
    assert rate.min() < -0.5 * p.tilt_max_rate_rad_s[0]


@pytest.mark.parametrize('gains', [(0.3, 0.9), (1.0, 0.5)])
def test_per_axis_tilt_gains_scale_the_steady_tilt_exactly(gains):
    p = WashoutParameters(tilt_scale=list(gains), tilt_max_angle_rad=[0.5, 0.5],
                          translation_scale=[0.2, 0.7, 0.6])
    fx, fy = 2.0, -1.5
    t, f, w = steps_xy(100.0, 40.0, fx, fy)
    out = WashoutFilter(p).run(t, f, w)
    k = np.searchsorted(t, 19.9)
    pitch = -np.arcsin(gains[0] * fx / G)
    roll = np.arcsin(gains[1] * fy / (G * np.cos(pitch)))
    assert out.tilt[k, 1] == pytest.approx(pitch, abs=1e-6)
    assert out.tilt[k, 0] == pytest.approx(roll, abs=1e-6)


def slow_tilt(rate_hz=100.0):
    # the vehicle pitches nose-up by 6 deg over 4 s (raised cosine) and rests there: gravity
    # through its attitude is all it feels
    t = np.arange(int(40.0 * rate_hz) + 1) / rate_hz
    theta_end = np.radians(-6.0)
    u = np.clip((t - 2.0) / 4.0, 0.0, 1.0)
    theta = theta_end * 0.5 * (1 - np.cos(np.pi * u))
    rate = np.gradient(theta, t)
    f = np.column_stack([-G * np.sin(theta), np.zeros(t.size), G * np.cos(theta)])
    w = np.column_stack([np.zeros(t.size), rate, np.zeros(t.size)])
    return t, f, w, theta_end


def test_a_vehicle_resting_tilted_gets_a_sustained_tilt_and_no_double_cue():
    t, f, w, theta_end = slow_tilt()
    base = WashoutParameters(tilt_scale=[1.0, 1.0], translation_scale=[0.8, 0.8, 0.8])
    rn = WashoutFilter(base).run(t, f, w)
    paper = WashoutFilter(base.replace(gravity_mode='paper')).run(t, f, w)
    end = t > 35.0
    for out in (rn, paper):
        # the sustained attitude is rendered as tilt, the platform comes back to the centre
        assert_allclose(out.pose[end, 4], theta_end, atol=2e-3)
        assert np.abs(out.pose[end, :3]).max() < 2e-3
    peak_rn = np.abs(rn.pose[:, 0]).max()
    peak_paper = np.abs(paper.pose[:, 0]).max()
    # the paper's form cues the gravity component again as surge; Reid & Nahon does not
    assert peak_paper > 0.02
    assert peak_rn < 0.5 * peak_paper


def test_paper_pivot_rotates_the_platform_about_its_own_centre():
    s = make_scenario('fig6', 100.0, 20.0)
    r, centre = np.array([1.2, 0.3, 0.8]), np.array([0.2, 0.0, -0.3])
    literal = WashoutFilter(WashoutParameters(pivot_mode='paper'), r, centre).run(
        s.t, s.specific_force, s.angular_velocity)
    # the same filter with no reference-point shift: the translation is the translational
    # channel's own output, the rotation about the platform centre
    unshifted = WashoutFilter(WashoutParameters(), r, r).run(
        s.t, s.specific_force, s.angular_velocity)
    assert_allclose(literal.pose, unshifted.pose, rtol=0, atol=1e-15)
    shifted = WashoutFilter(WashoutParameters(), r, centre).run(
        s.t, s.specific_force, s.angular_velocity)
    assert np.abs(shifted.pose[:, :3] - literal.pose[:, :3]).max() > 1e-3
    assert_allclose(shifted.pose[:, 3:], literal.pose[:, 3:], atol=1e-15)


def test_modes_are_checked():
    with pytest.raises(ConfigError, match='gravity_mode must be one of reid_nahon, paper'):
        WashoutParameters(gravity_mode='linear')
    with pytest.raises(ConfigError, match='pivot_mode must be one of washout_point, paper'):
        WashoutParameters(pivot_mode='centre')


def test_soft_limit_is_l_tanh_u_over_l_to_a_few_ulp():
    # soft_limit inlines glibc's tanh formula; against numpy's tanh over the whole range,
    # from subnormal inputs to saturation, both signs, and limit 0 (none)
    from washout_ros.core.washout import soft_limit

    mags = np.concatenate([np.geomspace(1e-300, 1e3, 4000), [0.0, 0.25, 0.5, 1.0, 19.0, 40.0]])
    for limit in (0.02, 0.3579, 5.943):
        for u in np.concatenate([mags, -mags]) * limit:
            got, want = soft_limit(u, limit), limit * np.tanh(u / limit)
            assert abs(got - want) <= 4.0 * np.spacing(abs(want)), (u, limit, got, want)
            assert abs(got) <= limit
    assert soft_limit(-3.5, 0.0) == -3.5


def test_soft_limits_pass_each_input_through_l_tanh_u_over_l():
    # at the CG and in the paper's gravity form the translational channel sees f itself, so a
    # limited filter on f equals the unlimited filter on the limited input, exactly
    s = make_scenario('fig6', 100.0, 20.0)
    f = s.specific_force.copy()
    f[:, 1] = 3.0 * np.sin(0.8 * s.t)
    w = s.angular_velocity.copy()
    w[:, 2] = 0.3 * np.sin(0.5 * s.t)
    lim_f, lim_w = np.array([0.7, 1.5, 0.4]), np.array([0.05, 0.02, 0.1])
    base = WashoutParameters(gravity_mode='paper', tilt_scale=[0.0, 0.0])
    limited = WashoutFilter(base.replace(translation_limit=lim_f, rotation_limit=lim_w)).run(
        s.t, f, w)
    fl = lim_f * np.tanh((f - [0.0, 0.0, G]) / lim_f) + [0.0, 0.0, G]
    wl = lim_w * np.tanh(w / lim_w)
    linear_f = WashoutFilter(base).run(s.t, fl, w)
    linear_w = WashoutFilter(base).run(s.t, f, wl)
    assert_allclose(limited.pose[:, :3], linear_f.pose[:, :3], rtol=0, atol=1e-12)
    assert_allclose(limited.pose[:, 3:], linear_w.pose[:, 3:], rtol=0, atol=1e-12)
    assert np.abs(limited.pose[:, 1]).max() < 0.6 * np.abs(WashoutFilter(base).run(
        s.t, f, w).pose[:, 1]).max()
    # no limit is the linear filter itself
    assert_array_equal(WashoutFilter(base.replace(translation_limit=[0.0] * 3)).run(
        s.t, f, w).pose, WashoutFilter(base).run(s.t, f, w).pose)


@pytest.mark.parametrize('own_parameters', ['all', 'none', 'but_rotation'])
def test_copies_in_one_kernel_are_each_the_filter_alone(own_parameters):
    # The swarm steps P copies of the washout together, each with its own position and
    # per-axis parameters (washout_step); every copy must be exactly the filter with its
    # parameters, run alone (P = 1), whatever the others are. Copies with the same parameters
    # share their banks' coefficients (lti.bank), which bank_step reads once per block; copies
    # with the same rotational channel share one (its state and its step).
    from washout_ros.core.washout import (
        parameter_table,
        washout_banks,
        washout_copies,
        washout_initial_state,
        washout_kernel,
        washout_steady,
    )

    rng = np.random.default_rng(4)
    n = 400
    t = np.arange(n) * 0.01
    f = np.column_stack([np.sin(t), 0.5 * np.cos(2 * t), STANDARD_GRAVITY + 0.2 * np.sin(3 * t)])
    w = np.column_stack([0.1 * np.sin(t), 0.05 * np.cos(t), 0.2 * np.sin(0.5 * t)])
    base = WashoutParameters(translation_limit=[2.0, 0.0, 3.0], rotation_limit=[0.0, 0.3, 0.0])
    centre = np.array([0.1, 0.0, -0.2])
    params = [base.replace(translation_scale=rng.uniform(0.2, 1.0, 3),
                           tilt_cutoff_rad_s=rng.uniform(1.0, 4.0, 2),
                           tilt_max_rate_rad_s=rng.uniform(0.02, 0.08, 2),
                           rotation_damping_ratio=rng.uniform(0.6, 1.5, 3),
                           translation_limit=rng.uniform(0.5, 3.0, 3)) for _ in range(3)]
    if own_parameters == 'none':
        params = [params[0]] * 3
    elif own_parameters == 'but_rotation':
        params = [p.replace(rotation_damping_ratio=params[0].rotation_damping_ratio)
                  for p in params]
    positions = rng.uniform(-1.0, 1.0, (3, 3))
    table = {k: np.concatenate([parameter_table(p)[k] for p in params])
             for k in parameter_table(base)}
    copies = washout_copies(base, table, positions, centre)
    state = washout_initial_state(washout_steady(base, table), copies, f[0], w[0])
    out = np.empty((n, 3, 25))
    banks = washout_banks(base, table, np.array([10_000_000]))
    own = {'all': (3, 3, 3), 'none': (1, 1, 1), 'but_rotation': (3, 1, 3)}[own_parameters]
    assert tuple(b[0].shape[-1] for b in banks[1:]) == own
    # the rotation's state: one copy where the copies share the channel
    assert state[4].shape[-1] == own[1] and state[2].shape[-1] == 3
    washout_kernel(banks, np.zeros(n, np.int64), np.full(n, 0.01), f, w, copies, True, state,
                   False, out)
    for i, (p, r) in enumerate(zip(params, positions)):
        alone = WashoutFilter(p, r, centre).run(t, f, w)
        assert np.array_equal(out[:, i, 0:6], alone.pose)
        assert np.array_equal(out[:, i, 6:12], alone.pose_rate)
        assert np.array_equal(out[:, i, 21:23], alone.tilt)
