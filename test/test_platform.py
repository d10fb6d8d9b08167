"""Tests of washout_ros.core.platform: Stewart-platform kinematics and the eq. 7 pose limiter.

References are hand derivations (law of cosines for heave and yaw), scipy's rotations, finite
differences, and the physical limits themselves.
"""

import math

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest
from scipy.spatial.transform import Rotation

from washout_ros.core.errors import ConvergenceError, GeometryError, InputError
from washout_ros.core.platform import (
    CUT_REPORT_FIELDS,
    euler_rate_matrix,
    forward_kinematics,
    forward_kinematics_batch,
    INVALID_INPUT,
    leg_lengths,
    leg_rates,
    PlatformGeometry,
    PoseLimiter,
    RATE_FRACTION,
    reachable,
    rotation_matrices,
    rotation_matrix,
    ROTATION_SCALE,
    TRANSLATION_SCALE,
)

# A second, deliberately asymmetric layout (different spacings and radii) next to the default.
RB, SB, RP, SP, H0 = 1.2, math.radians(30.0), 0.6, math.radians(10.0), 1.0


def _other():
    return PlatformGeometry.from_radii(RB, SB, RP, SP, H0, 0.9, 1.5, 0.3)


GEOMETRIES = {'default': PlatformGeometry.default, 'other': _other}

# Per-axis half-widths of a box mostly inside the default workspace (m, rad).
BOX = np.array([0.15, 0.15, 0.1, 0.15, 0.15, 0.2])


def _independent_lengths(geometry, poses):
    """IK written separately, with scipy's intrinsic Z-Y-X rotation (= Rz Ry Rx)."""
    poses = np.atleast_2d(poses)
    rot = Rotation.from_euler('ZYX', poses[:, [5, 4, 3]]).as_matrix()
    p = poses[:, :3] + [0.0, 0.0, geometry.neutral_height_m]
    arms = np.einsum('nij,kj->nki', rot, geometry.platform_joints_m)
    return np.linalg.norm(p[:, None, :] + arms - geometry.base_joints_m[None], axis=-1)


def _random_reachable(geometry, n, rng, box=BOX):
    q = rng.uniform(-1.0, 1.0, (4 * n, 6)) * box
    q = q[reachable(geometry, q)]
    assert q.shape[0] >= n
    return q[:n]


# --------------------------------------------------------------------------------------------
# Rotations
# --------------------------------------------------------------------------------------------

def test_rotation_matches_scipy_intrinsic_zyx():
    rng = np.random.default_rng(1)
    euler = rng.uniform(-3.0, 3.0, (50, 3))
    ref = Rotation.from_euler('ZYX', euler[:, ::-1]).as_matrix()
    assert_allclose(rotation_matrices(euler), ref, atol=1e-14)
    for e, r in zip(euler[:5], ref[:5]):
        assert_allclose(rotation_matrix(*e), r, atol=1e-14)


def test_positive_pitch_is_nose_down():
    # REP-103: x forward, z up, pitch about +y; turning +y moves the nose (+x) toward -z.
    assert rotation_matrix(0.0, 0.3, 0.0)[:, 0][2] == pytest.approx(-math.sin(0.3))


def test_euler_rate_matrix_gives_angular_velocity_of_rotation():
    rng = np.random.default_rng(2)
    e, ed, h = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3), 1e-6
    r = rotation_matrix(*e)
    r_dot = (rotation_matrix(*(e + h * ed)) - rotation_matrix(*(e - h * ed))) / (2 * h)
    omega_hat = r_dot @ r.T
    omega = np.array([omega_hat[2, 1], omega_hat[0, 2], omega_hat[1, 0]])
    assert_allclose(euler_rate_matrix(*e) @ ed, omega, atol=1e-8)


# --------------------------------------------------------------------------------------------
# Inverse kinematics
# --------------------------------------------------------------------------------------------

def _pair_angle_other():
    # Leg 1 runs from azimuth -sb/2 to -60 deg + sp/2; every leg subtends the same angle.
    return math.radians(60.0) - 0.5 * (SB + SP)


def test_heave_matches_hand_derivation():
    g = _other()
    # Both joints lie in z = 0 of their frames: law of cosines for the horizontal distance.
    horizontal2 = RB ** 2 + RP ** 2 - 2 * RB * RP * math.cos(_pair_angle_other())
    for z in (-0.3, -0.05, 0.0, 0.12, 0.4):
        expected = math.sqrt(horizontal2 + (H0 + z) ** 2)
        assert_allclose(leg_lengths(g, [0, 0, z, 0, 0, 0]), np.full(6, expected), rtol=1e-14)


def test_yaw_matches_hand_derivation():
    g = _other()
    delta = _pair_angle_other()
    side = np.array([-1, 1, -1, 1, -1, 1])
    for yaw in (-0.4, 0.1, 0.5):
        # Yaw turns every platform joint azimuth by +yaw; base-to-platform azimuth difference
        # of leg k is -side*delta - yaw.
        expected = np.sqrt(RB ** 2 + RP ** 2 - 2 * RB * RP * np.cos(-side * delta - yaw)
                           + H0 ** 2)
        assert_allclose(leg_lengths(g, [0, 0, 0, 0, 0, yaw]), expected, rtol=1e-14)


def test_default_geometry_is_at_mid_stroke_and_documented():
    g = PlatformGeometry.default()
    assert_allclose(g.neutral_lengths_m, np.full(6, 0.5 * (1.10 + 1.55)), rtol=1e-14)
    assert g.stroke_m == pytest.approx(0.45)
    assert g.max_rate_m_s == 0.5
    # Mirror symmetry about the x-z plane: sway by +y and -y give mirrored leg sets.
    left, right = leg_lengths(g, [0, 0.1, 0, 0, 0, 0]), leg_lengths(g, [0, -0.1, 0, 0, 0, 0])
    assert_allclose(np.sort(left), np.sort(right), rtol=1e-14)
    assert not np.allclose(left, right)


@pytest.mark.parametrize('name', GEOMETRIES)
def test_ik_matches_independent_implementation(name):
    g = GEOMETRIES[name]()
    q = np.random.default_rng(3).uniform(-1, 1, (200, 6)) * [0.5, 0.5, 0.3, 1.0, 1.0, 3.0]
    assert_allclose(leg_lengths(g, q), _independent_lengths(g, q), rtol=1e-13)
    assert leg_lengths(g, q[0]).shape == (6,)


@pytest.mark.parametrize('name', GEOMETRIES)
def test_leg_rates_match_finite_differences(name):
    g = GEOMETRIES[name]()
    rng = np.random.default_rng(4)
    q = rng.uniform(-1, 1, (50, 6)) * BOX
    qd = rng.uniform(-1, 1, (50, 6)) * [0.5, 0.5, 0.5, 1.0, 1.0, 1.0]
    h = 1e-6
    fd = (leg_lengths(g, q + h * qd) - leg_lengths(g, q - h * qd)) / (2 * h)
    assert_allclose(leg_rates(g, q, qd), fd, atol=1e-8)
    assert_allclose(leg_rates(g, q[0], qd[0]), fd[0], atol=1e-8)


def test_ik_rejects_bad_input():
    g = PlatformGeometry.default()
    with pytest.raises(InputError, match='shape'):
        leg_lengths(g, np.zeros(5))
    with pytest.raises(InputError, match='NaN or Inf'):
        leg_lengths(g, [0, 0, np.nan, 0, 0, 0])
    with pytest.raises(InputError, match='same shape'):
        leg_rates(g, np.zeros((2, 6)), np.zeros((3, 6)))


# --------------------------------------------------------------------------------------------
# Forward kinematics
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('name', GEOMETRIES)
def test_fk_inverts_ik(name):
    g = GEOMETRIES[name]()
    q = _random_reachable(g, 100, np.random.default_rng(5))
    for qi in q:
        assert_allclose(forward_kinematics(g, leg_lengths(g, qi)), qi, atol=1e-8)


def test_fk_batch_follows_a_trajectory_with_warm_start():
    g = PlatformGeometry.default()
    t = np.linspace(0.0, 4.0, 400)[:, None]
    q = np.sin(2 * np.pi * 0.5 * t + np.arange(6)) * BOX
    assert reachable(g, q).all()
    assert_allclose(forward_kinematics_batch(g, leg_lengths(g, q)), q, atol=1e-8)


def test_fk_impossible_lengths_raise_convergence_error():
    g = PlatformGeometry.default()
    # Legs 1 and 2 share a base pair 0.35 m wide and end on platform joints at most 1.4 m
    # apart, so their lengths can differ by at most ~1.75 m: 0.1 m and 10 m cannot both hold.
    with pytest.raises(ConvergenceError, match='forward kinematics failed'):
        forward_kinematics(g, [0.1, 10.0, 0.1, 10.0, 0.1, 10.0])
    lengths = leg_lengths(g, np.zeros((4, 6)))
    lengths[2] = [0.1, 10.0, 0.1, 10.0, 0.1, 10.0]
    with pytest.raises(ConvergenceError, match='at sample 2'):
        forward_kinematics_batch(g, lengths)
    with pytest.raises(ConvergenceError, match='max_iter = 0'):
        forward_kinematics(g, leg_lengths(g, [0.1, 0, 0, 0, 0, 0]), max_iter=0)


# --------------------------------------------------------------------------------------------
# Geometry validation
# --------------------------------------------------------------------------------------------

def _radii(**changes):
    args = dict(base_radius_m=1.0, base_joint_spacing_rad=0.35, platform_radius_m=0.7,
                platform_joint_spacing_rad=0.35, neutral_height_m=1.157, min_length_m=1.1,
                max_length_m=1.55, max_rate_m_s=0.5)
    args.update(changes)
    return PlatformGeometry.from_radii(**args)


def test_valid_baseline_of_the_bad_geometry_cases():
    assert _radii().stroke_m == pytest.approx(0.45)


@pytest.mark.parametrize('changes, match', [
    (dict(min_length_m=1.4), 'neutral pose is not strictly inside'),
    (dict(max_length_m=1.2), 'neutral pose is not strictly inside'),
    (dict(base_joint_spacing_rad=0.0), 'coincide'),
    (dict(platform_joint_spacing_rad=2 * math.pi / 3), 'coincide'),
    (dict(neutral_height_m=float('nan')), 'neutral_height_m is nan'),
    (dict(base_radius_m=float('nan')), 'base_joints_m has NaN'),
    (dict(min_length_m=1.6), 'below max_length_m'),
    (dict(max_rate_m_s=0.0), 'max_rate_m_s'),
    (dict(max_rate_m_s=float('inf')), 'max_rate_m_s is inf'),
    (dict(neutral_height_m=-1.157), 'positive height'),
])
def test_bad_geometry_raises(changes, match):
    with pytest.raises(GeometryError, match=match):
        _radii(**changes)


def test_wrong_shape_and_singular_geometry_raise():
    g = PlatformGeometry.default()
    with pytest.raises(GeometryError, match=r'shape \(6, 3\)'):
        PlatformGeometry(g.base_joints_m[:5], g.platform_joints_m, 1.2, 1.0, 1.5, 0.5)
    # Every leg vertical: no leg can resist a horizontal push, the Jacobian is singular.
    with pytest.raises(GeometryError, match='singular'):
        PlatformGeometry(g.base_joints_m, g.base_joints_m, 1.3, 1.0, 1.5, 0.5)


# --------------------------------------------------------------------------------------------
# Reachability and the limiter
# --------------------------------------------------------------------------------------------

def test_reachable_at_the_hand_derived_heave_limit():
    g = _other()
    horizontal2 = RB ** 2 + RP ** 2 - 2 * RB * RP * math.cos(_pair_angle_other())
    z_max = math.sqrt(g.max_length_m ** 2 - horizontal2) - H0
    z_min = math.sqrt(g.min_length_m ** 2 - horizontal2) - H0
    q = np.zeros((4, 6))
    q[:, 2] = [z_max - 1e-9, z_max + 1e-9, z_min + 1e-9, z_min - 1e-9]
    assert_array_equal(reachable(g, q), [True, False, True, False])
    assert reachable(g, np.zeros(6)) is True
    assert reachable(g, [np.nan, 0, 0, 0, 0, 0]) is False


def _check_output(g, out, dt):
    """The limiter's guarantee, checked without tolerance, and its self-consistency."""
    lengths, rates = out.lengths_m, out.rates_m_s
    assert np.all(lengths >= g.min_length_m) and np.all(lengths <= g.max_length_m)
    assert np.all(np.abs(rates) <= g.max_rate_m_s)
    assert_array_equal(lengths, leg_lengths(g, out.pose))
    # Lengths are those of the returned pose by an independent IK too.
    assert_allclose(lengths, _independent_lengths(g, out.pose), rtol=1e-13)
    prev = np.vstack([g.neutral_lengths_m, lengths[:-1]])
    valid = out.report[:, INVALID_INPUT] == 0
    # the reported rate is the change over the interval (times 1/dt: to 2 ulp of the quotient)
    want = ((lengths - prev) / dt[:, None])[valid]
    assert np.all(np.abs(rates[valid] - want) <= 2.0 * np.spacing(np.abs(want)))
    assert np.all((out.report >= 0) & (out.report <= 1))


@pytest.mark.parametrize('seed', [10, 11, 12])
@pytest.mark.parametrize('name', GEOMETRIES)
def test_limits_never_exceeded_far_outside_workspace(name, seed):
    g = GEOMETRIES[name]()
    rng = np.random.default_rng(seed)
    n = 3000
    poses = rng.normal(size=(n, 6)) * [2.0, 2.0, 2.0, 1.5, 1.5, 3.0]
    poses[::7] *= 1e-3  # some reachable samples in between, so the rate limit binds often
    poses[::97] = rng.uniform(-1e6, 1e6, (poses[::97].shape[0], 6))
    dt = 10.0 ** rng.uniform(-4.0, -0.5, n)
    out = PoseLimiter(g).run(poses, dt)
    _check_output(g, out, dt)
    report = out.report
    assert np.any(report[:, TRANSLATION_SCALE] < 1) and np.any(report[:, ROTATION_SCALE] < 1)
    assert np.any(report[:, RATE_FRACTION] < 1)
    # Rate-cut samples end on a bound: bisection finds the largest feasible fraction (to
    # 2**-40 of the whole step toward the target, hence the 1e-6 relative slack on the rate).
    cut = (report[:, RATE_FRACTION] > 0) & (report[:, RATE_FRACTION] < 1)
    binding = np.max(np.abs(out.rates_m_s[cut]), axis=1) >= g.max_rate_m_s * (1 - 1e-6)
    near_length_limit = np.any((out.lengths_m[cut] - g.min_length_m < 1e-9)
                               | (g.max_length_m - out.lengths_m[cut] < 1e-9), axis=1)
    assert np.all(binding | near_length_limit)


def test_translation_is_cut_first_and_cut_maximally():
    g = PlatformGeometry.default()
    command = np.array([0.8, -0.3, 0.1, 0.1, -0.05, 0.2])
    assert not reachable(g, command)
    out = PoseLimiter(g).step(command, 100.0)  # long dt: no rate limit
    s = out.report[TRANSLATION_SCALE]
    assert 0 < s < 1
    assert_array_equal(out.report[[ROTATION_SCALE, RATE_FRACTION, INVALID_INPUT]], [1, 1, 0])
    assert_array_equal(out.pose[3:], command[3:])  # tilt cue untouched
    assert_allclose(out.pose[:3], s * command[:3], rtol=1e-15)
    a_bit_more = np.r_[s * (1 + 1e-9) * command[:3], command[3:]]
    assert not reachable(g, a_bit_more)


def test_angles_are_scaled_when_translation_alone_is_not_enough():
    g = PlatformGeometry.default()
    command = np.array([0.2, 0.1, 0.05, 0.9, 0.0, 0.0])  # 52 deg roll: out of reach alone
    assert not reachable(g, np.r_[0, 0, 0, command[3:]])
    out = PoseLimiter(g).step(command, 100.0)
    c = out.report[ROTATION_SCALE]
    assert out.report[TRANSLATION_SCALE] == 0 and 0 < c < 1
    assert_array_equal(out.pose[:3], 0.0)
    assert_allclose(out.pose[3:], c * command[3:], rtol=1e-15)
    assert not reachable(g, np.r_[0, 0, 0, c * (1 + 1e-9) * command[3:]])
    assert reachable(g, out.pose)


def test_rate_limit_moves_along_the_line_at_max_rate():
    g = PlatformGeometry.default()
    lim = PoseLimiter(g)
    target = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    out = lim.run(np.tile(target, (200, 1)), np.full(200, 0.01))
    _check_output(g, out, np.full(200, 0.01))
    first = out.pose[0]
    assert 0 < out.report[0, RATE_FRACTION] < 1
    assert_allclose(first, out.report[0, RATE_FRACTION] * target, rtol=1e-14)
    assert np.max(np.abs(out.rates_m_s[0])) == pytest.approx(g.max_rate_m_s, rel=1e-9)
    # The platform gets there (0.3 m surge needs < 1 s at 0.5 m/s leg speed) and then stays.
    assert_array_equal(out.pose[-1], target)
    assert_array_equal(out.report[-1], [1, 1, 1, 0])


def test_reachable_slow_poses_pass_unchanged():
    g = PlatformGeometry.default()
    t = np.arange(1000) * 0.01
    # Starts at neutral (where the limiter assumes the platform rests); legs stay slow.
    poses = 0.5 * np.sin((0.3 + 0.1 * np.arange(6)) * t[:, None]) * BOX
    dt = np.full(1000, 0.01)
    assert reachable(g, poses).all()
    out = PoseLimiter(g).run(poses, dt)
    assert_array_equal(out.pose, poses)
    assert_array_equal(out.report, np.tile([1.0, 1.0, 1.0, 0.0], (1000, 1)))
    assert_array_equal(out.lengths_m, leg_lengths(g, poses))


def test_first_sample_starts_from_neutral():
    g = PlatformGeometry.default()
    lim = PoseLimiter(g)
    out = lim.step([0.0, 0.0, 0.2, 0.0, 0.0, 0.0], 0.01)
    assert out.report[RATE_FRACTION] < 1  # 0.2 m heave in 10 ms is far beyond 0.5 m/s
    lim.reset([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    out = lim.step([0.0, 0.0, 0.2, 0.0, 0.0, 0.0], 0.01)
    assert_array_equal(out.report, [1, 1, 1, 0])
    with pytest.raises(InputError, match='not reachable'):
        lim.reset([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def test_invalid_input_holds_previous_pose_and_is_flagged():
    g = PlatformGeometry.default()
    lim = PoseLimiter(g)
    good = np.array([0.001, 0.0, 0.0, 0.0, 0.0, 0.0])
    held = lim.step(good, 0.01)
    for pose, dt in [([np.nan] * 6, 0.01), ([0, 0, np.inf, 0, 0, 0], 0.01),
                     (good, float('nan')), (good, 0.0), (good, -0.01)]:
        out = lim.step(pose, dt)
        assert_array_equal(out.pose, held.pose)
        assert_array_equal(out.lengths_m, held.lengths_m)
        assert_array_equal(out.rates_m_s, 0.0)
        assert_array_equal(out.report, [0, 0, 0, 1])
    assert_array_equal(lim.step(good * 2, 0.01).report, [1, 1, 1, 0])
    assert CUT_REPORT_FIELDS[INVALID_INPUT] == 'invalid_input'
    with pytest.raises(InputError, match='shape'):
        lim.step(np.zeros((1, 6)), 0.01)


def test_stream_equals_batch():
    g = PlatformGeometry.default()
    rng = np.random.default_rng(20)
    n = 600
    poses = rng.normal(size=(n, 6)) * [0.3, 0.3, 0.2, 0.3, 0.3, 0.4]
    poses[5::50, 2] = np.nan
    dt = rng.uniform(1e-3, 2e-2, n)
    batch = PoseLimiter(g).run(poses, dt)
    lim = PoseLimiter(g)
    stream = [lim.step(p, d) for p, d in zip(poses, dt)]
    for field in range(4):
        assert_array_equal(np.array([s[field] for s in stream]), batch[field])
    split = PoseLimiter(g)
    halves = [split.run(poses[:250], dt[:250]), split.run(poses[250:], dt[250:])]
    for field in range(4):
        assert_array_equal(np.vstack([h[field] for h in halves]), batch[field])
