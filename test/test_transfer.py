"""Eq. 5 against finite differences of a point on a rotating, accelerating rigid body."""

import numpy as np
from numpy.testing import assert_allclose
import pytest
import scipy.signal

from washout_ros.core.errors import ConfigError
from washout_ros.core.lti import StateSpaceFilter
from washout_ros.core.perception import simulator_head_motion_system
from washout_ros.core.transfer import derivative_system, transfer, transfer_matrices

G_WORLD = np.array([0.0, 0.0, -9.80665])


def attitude(t):
    roll, pitch, yaw = 0.3 * np.sin(1.1 * t), 0.2 * np.sin(0.7 * t + 0.3), 0.5 * np.sin(0.5 * t)
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def cg_position(t):
    return np.array([3.0 * t + 0.5 * np.sin(0.9 * t), 0.4 * np.cos(1.3 * t), 0.1 * np.sin(2 * t)])


def body_rates(t, h=1e-5):
    r = attitude(t)
    rdot = (attitude(t + h) - attitude(t - h)) / (2 * h)
    skew = r.T @ rdot
    return np.array([skew[2, 1], skew[0, 2], skew[1, 0]])


def test_eq5_matches_finite_differences_of_a_point_on_the_body():
    r_point = np.array([1.7, -0.6, 0.9])
    h = 1e-4
    rows = []
    for t in np.linspace(0.0, 6.0, 13):
        def point(tt):
            return cg_position(tt) + attitude(tt) @ r_point
        a_point = (point(t + h) - 2 * point(t) + point(t - h)) / h ** 2
        a_cg = (cg_position(t + h) - 2 * cg_position(t) + cg_position(t - h)) / h ** 2
        rt = attitude(t).T
        w = body_rates(t)
        dw = (body_rates(t + h) - body_rates(t - h)) / (2 * h)
        rows.append((rt @ (a_cg - G_WORLD), w, dw, rt @ (a_point - G_WORLD)))
    f_cg, w, dw, f_point = (np.array(c) for c in zip(*rows))
    assert_allclose(transfer(f_cg, w, dw, r_point), f_point, atol=2e-4)
    # the same through the linear form f_r = f_cg + M r
    assert_allclose(f_cg + transfer_matrices(w, dw) @ r_point, f_point, atol=2e-4)


def test_eq5_reduces_to_centripetal_for_steady_yaw():
    w = np.array([[0.0, 0.0, 0.5]])
    f = transfer(np.array([[0.0, 0.0, 9.81]]), w, np.zeros((1, 3)), [2.0, 0.0, 0.0])
    assert_allclose(f, [[-0.5 ** 2 * 2.0, 0.0, 9.81]])


def test_angular_acceleration_estimate_has_the_derivative_frequency_response():
    cutoff = 20.0
    rate = 1000.0
    t = np.arange(0.0, 4.0, 1.0 / rate)
    for freq in (0.5, 5.0):
        wf = 2 * np.pi * freq
        u = np.sin(wf * t)
        filt = StateSpaceFilter(derivative_system(cutoff, 1))
        y = filt.run(np.full(t.size, 1_000_000), u[:, None])[:, 0]
        tau = 1 / (2 * np.pi * cutoff)
        h = 1j * wf / (1j * wf * tau + 1)
        expected = np.abs(h) * np.sin(wf * t + np.angle(h))
        late = t > 2.0
        assert_allclose(y[late], expected[late], atol=1e-3 * np.abs(h))
        # and against scipy's bilinear (Tustin) discretisation of the same transfer function
        num, den, _ = scipy.signal.cont2discrete(([1.0, 0.0], [tau, 1.0]), 1.0 / rate,
                                                 method='bilinear')
        zi = scipy.signal.lfiltic(num.ravel(), den, [0.0], [0.0])
        ref = scipy.signal.lfilter(num.ravel(), den, u, zi=zi)[0]
        assert_allclose(y, ref, atol=1e-9 * wf)


@pytest.mark.parametrize('rate', [100.0, 1000.0])
def test_band_limited_derivatives_read_a_smooth_signal_right_at_any_rate(rate):
    # Under FOH, s^2 / (tau s + 1)^2 with tau near the sample interval read a 0.5 Hz sine 12 %
    # low at 100 Hz (the curvature of the piecewise-linear input sits at the samples). The
    # trapezoidal rule must give the continuous response to within the warping, ~(w h)^2 / 12.
    cutoff = 20.0
    tau = 1 / (2 * np.pi * cutoff)
    t = np.arange(0.0, 20.0, 1.0 / rate)
    wf = np.pi
    u = np.sin(wf * t)
    # outputs: s^2/(tau s+1)^2 (3), s/(.) (3), 1/(.)^2 (3)
    second = simulator_head_motion_system(1, cutoff)
    y = StateSpaceFilter(second).run(np.full(t.size, int(round(1e9 / rate))),
                                     np.column_stack([u] * 9))
    late = t > 5.0
    for col, order, lag in ((0, 2, 2), (3, 1, 1), (6, 0, 2)):
        h = (1j * wf) ** order / (1j * wf * tau + 1) ** lag
        expected = np.abs(h) * np.sin(wf * t + np.angle(h))
        assert_allclose(y[late, col], expected[late], atol=3e-3 * np.abs(h))


def test_derivative_cutoff_must_be_positive():
    with pytest.raises(ConfigError, match='angular_acceleration_cutoff_hz'):
        derivative_system(0.0)
