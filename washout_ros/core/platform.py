"""Six-DOF Stewart-platform kinematics, and poses kept inside the actuator limits (eq. 7).

Frames and pose
---------------
The base frame has its origin at the centre of the base joints, ``z`` up (REP-103). The moving
platform frame has its origin at the centre of the upper platform, which is the paper's *common
washout position* (section 4). A pose is

.. math::

    q = [x, y, z, \\phi, \\theta, \\psi]

of the platform frame *relative to its neutral pose*: the platform origin sits at
:math:`p = [x, y, h_0 + z]` in the base frame and the platform is turned by
:math:`R = R_z(\\psi) R_y(\\theta) R_x(\\phi)` (roll, pitch, yaw in radians; positive pitch is
nose down in REP-103). Angles are not wrapped. Leg ``i`` runs from base joint :math:`b_i` to
platform joint :math:`a_i` (given in the platform frame), so its vector and length are

.. math::

    L_i = p + R a_i - b_i, \\qquad l_i = \\lVert L_i \\rVert

(the inverse kinematic model the paper cites [11, 15]). Pose rates are
:math:`\\dot q = [\\dot x, \\dot y, \\dot z, \\dot\\phi, \\dot\\theta, \\dot\\psi]` (Euler-angle
rates, not body rates). The platform's angular velocity in the base frame is
:math:`\\omega = E \\dot\\beta` with :math:`E = [R_z R_y e_x,\\; R_z e_y,\\; e_z]`, and

.. math::

    \\dot l_i = u_i \\cdot (\\dot p + \\omega \\times R a_i)
             = u_i^T \\dot p + (R a_i \\times u_i)^T E \\dot\\beta
             = J_i(q)\\, \\dot q, \\qquad u_i = L_i / l_i .

The same analytic Jacobian :math:`J` drives Newton's method in :func:`forward_kinematics`.

Limits
------
:class:`PoseLimiter` keeps every commanded pose inside the actuator length limits of eq. 7
(:math:`l_{min} \\le l_i \\le l_{max}`) and, in addition, inside the actuator rate limit
:math:`|\\dot l_i| \\le \\dot l_{max}` (the paper names no rate limit; real actuators have one,
and a pose that jumps would otherwise ask for an infinite rate). The policy is documented on the
class. All kernels are compiled with numba; streaming (:meth:`PoseLimiter.step`) and batch
(:meth:`PoseLimiter.run`) go through the one kernel :func:`limit_run`, so they agree bit for bit.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple

import numba
import numpy as np

from washout_ros.core.errors import ConvergenceError, GeometryError, InputError

__all__ = [
    'PlatformGeometry', 'rotation_matrix', 'rotation_matrices', 'euler_rate_matrix',
    'leg_lengths', 'leg_rates', 'length_jacobian', 'forward_kinematics',
    'forward_kinematics_batch', 'reachable', 'PoseLimiter', 'LimitedPose', 'CUT_REPORT_FIELDS',
    'TRANSLATION_SCALE', 'ROTATION_SCALE', 'RATE_FRACTION', 'INVALID_INPUT', 'LEG_NAMES',
    'limit_run',
    'limit_valid', 'limit_hold', 'limit_passes', 'limit_accept', 'limit_cut',
]

#: Actuator names, in the order of every length and rate array (``sensor_msgs/JointState``).
LEG_NAMES = ('leg_1', 'leg_2', 'leg_3', 'leg_4', 'leg_5', 'leg_6')

#: Columns of a cut report (see :class:`PoseLimiter`).
CUT_REPORT_FIELDS = ('translation_scale', 'rotation_scale', 'rate_fraction', 'invalid_input')
TRANSLATION_SCALE, ROTATION_SCALE, RATE_FRACTION, INVALID_INPUT = range(4)

# Joints closer than this are taken as one point: a leg pair would then be one leg.
_COINCIDENT_M = 1e-6
# Condition number of the dimensionless length Jacobian at neutral above which the geometry is
# taken as singular (a well-designed hexapod is around 10).
_MAX_NEUTRAL_CONDITION = 1e6
# Bisection halvings: 2**-40 ~ 1e-12 of the commanded motion is below any actuator's resolution.
_BISECTION_STEPS = 40
# Backtracking halvings per Newton step in forward kinematics.
_LINE_SEARCH_STEPS = 30


# ---------------------------------------------------------------------------------------------
# Compiled kernels
# ---------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _rotation(roll, pitch, yaw, r):
    """Fill ``r`` (3, 3) with ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    _fill_rotation(math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                   math.cos(yaw), math.sin(yaw), r)


@numba.njit(cache=True, inline='always')
def _fill_rotation(cr, sr, cp, sp, cy, sy, r):
    """:func:`_rotation` from the cosines and sines (for callers that need them too)."""
    r[0, 0] = cy * cp
    r[0, 1] = cy * sp * sr - sy * cr
    r[0, 2] = cy * sp * cr + sy * sr
    r[1, 0] = sy * cp
    r[1, 1] = sy * sp * sr + cy * cr
    r[1, 2] = sy * sp * cr - cy * sr
    r[2, 0] = -sp
    r[2, 1] = cp * sr
    r[2, 2] = cp * cr


@numba.njit(cache=True)
def _legs(joints, h0, pose, r, arm, vec, lengths):
    """Leg vectors and lengths of one pose.

    Fills ``r`` (3, 3) rotation, ``arm`` (6, 3) platform joints turned into the base frame
    (``R a_i``), ``vec`` (6, 3) leg vectors ``L_i`` and ``lengths`` (6,).
    """
    _rotation(pose[3], pose[4], pose[5], r)
    _legs_rotated(joints, h0, pose, r, arm, vec, lengths)


@numba.njit(cache=True, inline='always')
def _legs_rotated(joints, h0, pose, r, arm, vec, lengths, store=True):
    """:func:`_legs` with ``r`` already holding the rotation of ``pose``; without ``store``
    only the lengths are written (what the limiter needs)."""
    px, py, pz = pose[0], pose[1], h0 + pose[2]
    for i in range(6):
        ax, ay, az = joints[1, i, 0], joints[1, i, 1], joints[1, i, 2]
        rx = r[0, 0] * ax + r[0, 1] * ay + r[0, 2] * az
        ry = r[1, 0] * ax + r[1, 1] * ay + r[1, 2] * az
        rz = r[2, 0] * ax + r[2, 1] * ay + r[2, 2] * az
        vx = px + rx - joints[0, i, 0]
        vy = py + ry - joints[0, i, 1]
        vz = pz + rz - joints[0, i, 2]
        if store:
            arm[i, 0], arm[i, 1], arm[i, 2] = rx, ry, rz
            vec[i, 0], vec[i, 1], vec[i, 2] = vx, vy, vz
        lengths[i] = math.sqrt(vx * vx + vy * vy + vz * vz)


@numba.njit(cache=True)
def _jacobian(pose, arm, vec, lengths, jac):
    """Fill ``jac`` (6, 6) with ``d l / d q`` from the output of :func:`_legs`."""
    cp, sp = math.cos(pose[4]), math.sin(pose[4])
    cy, sy = math.cos(pose[5]), math.sin(pose[5])
    # Columns of E: the axes about which the roll, pitch and yaw rates turn the platform.
    e0x, e0y, e0z = cy * cp, sy * cp, -sp
    e1x, e1y = -sy, cy
    for i in range(6):
        ux, uy, uz = vec[i, 0] / lengths[i], vec[i, 1] / lengths[i], vec[i, 2] / lengths[i]
        ax, ay, az = arm[i, 0], arm[i, 1], arm[i, 2]
        mx = ay * uz - az * uy
        my = az * ux - ax * uz
        mz = ax * uy - ay * ux
        jac[i, 0], jac[i, 1], jac[i, 2] = ux, uy, uz
        jac[i, 3] = mx * e0x + my * e0y + mz * e0z
        jac[i, 4] = mx * e1x + my * e1y
        jac[i, 5] = mz


@numba.njit(cache=True)
def _solve6(a, b, x):
    """Solve ``a x = b`` (6x6) by Gaussian elimination with partial pivoting.

    ``a`` and ``b`` are overwritten. Returns False when a pivot is negligible (singular).
    """
    n = 6
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(a[i, j]))
    if not scale > 0.0:
        return False
    for c in range(n):
        p = c
        for i in range(c + 1, n):
            if abs(a[i, c]) > abs(a[p, c]):
                p = i
        if abs(a[p, c]) <= 1e-13 * scale:
            return False
        if p != c:
            for j in range(n):
                a[c, j], a[p, j] = a[p, j], a[c, j]
            b[c], b[p] = b[p], b[c]
        for i in range(c + 1, n):
            f = a[i, c] / a[c, c]
            for j in range(c, n):
                a[i, j] -= f * a[c, j]
            b[i] -= f * b[c]
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= a[i, j] * x[j]
        x[i] = acc / a[i, i]
    return True


@numba.njit(cache=True)
def lengths_run(joints, h0, poses):
    """Leg lengths of N poses: ``poses`` (N, 6) -> (N, 6) metres."""
    n = poses.shape[0]
    out = np.empty((n, 6))
    r = np.empty((3, 3))
    arm = np.empty((6, 3))
    vec = np.empty((6, 3))
    for k in range(n):
        _legs(joints, h0, poses[k], r, arm, vec, out[k])
    return out


@numba.njit(cache=True)
def jacobian_run(joints, h0, poses):
    """Length Jacobians of N poses: ``poses`` (N, 6) -> (N, 6, 6)."""
    n = poses.shape[0]
    out = np.empty((n, 6, 6))
    r = np.empty((3, 3))
    arm = np.empty((6, 3))
    vec = np.empty((6, 3))
    lengths = np.empty(6)
    for k in range(n):
        _legs(joints, h0, poses[k], r, arm, vec, lengths)
        _jacobian(poses[k], arm, vec, lengths, out[k])
    return out


@numba.njit(cache=True)
def rates_run(joints, h0, poses, pose_rates):
    """Leg length rates (N, 6) m/s of N poses (N, 6) moving at ``pose_rates`` (N, 6)."""
    n = poses.shape[0]
    out = np.empty((n, 6))
    r = np.empty((3, 3))
    arm = np.empty((6, 3))
    vec = np.empty((6, 3))
    lengths = np.empty(6)
    jac = np.empty((6, 6))
    for k in range(n):
        _legs(joints, h0, poses[k], r, arm, vec, lengths)
        _jacobian(poses[k], arm, vec, lengths, jac)
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += jac[i, j] * pose_rates[k, j]
            out[k, i] = acc
    return out


@numba.njit(cache=True)
def fk_run(joints, h0, targets, q0, tol, max_iter):
    """Newton forward kinematics over N length vectors, each warm-started from the previous.

    Parameters
    ----------
    joints : ndarray, shape (2, 6, 3)
        Base joints, then platform joints.
    h0 : float
        Neutral height, m.
    targets : ndarray, shape (N, 6)
        Leg lengths, m.
    q0 : ndarray, shape (6,)
        Start pose of the first sample.
    tol : float
        Largest allowed length residual, m.
    max_iter : int
        Newton steps allowed per sample.

    Returns
    -------
    poses : ndarray, shape (N, 6)
    failed : int
        -1 on success, otherwise the index of the first sample that failed (later rows unset).
    reason : int
        0 ok, 1 iteration limit, 2 singular Jacobian, 3 no descent (line search failed).
    residual : float
        Largest length residual of the failed sample, m.
    """
    n = targets.shape[0]
    out = np.empty((n, 6))
    q = q0.copy()
    trial = np.empty(6)
    r = np.empty((3, 3))
    arm = np.empty((6, 3))
    vec = np.empty((6, 3))
    lengths = np.empty(6)
    jac = np.empty((6, 6))
    res = np.empty(6)
    dq = np.empty(6)
    for k in range(n):
        _legs(joints, h0, q, r, arm, vec, lengths)
        norm2 = 0.0
        worst = 0.0
        for i in range(6):
            res[i] = lengths[i] - targets[k, i]
            norm2 += res[i] * res[i]
            worst = max(worst, abs(res[i]))
        it = 0
        while not worst <= tol:
            if it >= max_iter:
                return out, k, 1, worst
            it += 1
            _jacobian(q, arm, vec, lengths, jac)
            if not _solve6(jac, res, dq):
                return out, k, 2, worst
            alpha = 1.0
            accepted = False
            for _ in range(_LINE_SEARCH_STEPS):
                for j in range(6):
                    trial[j] = q[j] - alpha * dq[j]
                _legs(joints, h0, trial, r, arm, vec, lengths)
                new2 = 0.0
                new_worst = 0.0
                for i in range(6):
                    d = lengths[i] - targets[k, i]
                    new2 += d * d
                    new_worst = max(new_worst, abs(d))
                if new2 < norm2 or new_worst <= tol:
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                return out, k, 3, worst
            for j in range(6):
                q[j] = trial[j]
            norm2 = new2
            worst = 0.0
            for i in range(6):
                res[i] = lengths[i] - targets[k, i]
                worst = max(worst, abs(res[i]))
        for j in range(6):
            out[k, j] = q[j]
    return out, -1, 0, 0.0


@numba.njit(cache=True)
def _within(lengths, lmin, lmax):
    for i in range(6):
        if not (lmin <= lengths[i] <= lmax):
            return False
    return True


@numba.njit(cache=True)
def _rates_ok(lengths, lprev, dt, rmax):
    # The rate tested is computed exactly as the rate reported, so the bound holds bit-exactly.
    for i in range(6):
        if not abs((lengths[i] - lprev[i]) / dt) <= rmax:
            return False
    return True


# error_model='numpy': no zero-division checks per leg (limit_valid admits only dt > 0).
@numba.njit(cache=True, error_model='numpy')
def limit_run(joints, limits, poses, dt_s, state):
    """Limit a block of commanded poses; the one kernel behind stream and batch.

    Parameters
    ----------
    joints : ndarray, shape (2, 6, 3)
        Base joints, then platform joints, m.
    limits : ndarray, shape (4,)
        ``[neutral_height_m, min_length_m, max_length_m, max_rate_m_s]``.
    poses : ndarray, shape (N, 6)
        Commanded poses relative to neutral (m, rad).
    dt_s : ndarray, shape (N,)
        Interval before each sample, s (entry 0: since the state was set).
    state : ndarray, shape (12,)
        Previous limited pose, then its six lengths; updated in place.

    Returns
    -------
    ndarray, shape (N, 22)
        Per sample: limited pose (6), lengths m (6), rates m/s (6), cut report (4).

    Notes
    -----
    Per sample: :func:`limit_valid` (else :func:`limit_hold`), the commanded lengths,
    :func:`limit_passes` and :func:`limit_accept`, else :func:`limit_cut`. The washout fitness
    runs the same sequence (with the rotation it already has); each step is one function
    here. (One function for the whole sequence, called per sample, measured twice as slow in
    numba as these small inlined pieces.)
    """
    h0, lmin, lmax, rmax = limits[0], limits[1], limits[2], limits[3]
    n = poses.shape[0]
    out = np.empty((n, 22))
    r = np.empty((3, 3))
    arm = np.empty((6, 3))
    vec = np.empty((6, 3))
    lengths = np.empty(6)
    work = np.empty((7, 6))
    pose = np.empty(6)
    row = np.empty(22)
    for k in range(n):
        for j in range(6):
            pose[j] = poses[k, j]
        dt = dt_s[k]
        if not limit_valid(pose, dt):
            limit_hold(state, row)
        else:
            _legs(joints, h0, pose, r, arm, vec, lengths)
            if limit_passes(lengths, state, dt, lmin, lmax, rmax, row):
                limit_accept(pose, lengths, state, row)
            else:
                limit_cut(joints, limits, pose, dt, state, r, arm, vec, lengths, work, row)
        for j in range(22):
            out[k, j] = row[j]
    return out


@numba.njit(cache=True, inline='always')
def limit_valid(pose, dt):
    """Whether a commanded pose and its interval can be limited at all (finite, dt > 0)."""
    valid = math.isfinite(dt) and dt > 0.0
    for j in range(6):
        valid = valid and math.isfinite(pose[j])
    return valid


@numba.njit(cache=True, inline='always')
def limit_hold(state, out):
    """An unusable sample: hold the last limited pose (always feasible) at zero rate."""
    for j in range(6):
        out[j] = state[j]
        out[6 + j] = state[6 + j]
        out[12 + j] = 0.0
    out[18], out[19], out[20], out[21] = 0.0, 0.0, 0.0, 1.0


@numba.njit(cache=True, inline='always')
def limit_passes(lengths, state, dt, lmin, lmax, rmax, out):
    """Whether the commanded ``lengths`` (6,) are inside the length and rate limits; their
    rates go to ``out[12:18]`` (the row's rates, kept by :func:`limit_accept`)."""
    # The rate tested is the rate reported, so the bound holds bit-exactly.
    ok = True
    inv_dt = 1.0 / dt
    for i in range(6):
        rate = (lengths[i] - state[6 + i]) * inv_dt
        out[12 + i] = rate
        ok = ok and lmin <= lengths[i] <= lmax and abs(rate) <= rmax
    return ok


@numba.njit(cache=True, inline='always')
def limit_accept(pose, lengths, state, out):
    """The commanded pose passes unchanged: ``out`` (22,) row (its rates written by
    :func:`limit_passes`) and the new ``state``."""
    for j in range(6):
        out[j] = pose[j]
        out[6 + j] = lengths[j]
        state[j] = pose[j]
        state[6 + j] = lengths[j]
    out[18], out[19], out[20], out[21] = 1.0, 1.0, 1.0, 0.0


@numba.njit(cache=True)
def limit_cut(joints, limits, pose, dt, state, r, arm, vec, lengths, work, out):
    """Cut a valid commanded pose whose ``lengths`` (6,) break a limit (eq. 7 and the rate).

    Policy (module docstring): (b) translation toward neutral first, keeping the angles; if the
    angles alone are out of reach, scale them too at zero translation; then (c) the largest step
    from the previous limited pose that keeps the rates. ``out`` (22,) receives the row of
    :func:`limit_run`; ``state`` (12,) is updated. Work arrays ``r`` (3, 3), ``arm``, ``vec``
    (6, 3), ``work`` (7, 6).
    """
    h0, lmin, lmax, rmax = limits[0], limits[1], limits[2], limits[3]
    target, lt, base, step, lc = work[0], work[1], work[3], work[4], work[5]
    prev = state[0:6]
    lprev = state[6:12]
    for j in range(6):
        target[j] = pose[j]
        lt[j] = lengths[j]
    t_scale = 1.0
    r_scale = 1.0
    if not _within(lt, lmin, lmax):
        # (b) translation toward neutral first, angles kept (tilt coordination survives).
        for j in range(3):
            base[j], step[j] = 0.0, pose[j]
            base[3 + j], step[3 + j] = pose[3 + j], 0.0
        _legs(joints, h0, base, r, arm, vec, lc)
        if _within(lc, lmin, lmax):
            for j in range(6):
                target[j] = base[j]
                lt[j] = lc[j]
            # the angles are fixed here: r holds their rotation for every candidate
            t_scale = _bisect(joints, h0, lmin, lmax, rmax, base, step, True, lprev, dt,
                              False, r, arm, vec, work)
        else:
            # Even the angles alone are out of reach: scale them too, at zero translation.
            t_scale = 0.0
            for j in range(3):
                base[j], step[j] = 0.0, 0.0
                base[3 + j], step[3 + j] = 0.0, pose[3 + j]
            for j in range(6):
                target[j] = 0.0
            _legs(joints, h0, target, r, arm, vec, lt)
            r_scale = _bisect(joints, h0, lmin, lmax, rmax, base, step, False, lprev, dt,
                              False, r, arm, vec, work)
    # (c) rate limit: the largest step from the previous limited pose toward the target.
    fraction = 1.0
    if not _rates_ok(lt, lprev, dt, rmax):
        for j in range(6):
            base[j], step[j] = prev[j], target[j] - prev[j]
            target[j] = prev[j]
            lt[j] = lprev[j]
        fraction = _bisect(joints, h0, lmin, lmax, rmax, base, step, False, lprev, dt, True,
                           r, arm, vec, work)
    for j in range(6):
        out[j] = target[j]
        out[6 + j] = lt[j]
        out[12 + j] = (lt[j] - lprev[j]) / dt
    for j in range(6):
        prev[j] = target[j]
        lprev[j] = lt[j]
    out[18], out[19], out[20], out[21] = t_scale, r_scale, fraction, 0.0


@numba.njit(cache=True)
def _bisect(joints, h0, lmin, lmax, rmax, base, step, rotation_fixed, lprev, dt, rates, r, arm,
            vec, work):
    """The largest ``s`` in [0, 1] (to ``_BISECTION_STEPS`` halvings) with the pose
    ``base + s step`` inside the length limits (and, with ``rates``, the rate limits from
    ``lprev`` over ``dt``); ``s = 0`` must be. On entry ``work[0]`` and ``work[1]`` hold the
    pose at ``s = 0`` and its lengths; on return the pose found and its lengths. ``work[2]`` and
    ``work[5]`` are scratch. ``rotation_fixed``: the angles do not change with ``s`` and ``r``
    holds their rotation (no trigonometry).
    """
    target, lt, cand, lc = work[0], work[1], work[2], work[5]
    lo, hi = 0.0, 1.0
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        for j in range(6):
            cand[j] = base[j] + mid * step[j]
        if rotation_fixed:
            _legs_rotated(joints, h0, cand, r, arm, vec, lc)
        else:
            _legs(joints, h0, cand, r, arm, vec, lc)
        if _within(lc, lmin, lmax) and (not rates or _rates_ok(lc, lprev, dt, rmax)):
            lo = mid
            for j in range(6):
                target[j] = cand[j]
                lt[j] = lc[j]
        else:
            hi = mid
    return lo


# ---------------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class PlatformGeometry:
    """Joint layout and actuator limits of a six-actuator Stewart platform.

    Attributes
    ----------
    base_joints_m : ndarray, shape (6, 3)
        Lower joint of each leg in the base frame (origin at the base centre, z up), m.
    platform_joints_m : ndarray, shape (6, 3)
        Upper joint of each leg in the platform frame (origin at the upper platform centre,
        the paper's common washout position), m.
    neutral_height_m : float
        Height of the platform origin above the base origin at the neutral pose, m.
    min_length_m, max_length_m : float
        Joint-to-joint actuator length limits (eq. 7), m.
    max_rate_m_s : float
        Largest actuator speed, m/s.

    Raises
    ------
    GeometryError
        Non-finite values, wrong shapes, coincident joints, ``min_length_m >= max_length_m``,
        ``max_rate_m_s <= 0``, a neutral pose whose lengths are not strictly inside the limits,
        or a (nearly) singular Jacobian at neutral.

    Notes
    -----
    Row ``i`` of both joint arrays is actuator ``leg_{i+1}`` (see :data:`LEG_NAMES`).
    """

    base_joints_m: np.ndarray
    platform_joints_m: np.ndarray
    neutral_height_m: float
    min_length_m: float
    max_length_m: float
    max_rate_m_s: float

    def __post_init__(self):
        arrays = {}
        for name in ('base_joints_m', 'platform_joints_m'):
            try:
                v = np.array(getattr(self, name), dtype=float)
            except (TypeError, ValueError) as exc:
                raise GeometryError(f'{name} must be a (6, 3) array of metres: {exc}') from None
            if v.shape != (6, 3):
                raise GeometryError(
                    f'{name} must have shape (6, 3) (one row x, y, z per leg), got {v.shape}')
            if not np.all(np.isfinite(v)):
                raise GeometryError(f'{name} has NaN or Inf entries; give finite metres')
            v.setflags(write=False)
            arrays[name] = v
        scalars = {}
        for name in ('neutral_height_m', 'min_length_m', 'max_length_m', 'max_rate_m_s'):
            try:
                s = float(getattr(self, name))
            except (TypeError, ValueError):
                raise GeometryError(f'{name} must be a number, got '
                                    f'{getattr(self, name)!r}') from None
            if not math.isfinite(s):
                raise GeometryError(f'{name} is {s}; give a finite value')
            scalars[name] = s
        for name, v in {**arrays, **scalars}.items():
            object.__setattr__(self, name, v)
        for name, v in arrays.items():
            d = np.linalg.norm(v[:, None, :] - v[None, :, :], axis=-1)
            i, j = np.nonzero(np.triu(d < _COINCIDENT_M, 1))
            if i.size:
                raise GeometryError(
                    f'{name}: joints of {LEG_NAMES[i[0]]} and {LEG_NAMES[j[0]]} coincide '
                    f'({d[i[0], j[0]]:.3g} m apart); move them at least {_COINCIDENT_M} m apart '
                    '(with from_radii: use a joint spacing strictly between 0 and 120 deg)')
        if not self.neutral_height_m > 0.0:
            raise GeometryError(
                f'neutral_height_m = {self.neutral_height_m} m; the platform must sit above the '
                'base (give a positive height)')
        if not self.min_length_m > 0.0:
            raise GeometryError(f'min_length_m = {self.min_length_m} m; give a positive length')
        if not self.min_length_m < self.max_length_m:
            raise GeometryError(
                f'min_length_m = {self.min_length_m} m is not below max_length_m = '
                f'{self.max_length_m} m; give min_length_m < max_length_m')
        if not self.max_rate_m_s > 0.0:
            raise GeometryError(
                f'max_rate_m_s = {self.max_rate_m_s} m/s; give a positive actuator speed')
        joints = np.ascontiguousarray(np.stack([self.base_joints_m, self.platform_joints_m]))
        limits = np.array([self.neutral_height_m, self.min_length_m, self.max_length_m,
                           self.max_rate_m_s])
        # Kernel arguments, packed once so that per-call overhead stays small.
        object.__setattr__(self, '_joints', joints)
        object.__setattr__(self, '_limits', limits)
        neutral = lengths_run(joints, self.neutral_height_m, np.zeros((1, 6)))[0]
        neutral.setflags(write=False)
        object.__setattr__(self, '_neutral_lengths', neutral)
        bad = np.nonzero(~((neutral > self.min_length_m) & (neutral < self.max_length_m)))[0]
        if bad.size:
            raise GeometryError(
                'neutral pose is not strictly inside the actuator limits: '
                + ', '.join(f'{LEG_NAMES[i]} = {neutral[i]:.4f} m' for i in bad)
                + f' outside ({self.min_length_m}, {self.max_length_m}) m; change '
                'neutral_height_m, the joints, or min_length_m/max_length_m')
        jac = jacobian_run(joints, self.neutral_height_m, np.zeros((1, 6)))[0]
        # Angular columns are m/rad; divide by the platform size to compare them with the
        # dimensionless translation columns.
        size = max(float(np.mean(np.linalg.norm(self.platform_joints_m, axis=1))), 1e-9)
        cond = np.linalg.cond(jac * np.r_[1.0, 1.0, 1.0, 1.0 / size, 1.0 / size, 1.0 / size])
        if not cond < _MAX_NEUTRAL_CONDITION:
            raise GeometryError(
                f'the length Jacobian at neutral is singular or ill-conditioned (condition '
                f'number {cond:.3g}); the legs cannot hold all six degrees of freedom. Change '
                'the joints so that the legs are not parallel or meeting in a line (e.g. rotate '
                'the platform joint pairs 60 deg against the base pairs)')

    @classmethod
    def from_radii(cls, base_radius_m, base_joint_spacing_rad, platform_radius_m,
                   platform_joint_spacing_rad, neutral_height_m, min_length_m, max_length_m,
                   max_rate_m_s):
        """Semi-regular hexagon layout: three joint pairs on a circle, pairs 120 deg apart.

        With leg index ``k = 0..5`` (actuator ``leg_{k+1}``), pair ``p = k // 2`` and side
        ``s = -1`` for even ``k``, ``+1`` for odd ``k``, the joints lie in the planes z = 0 of
        their frames at the azimuths (from +x toward +y)

        .. math::

            \\alpha_{b,k} = p \\cdot 120^\\circ + s\\,\\sigma_b / 2, \\qquad
            \\alpha_{p,k} = p \\cdot 120^\\circ + s\\,(60^\\circ - \\sigma_p / 2),

        with :math:`\\sigma_b, \\sigma_p` the base and platform joint spacings. So base pairs are
        centred at 0, 120, 240 deg, platform pairs at 60, 180, 300 deg (rotated 60 deg against
        the base pairs), and each leg runs from a base joint to the nearer joint of the
        neighbouring platform pair: the legs of a base pair splay to two different platform
        pairs and the legs cross over in the usual zig-zag. ``leg_1`` starts at
        :math:`-\\sigma_b/2` and ends at :math:`-60^\\circ + \\sigma_p/2`; ``leg_2`` starts at
        :math:`+\\sigma_b/2` and ends at :math:`60^\\circ - \\sigma_p/2`; and so on
        counter-clockwise. The layout is mirror-symmetric about the x-z plane.

        Parameters
        ----------
        base_radius_m, platform_radius_m : float
            Radii of the joint circles, m.
        base_joint_spacing_rad, platform_joint_spacing_rad : float
            Angle between the two joints of a pair, rad (strictly between 0 and 2 pi / 3).
        neutral_height_m, min_length_m, max_length_m, max_rate_m_s : float
            See the class attributes.
        """
        k = np.arange(6)
        pair = k // 2
        side = np.where(k % 2 == 0, -1.0, 1.0)
        third = 2.0 * np.pi / 3.0
        az_b = pair * third + side * 0.5 * float(base_joint_spacing_rad)
        az_p = pair * third + side * (np.pi / 3.0 - 0.5 * float(platform_joint_spacing_rad))
        base = float(base_radius_m) * np.column_stack([np.cos(az_b), np.sin(az_b), np.zeros(6)])
        plat = float(platform_radius_m) * np.column_stack(
            [np.cos(az_p), np.sin(az_p), np.zeros(6)])
        return cls(base, plat, neutral_height_m, min_length_m, max_length_m, max_rate_m_s)

    @classmethod
    def default(cls):
        """A plausible mid-size six-actuator motion simulator.

        ``from_radii`` with base radius 1.0 m, base joint spacing 20 deg, platform radius
        0.7 m, platform joint spacing 20 deg, actuators 1.10 m to 1.55 m joint to joint
        (0.45 m stroke), 0.5 m/s top speed, and the neutral height chosen so that every
        actuator sits at mid-stroke (1.325 m) at neutral: about 1.157 m (each leg's horizontal
        base-to-platform joint distance is about 0.646 m). One axis at a time the workspace
        spans about -0.43/+0.41 m surge, +-0.39 m sway, -0.27/+0.25 m heave, +-21.6 deg roll,
        -22.6/+21.5 deg pitch and +-32 deg yaw; the scaled length Jacobian at neutral has a
        condition number of about 2.6.
        """
        base_r, plat_r = 1.0, 0.7
        spacing = np.deg2rad(20.0)
        lmin, lmax = 1.10, 1.55
        # Horizontal base-to-platform joint distance (z = 0 in both frames at neutral), then
        # the height that puts the legs at mid-stroke.
        az_b = -0.5 * spacing
        az_p = -np.pi / 3.0 + 0.5 * spacing
        horizontal = np.hypot(plat_r * np.cos(az_p) - base_r * np.cos(az_b),
                              plat_r * np.sin(az_p) - base_r * np.sin(az_b))
        mid = 0.5 * (lmin + lmax)
        h0 = float(np.sqrt(mid * mid - horizontal * horizontal))
        return cls.from_radii(base_r, spacing, plat_r, spacing, h0, lmin, lmax, 0.5)

    @property
    def neutral_lengths_m(self):
        """Actuator lengths at the neutral pose, shape (6,), m."""
        return self._neutral_lengths

    @property
    def stroke_m(self):
        """Usable actuator stroke ``max_length_m - min_length_m``, m."""
        return self.max_length_m - self.min_length_m


# ---------------------------------------------------------------------------------------------
# Vectorised functions
# ---------------------------------------------------------------------------------------------

def _as_rows(values, name, width=6):
    """Input as contiguous float rows (N, width), plus whether a single row was given."""
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f'{name} must be numeric, shape ({width},) or (N, {width}): {exc}') \
            from None
    single = a.ndim == 1
    if a.ndim not in (1, 2) or a.shape[-1] != width:
        raise InputError(f'{name} must have shape ({width},) or (N, {width}), got {a.shape}')
    return np.ascontiguousarray(a.reshape(-1, width)), single


def _finite(a, name):
    if not np.all(np.isfinite(a)):
        bad = int(np.nonzero(~np.all(np.isfinite(a), axis=1))[0][0])
        raise InputError(f'{name} has NaN or Inf entries (first at row {bad}); give finite '
                         'values')


def rotation_matrix(roll, pitch, yaw):
    """Rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, shape (3, 3); angles in rad."""
    r = np.empty((3, 3))
    _rotation(float(roll), float(pitch), float(yaw), r)
    return r


def rotation_matrices(euler_rad):
    """Batch form of :func:`rotation_matrix`: ``euler_rad`` (N, 3) roll, pitch, yaw -> (N, 3, 3).
    """
    e, _ = _as_rows(euler_rad, 'euler_rad', 3)
    r, p, y = e[:, 0], e[:, 1], e[:, 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
        np.stack([-sp, cp * sr, cp * cr], axis=-1),
    ], axis=-2)


def euler_rate_matrix(roll, pitch, yaw):
    """Matrix ``E`` (3, 3) with ``omega = E @ [rolldot, pitchdot, yawdot]`` (base frame, rad/s).

    Its columns are the axes of the three elementary turns: ``Rz Ry e_x``, ``Rz e_y``, ``e_z``.
    Roll does not enter; it is an argument for symmetry with :func:`rotation_matrix`.
    """
    cp, sp, cy, sy = math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def leg_lengths(geometry, poses):
    """Actuator lengths (inverse kinematics).

    Parameters
    ----------
    geometry : PlatformGeometry
    poses : array_like, shape (6,) or (N, 6)
        ``[x, y, z, roll, pitch, yaw]`` relative to neutral, m and rad.

    Returns
    -------
    ndarray, shape (6,) or (N, 6)
        Joint-to-joint lengths of ``leg_1..leg_6``, m.
    """
    q, single = _as_rows(poses, 'poses')
    _finite(q, 'poses')
    out = lengths_run(geometry._joints, geometry.neutral_height_m, q)
    return out[0] if single else out


def length_jacobian(geometry, poses):
    """Jacobian ``d l / d q`` of the lengths w.r.t. the pose, shape (6, 6) or (N, 6, 6).

    Columns 0-2 are dimensionless (m/m), columns 3-5 in m/rad (per Euler angle).
    """
    q, single = _as_rows(poses, 'poses')
    _finite(q, 'poses')
    out = jacobian_run(geometry._joints, geometry.neutral_height_m, q)
    return out[0] if single else out


def leg_rates(geometry, poses, pose_rates):
    """Actuator length rates, m/s, of poses moving at the given pose rates.

    Parameters
    ----------
    geometry : PlatformGeometry
    poses : array_like, shape (6,) or (N, 6)
        m and rad.
    pose_rates : array_like, same shape
        ``[xdot, ydot, zdot, rolldot, pitchdot, yawdot]``, m/s and rad/s (Euler-angle rates).

    Returns
    -------
    ndarray, shape (6,) or (N, 6)
        ``u_i . (p_dot + omega x R a_i)`` with ``omega = E(q) @ euler_rates``.
    """
    q, single = _as_rows(poses, 'poses')
    qd, single_rate = _as_rows(pose_rates, 'pose_rates')
    if q.shape != qd.shape:
        raise InputError(f'poses {q.shape} and pose_rates {qd.shape} must have the same shape')
    _finite(q, 'poses')
    _finite(qd, 'pose_rates')
    out = rates_run(geometry._joints, geometry.neutral_height_m, q, qd)
    return out[0] if single else out


def _fk_checked(geometry, lengths, initial_pose, tol, max_iter):
    lt, single = _as_rows(lengths, 'lengths')
    _finite(lt, 'lengths')
    q0 = np.zeros(6) if initial_pose is None else np.array(initial_pose, dtype=float)
    if q0.shape != (6,) or not np.all(np.isfinite(q0)):
        raise InputError(f'initial_pose must be 6 finite numbers, got {initial_pose!r}')
    tol = float(tol)
    if not tol > 0.0:
        raise InputError(f'tol = {tol} m; give a positive length tolerance')
    out, failed, reason, residual = fk_run(geometry._joints, geometry.neutral_height_m, lt, q0,
                                           tol, int(max_iter))
    if failed >= 0:
        why = {1: f'no convergence within max_iter = {int(max_iter)} Newton steps',
               2: 'the length Jacobian became singular',
               3: 'Newton steps stopped reducing the residual'}[reason]
        where = '' if single else f' at sample {failed}'
        raise ConvergenceError(
            f'forward kinematics failed{where}: {why} (length residual {residual:.3g} m, '
            f'tol {tol:g} m) for lengths {np.array2string(lt[failed], precision=4)} m. Check '
            f'that the lengths are physical for this geometry (limits {geometry.min_length_m} '
            f'to {geometry.max_length_m} m), give an initial_pose near the answer, or raise '
            'max_iter/tol')
    return out, single


def forward_kinematics(geometry, lengths, initial_pose=None, tol=1e-10, max_iter=50):
    """Pose from six actuator lengths, by Newton's method on the analytic length Jacobian.

    Parameters
    ----------
    geometry : PlatformGeometry
    lengths : array_like, shape (6,)
        Joint-to-joint lengths, m.
    initial_pose : array_like, shape (6,), optional
        Start of the iteration (default neutral). A Stewart platform has several assembly
        modes; Newton converges to the one nearest the start.
    tol : float
        Largest allowed length residual, m.
    max_iter : int
        Newton steps allowed (each with a backtracking line search).

    Returns
    -------
    ndarray, shape (6,)
        ``[x, y, z, roll, pitch, yaw]`` relative to neutral, m and rad.

    Raises
    ------
    ConvergenceError
        When the residual does not fall below ``tol`` (e.g. lengths no pose can have).
    """
    lt = np.asarray(lengths, dtype=float)
    if lt.shape != (6,):
        raise InputError(f'lengths must have shape (6,), got {lt.shape}; for (N, 6) use '
                         'forward_kinematics_batch')
    out, _ = _fk_checked(geometry, lt, initial_pose, tol, max_iter)
    return out[0]


def forward_kinematics_batch(geometry, lengths, initial_pose=None, tol=1e-10, max_iter=50):
    """Forward kinematics of (N, 6) lengths -> (N, 6) poses, warm-starting each sample from the
    previous solution (sample 0 from ``initial_pose``, default neutral).

    Raises
    ------
    ConvergenceError
        Naming the first sample that does not converge.
    """
    out, _ = _fk_checked(geometry, np.atleast_2d(np.asarray(lengths, dtype=float)),
                         initial_pose, tol, max_iter)
    return out


def reachable(geometry, poses):
    """Whether each pose has every actuator length within ``[min_length_m, max_length_m]``.

    Parameters
    ----------
    geometry : PlatformGeometry
    poses : array_like, shape (6,) or (N, 6)

    Returns
    -------
    bool or ndarray of bool, shape (N,)
        False for poses with NaN or Inf entries.
    """
    q, single = _as_rows(poses, 'poses')
    ok_input = np.all(np.isfinite(q), axis=1)
    q = np.where(ok_input[:, None], q, 0.0)
    lengths = lengths_run(geometry._joints, geometry.neutral_height_m, q)
    ok = ok_input & np.all((lengths >= geometry.min_length_m)
                           & (lengths <= geometry.max_length_m), axis=1)
    return bool(ok[0]) if single else ok


# ---------------------------------------------------------------------------------------------
# Limiter
# ---------------------------------------------------------------------------------------------

class LimitedPose(NamedTuple):
    """Output of :class:`PoseLimiter` for one sample (shapes shown) or a block (leading N)."""

    #: Limited pose relative to neutral, (6,), m and rad.
    pose: np.ndarray
    #: Actuator lengths of the limited pose, (6,), m.
    lengths_m: np.ndarray
    #: Length change from the previous limited sample divided by dt, (6,), m/s.
    rates_m_s: np.ndarray
    #: Cut report, (4,): see :data:`CUT_REPORT_FIELDS`.
    report: np.ndarray


class PoseLimiter:
    """Commanded poses -> poses within the actuator length (eq. 7) and rate limits.

    Policy, per sample (pose ``q`` and interval ``dt`` since the previous sample):

    a. If ``q`` is reachable (all lengths in ``[min, max]``) and no leg would move faster
       than ``max_rate``, it passes unchanged, bit for bit.
    b. Otherwise, if ``q`` is not reachable, its translation is scaled toward neutral with the
       angles kept, ``[s x, s y, s z, roll, pitch, yaw]``, so that the tilt-coordination cue
       (sustained specific force) survives and the transient translation cue is what is cut.
       ``s`` is the largest feasible value found by bisection on ``[0, 1]``. If even ``s = 0``
       is infeasible, the translation stays zero and the angles are scaled by the largest
       feasible ``c`` (bisection; ``c = 0`` is neutral, feasible by construction).
    c. Then the rate limit: if some leg of that target would change by more than
       ``max_rate * dt``, the output moves from the previous limited pose toward the target by
       the largest fraction ``f`` (bisection, straight line in pose coordinates) that keeps
       every leg within both the length and the rate limits; ``f = 0`` is the previous pose,
       always feasible.

    Bisection keeps its feasible end (40 halvings, ~1e-12 of the motion), and the rate tested
    is computed exactly as the rate reported, so lengths never leave ``[min, max]`` and
    ``|rate|`` never exceeds ``max_rate``, without tolerance. Feasibility is not convex in
    general; the result is always feasible, and the largest feasible scale when the feasible
    set along the search line is an interval (the usual case).

    After :meth:`reset` the platform is assumed at rest at neutral (or the given pose), so the
    rate limit applies from the first sample: ``dt_s`` of the first sample is the time since
    that rest; a node without a previous stamp should pass its nominal period.

    A sample whose pose has NaN/Inf entries, or whose ``dt`` is not finite and positive, holds
    the previous limited pose (rates 0) and is flagged ``invalid_input = 1`` with the three
    scales 0 (nothing of the command was used).

    Cut report per sample, columns :data:`CUT_REPORT_FIELDS`: ``translation_scale`` ``s``,
    ``rotation_scale`` ``c``, ``rate_fraction`` ``f`` (all in [0, 1]; 1 means uncut), and
    ``invalid_input`` (0 or 1).

    Parameters
    ----------
    geometry : PlatformGeometry
    """

    def __init__(self, geometry):
        self.geometry = geometry
        self._joints = geometry._joints
        self._limits = geometry._limits
        self._pose_buf = np.zeros((1, 6))
        self._dt_buf = np.zeros(1)
        self.reset()

    def reset(self, pose=None):
        """Platform at rest at neutral, or at ``pose`` (shape (6,), must be reachable)."""
        q = np.zeros(6) if pose is None else np.array(pose, dtype=float)
        if q.shape != (6,):
            raise InputError(f'reset pose must have shape (6,), got {q.shape}')
        if not reachable(self.geometry, q):
            raise InputError(f'reset pose {q} is not reachable (NaN/Inf or lengths outside the '
                             'limits); give a reachable pose or None for neutral')
        self._state = np.concatenate([q, leg_lengths(self.geometry, q)])

    @property
    def pose(self):
        """Last limited pose, shape (6,) (a copy)."""
        return self._state[:6].copy()

    @property
    def lengths_m(self):
        """Actuator lengths of the last limited pose, shape (6,), m (a copy)."""
        return self._state[6:].copy()

    def step(self, pose, dt_s):
        """Limit one commanded pose.

        Parameters
        ----------
        pose : array_like, shape (6,)
            Commanded ``[x, y, z, roll, pitch, yaw]`` relative to neutral, m and rad.
        dt_s : float
            Time since the previous sample (or since :meth:`reset`), s.

        Returns
        -------
        LimitedPose
            With shapes (6,), (6,), (6,), (4,).
        """
        # len() rejects scalars and (1, 6) rows that the assignment would broadcast; the
        # assignment rejects the rest. Cheaper than np.shape() on the 1 kHz path.
        try:
            if len(pose) != 6:
                raise ValueError
            self._pose_buf[0] = pose
            self._dt_buf[0] = dt_s
        except (TypeError, ValueError):
            raise InputError(f'pose must have shape (6,) and dt_s be a number, got pose shape '
                             f'{np.shape(pose)} and dt_s {dt_s!r}') from None
        row = limit_run(self._joints, self._limits, self._pose_buf, self._dt_buf,
                        self._state)[0]
        return LimitedPose(row[0:6], row[6:12], row[12:18], row[18:22])

    def run(self, poses, dt_s):
        """Limit a block of commanded poses.

        Parameters
        ----------
        poses : array_like, shape (N, 6)
            m and rad.
        dt_s : array_like, shape (N,)
            Interval before each sample, s (entry 0: since the previous call or the reset).

        Returns
        -------
        LimitedPose
            With shapes (N, 6), (N, 6), (N, 6), (N, 4).
        """
        q, _ = _as_rows(poses, 'poses')
        dt = np.ascontiguousarray(np.asarray(dt_s, dtype=float).reshape(-1))
        if dt.shape[0] != q.shape[0]:
            raise InputError(f'{dt.shape[0]} intervals for {q.shape[0]} poses; give one dt per '
                             'pose')
        out = limit_run(self._joints, self._limits, q, dt, self._state)
        return LimitedPose(out[:, 0:6], out[:, 6:12], out[:, 12:18], out[:, 18:22])
