"""The held-out realistic manoeuvres against physics, not against their own output.

Each check integrates what an IMU would give (specific force and body angular velocity) with
an independent strapdown navigation written here: Z-Y-X Euler angles from the body rates
(Heun's method), the specific force rotated to the earth frame, gravity removed, velocity and
position by the trapezoidal rule. The vehicle drives on a flat road, so what is left vertically
must be zero, and the path must be the one the scenario's docstring promises.
"""

import numpy as np
from numpy.testing import assert_allclose
import pytest

from washout_ros.core.scenarios import (
    HELD_OUT,
    lane_offset_yaw_rate,
    make_scenario,
    REALISTIC,
    scenario_names,
)
from washout_ros.core.washout import STANDARD_GRAVITY

G = STANDARD_GRAVITY
#: Speed each held-out manoeuvre starts at, m/s (the scenarios' docstring).
INITIAL_SPEED_M_S = {'double_lane_change': 30.0, 'brake_in_curve': 20.0,
                     'motorway_rough': 120.0 / 3.6}


def _euler_rates(angles, w):
    """Z-Y-X Euler-angle rates (roll, pitch, yaw) from body rates, rad/s."""
    phi, theta = angles[0], angles[1]
    p, q, r = w
    s = q * np.sin(phi) + r * np.cos(phi)
    return np.array([p + s * np.tan(theta), q * np.cos(phi) - r * np.sin(phi),
                     s / np.cos(theta)])


def _rotation(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def strapdown(s, speed_m_s):
    """Earth-frame navigation of a scenario that starts level, heading along x at ``speed``.

    Returns
    -------
    angles : (N, 3) roll, pitch, yaw, rad
    accel : (N, 3) earth-frame acceleration (specific force rotated, gravity removed), m/s^2
    velocity, position : (N, 3) m/s, m
    """
    t, w = s.t, s.angular_velocity
    n = t.size
    angles = np.zeros((n, 3))
    for k in range(n - 1):
        dt = t[k + 1] - t[k]
        k1 = _euler_rates(angles[k], w[k])
        k2 = _euler_rates(angles[k] + dt * k1, w[k + 1])
        angles[k + 1] = angles[k] + 0.5 * dt * (k1 + k2)
    accel = np.array([_rotation(*a) @ f for a, f in zip(angles, s.specific_force)])
    accel[:, 2] -= G
    dt = np.diff(t)[:, None]
    velocity = np.array([speed_m_s, 0.0, 0.0]) + np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (accel[1:] + accel[:-1]) * dt, axis=0)])
    position = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (velocity[1:] + velocity[:-1]) * dt, axis=0)])
    return angles, accel, velocity, position


@pytest.fixture(scope='module')
def navigated():
    out = {}
    for name in HELD_OUT:
        s = make_scenario(name, 100.0, 20.0)
        out[name] = (s, *strapdown(s, INITIAL_SPEED_M_S[name]))
    return out


def _at(s, t_s):
    return int(np.argmin(np.abs(s.t - t_s)))


def test_held_out_names_are_registered_and_apart_from_the_tuning_set():
    assert len(HELD_OUT) >= 2 and len(set(HELD_OUT)) == len(HELD_OUT)
    assert set(REALISTIC) == {'launch_brake', 'lane_change', 'slalom_rough'}
    assert not set(HELD_OUT) & set(REALISTIC)
    assert set(HELD_OUT) | set(REALISTIC) <= set(scenario_names())
    for name in HELD_OUT:
        s = make_scenario(name, 100.0, 20.0)
        assert s.name == name and s.t.size == 2001


@pytest.mark.parametrize('name', HELD_OUT)
def test_held_out_motion_is_finite_bounded_and_starts_unaccelerated(name):
    s = make_scenario(name, 100.0, 20.0)
    for a in (s.specific_force, s.angular_velocity, s.angular_acceleration):
        assert a.shape == (s.t.size, 3) and np.all(np.isfinite(a))
    # a passenger car: horizontal specific force within the tyres' friction (about 0.8 g),
    # body rates well under 0.5 rad/s (about 30 deg/s)
    assert np.max(np.hypot(s.specific_force[:, 0], s.specific_force[:, 1])) < 0.8 * G
    assert np.max(np.abs(s.angular_velocity)) < 0.5
    if name != 'motorway_rough':       # the rough road moves the body from the first sample
        # driving straight at constant speed, level: the IMU reads +g on z and nothing else
        assert_allclose(s.specific_force[0], [0.0, 0.0, G], rtol=0, atol=1e-9)
        assert_allclose(s.angular_velocity[0], 0.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize('name', ['double_lane_change', 'brake_in_curve'])
def test_flat_road_leaves_no_vertical_acceleration(navigated, name):
    # gravity enters through the body's roll and pitch with the right sign and size: rotated
    # back to the earth frame, the specific force is the horizontal acceleration plus g
    s, angles, accel, _, position = navigated[name]
    assert np.max(np.abs(angles[:, :2])) > np.radians(1.0)      # the body does roll or pitch
    assert np.max(np.abs(accel[:, 2])) < 1e-3
    assert np.max(np.abs(position[:, 2])) < 1e-3


def test_double_lane_change_moves_over_one_lane_and_back(navigated):
    s, angles, accel, velocity, position = navigated['double_lane_change']
    lateral = position[:, 1]
    # in the side lane (end of the 1 s there): 3.5 m to the left, heading straight
    k = _at(s, 6.0)
    assert_allclose(lateral[k], 3.5, atol=0.05)
    assert abs(angles[k, 2]) < 0.003
    assert_allclose(lateral.max(), 3.5, atol=0.05)
    # out and back: the path bends both ways (it is not one lane change)
    assert lateral.min() > -0.05
    # back in the first lane, heading straight, at the same speed
    for t_s in (10.0, 20.0):
        k = _at(s, t_s)
        assert abs(lateral[k]) < 0.05, t_s
        assert abs(angles[k, 2]) < 1e-3, t_s
        assert_allclose(velocity[k], [30.0, 0.0, 0.0], atol=0.01)
    # an evasive manoeuvre of a passenger car: peak lateral acceleration 3.5-6 m/s^2, both ways
    assert 3.5 < accel[:, 1].max() < 6.0 and -6.0 < accel[:, 1].min() < -3.5
    # straight again: unaccelerated and level, the IMU reads +g on z
    late = s.t >= 15.0
    assert_allclose(s.specific_force[late], np.tile([0.0, 0.0, G], (late.sum(), 1)), atol=1e-3)


def test_brake_in_curve_holds_the_curve_while_braking(navigated):
    s, angles, accel, velocity, _ = navigated['brake_in_curve']
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    # tangential and normal acceleration, and the path's curvature, from the earth-frame motion
    along = (velocity[:, 0] * accel[:, 0] + velocity[:, 1] * accel[:, 1]) / speed
    normal = (velocity[:, 0] * accel[:, 1] - velocity[:, 1] * accel[:, 0]) / speed
    curvature = normal / speed ** 2
    heading_rate = np.gradient(angles[:, 2], s.t)
    cornering = (s.t >= 5.0) & (s.t < 9.0)
    braking = (s.t >= 9.0) & (s.t < 13.0)
    # steady cornering at 20 m/s on the 100 m radius: 4 m/s^2 lateral, no surge
    assert_allclose(normal[cornering], 4.0, atol=0.05)
    assert_allclose(along[cornering], 0.0, atol=0.05)
    # braking in the curve: 5-7 m/s^2 at its peak, the radius held, a_y = v r
    assert 5.0 < -along[braking].min() < 7.0
    on_curve = s.t >= 5.0
    assert_allclose(1.0 / curvature[on_curve], 100.0, rtol=0.01)
    assert_allclose(normal[braking], speed[braking] * heading_rate[braking], rtol=0.01,
                    atol=0.01)
    # the lateral acceleration falls as the speed does: v^2 / R
    assert_allclose(normal[braking], speed[braking] ** 2 / 100.0, rtol=0.02)
    assert normal[_at(s, 12.0)] < 0.5 * normal[_at(s, 9.0)]
    # combined surge and sway during braking, within the friction circle
    assert np.hypot(along, normal)[braking].max() < 0.8 * G
    assert np.hypot(along, normal)[braking].max() > np.abs(along[braking]).max() + 0.05
    # brakes to the 5 m/s exit speed, on the same curve
    assert_allclose(speed[-1], 5.0, atol=0.1)
    # body dives nose down under braking (REP-103: positive pitch) and rolls out of the turn
    assert angles[braking, 1].max() > np.radians(0.5)
    assert angles[cornering, 0].min() > np.radians(1.0)


def test_motorway_rough_drifts_gently_over_a_rough_road(navigated):
    s, angles, accel, _, _ = navigated['motorway_rough']
    # the path from the heading at the cruise speed: the road's heave and its (first-order)
    # pitch and roll perturbations make the integrated specific force a noisy guide to it
    along_path = 120.0 / 3.6 * np.sin(angles[:, 2])
    lateral = np.concatenate([[0.0], np.cumsum(0.5 * (along_path[1:] + along_path[:-1])
                                               * np.diff(s.t))])
    assert_allclose(lateral[_at(s, 10.0)], 0.6, atol=0.05)
    assert abs(lateral[-1]) < 0.15
    # the road content: heave about 0.4 m/s^2 rms, almost nothing below 1 Hz
    heave = s.specific_force[:, 2] - G
    assert_allclose(np.std(heave), 0.4, rtol=0.05)
    spectrum = np.abs(np.fft.rfft(heave)) ** 2
    freq = np.fft.rfftfreq(heave.size, s.t[1] - s.t[0])
    assert spectrum[freq < 0.9].sum() < 0.01 * spectrum.sum()
    assert spectrum[freq > 8.0].sum() > 0.1 * spectrum.sum()      # faster road than the slalom
    # the manoeuvre under it is gentle: lateral acceleration under 0.3 m/s^2 once smoothed
    smooth = np.convolve(accel[:, 1], np.ones(101) / 101, mode='same')[100:-100]
    assert 0.05 < np.abs(smooth).max() < 0.3
    # seeded: the same road every time, and not the slalom's road
    again = make_scenario('motorway_rough', 100.0, 20.0)
    assert np.array_equal(again.specific_force, s.specific_force)
    slalom = make_scenario('slalom_rough', 100.0, 20.0)
    assert np.std(slalom.specific_force[:, 2]) > 1.2 * np.std(s.specific_force[:, 2])


@pytest.mark.parametrize('offset_m, speed_m_s, duration_s', [(3.5, 30.0, 2.0), (-0.6, 33.0, 6.0),
                                                            (1.0, 10.0, 4.0)])
def test_lane_offset_yaw_rate_moves_the_path_by_the_offset(offset_m, speed_m_s, duration_s):
    # at constant speed, small heading: lateral offset = v * double integral of the yaw rate
    t = np.arange(0.0, 3.0 + duration_s + 1.0, 1e-3)
    r = lane_offset_yaw_rate(t, 2.0, duration_s, offset_m, speed_m_s)
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (r[1:] + r[:-1]) * np.diff(t))])
    lateral = speed_m_s * np.concatenate(
        [[0.0], np.cumsum(0.5 * (heading[1:] + heading[:-1]) * np.diff(t))])
    assert_allclose(heading[-1], 0.0, atol=1e-9)
    assert_allclose(lateral[-1], offset_m, rtol=1e-5)
    assert np.all(r[(t < 2.0) | (t >= 2.0 + duration_s)] == 0.0)


@pytest.mark.parametrize('name', ['double_lane_change', 'brake_in_curve'])
def test_held_out_manoeuvres_do_not_depend_on_the_sample_rate(name):
    # the vehicle model is discretised exactly per interval: the same motion at 400 Hz, sampled
    # at the 100 Hz instants (the yaw command's own sampling leaves an O(dt^2) difference)
    coarse = make_scenario(name, 100.0, 20.0)
    fine = make_scenario(name, 400.0, 20.0)
    for a, b in ((coarse.specific_force, fine.specific_force[::4]),
                 (coarse.angular_velocity, fine.angular_velocity[::4])):
        assert_allclose(a, b, rtol=0, atol=1e-3 * np.max(np.abs(b - b[0])))


def test_firing_halt_is_consistent_rigid_hull_motion():
    # Independent of the scenario's own integration: the hull's pitch and roll angles are the
    # integrals of its body rates (first order), gravity appears through them, the bursts
    # add their mean recoil, and the slews and the rocking have died out by the end.
    sc = make_scenario('firing_halt', 1000.0)
    t, f, w = sc.t, sc.specific_force, sc.angular_velocity
    dt = np.diff(t)
    angle = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (w[1:] + w[:-1]) * dt[:, None],
                                                        axis=0)])
    g = 9.80665
    # the scenario starts as the vehicle stands: the hull dived by the braking (pitch 1.3 deg)
    pitch0 = -f[0, 0] / g
    assert 0.015 < pitch0 < 0.03 and abs(w[0, 1]) < 0.01
    pitch = pitch0 + angle[:, 1]
    recoil = -(f[:, 0] + g * pitch)
    assert_allclose(f[:, 1], g * angle[:, 0], atol=1e-4)
    assert_allclose(f[:, 2], g)
    burst = (t >= 5.0) & (t < 6.0)
    assert recoil[burst].mean() == pytest.approx(0.45, rel=0.02)
    assert np.abs(recoil[(t > 1.0) & (t < 4.9)]).max() < 1e-3      # none outside the bursts
    # rocking back after the stop: the pitch rate reaches 0.1 rad/s, the driver 2.2 m ahead of
    # the CG gets about 2 m/s^2 of heave from it
    assert 0.08 < np.abs(w[t < 2.0, 1]).max() < 0.15
    assert np.abs(sc.angular_acceleration[t < 2.0, 1]).max() * 2.2 > 1.5
    # a slew rocks the hull in yaw, and the hull stands still again at the end
    assert np.abs(w[(t > 2.0) & (t < 5.0), 2]).max() > 0.02
    assert np.abs(w[t > 19.0]).max() < 2e-3
