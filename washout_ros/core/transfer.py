"""Rigid-body transfer of the vehicle's motion from its centre of gravity to another point (eq. 5).

For a point at ``r`` (vehicle body frame, metres, relative to the CG), with the body's angular
velocity :math:`\\omega` and angular acceleration :math:`\\dot\\omega` (body frame):

.. math::

    \\vec f_r = \\vec f_{CG} + \\dot{\\vec\\omega} \\times \\vec r
              + \\vec\\omega \\times (\\vec\\omega \\times \\vec r), \\qquad
    \\vec\\omega_r = \\vec\\omega.

The paper writes this for linear acceleration; gravity is the same at both points, so it holds
unchanged for specific force, which is what an IMU reads (REP-145) and what the washout filter
and the otoliths take. The extra term is linear in ``r``: ``f_r = f_CG + M(t) r`` with
:math:`M = [\\dot\\omega]_\\times + [\\omega]_\\times^2` (:func:`transfer_matrices`), which is
what makes the whole swarm of candidate washout positions cheap to evaluate.

Angular acceleration is not in ``sensor_msgs/Imu``; it is estimated from the sampled angular
velocity by a band-limited derivative :math:`s/(\\tau s + 1)` (:func:`derivative_system`),
discretised exactly like every other filter here (first-order hold, see
:mod:`washout_ros.core.lti`). A bare finite difference would pass the gyro's sample-to-sample
noise, multiplied by the lever arm, straight into the platform; the default corner of 20 Hz is
well above vehicle body motion (below 5 Hz) and costs a lag of about 8 ms.
"""

import numba
import numpy as np

from washout_ros.core.errors import ConfigError
from washout_ros.core.lti import ContinuousSystem

__all__ = ['transfer', 'transfer_matrices', 'skew', 'derivative_system', 'derivative_blocks',
           'cross3', 'transfer_scalars']


@numba.njit(cache=True, inline='always')
def cross3(a0, a1, a2, b0, b1, b2):
    """Cross product of two 3-vectors given as scalars (no allocation in compiled loops)."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True, inline='always')
def transfer_scalars(f0, f1, f2, w0, w1, w2, dw0, dw1, dw2, r0, r1, r2):
    """Eq. 5 for one sample, as scalars: ``f + dw x r + w x (w x r)``."""
    c0, c1, c2 = cross3(w0, w1, w2, r0, r1, r2)
    e0, e1, e2 = cross3(w0, w1, w2, c0, c1, c2)
    a0, a1, a2 = cross3(dw0, dw1, dw2, r0, r1, r2)
    return f0 + a0 + e0, f1 + a1 + e1, f2 + a2 + e2


@numba.njit(cache=True)
def transfer_point(f, w, dw, r, out):
    """Eq. 5 for one sample: ``out = f + dw x r + w x (w x r)``; all arguments (3,)."""
    out[0], out[1], out[2] = transfer_scalars(f[0], f[1], f[2], w[0], w[1], w[2], dw[0], dw[1],
                                              dw[2], r[0], r[1], r[2])


@numba.njit(cache=True)
def _transfer_block(f, w, dw, r, out):
    for k in range(f.shape[0]):
        transfer_point(f[k], w[k], dw[k], r, out[k])


def transfer(specific_force, angular_velocity, angular_acceleration, r):
    """Specific force at the point ``r`` from the motion at the CG (eq. 5).

    Parameters
    ----------
    specific_force, angular_velocity, angular_acceleration : array_like, shape (N, 3)
        At the CG, vehicle body frame: m/s^2, rad/s, rad/s^2.
    r : array_like, shape (3,)
        The point, body frame, metres from the CG.

    Returns
    -------
    ndarray, shape (N, 3)
        Specific force at ``r``, m/s^2 (the angular velocity is the same everywhere).
    """
    f = np.ascontiguousarray(specific_force, dtype=float).reshape(-1, 3)
    w = np.ascontiguousarray(angular_velocity, dtype=float).reshape(-1, 3)
    dw = np.ascontiguousarray(angular_acceleration, dtype=float).reshape(-1, 3)
    out = np.empty_like(f)
    _transfer_block(f, w, dw, np.ascontiguousarray(r, dtype=float).reshape(3), out)
    return out


def skew(v):
    """The cross-product matrix ``[v]_x`` of ``v`` (..., 3), shape (..., 3, 3):
    ``skew(v) @ u == v x u``."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def transfer_matrices(angular_velocity, angular_acceleration):
    """``M(t)`` of shape (N, 3, 3) with ``f_r = f_CG + M r`` for every point ``r``."""
    w = np.asarray(angular_velocity, dtype=float).reshape(-1, 3)
    dw = np.asarray(angular_acceleration, dtype=float).reshape(-1, 3)
    sw = skew(w)
    return skew(dw) + sw @ sw


def _derivative_tau(cutoff_hz):
    cutoff_hz = np.asarray(cutoff_hz, dtype=float)
    if not (np.all(np.isfinite(cutoff_hz)) and np.all(cutoff_hz > 0.0)):
        raise ConfigError('transfer.angular_acceleration_cutoff_hz must be a positive number of '
                          f'hertz (20.0 is a good default), got {cutoff_hz.tolist()}')
    return 1.0 / (2.0 * np.pi * cutoff_hz)


def derivative_system(cutoff_hz, n_axes=3):
    """Band-limited derivative ``s / (tau s + 1)`` per axis, ``tau = 1 / (2 pi cutoff_hz)``.

    Discretised by the trapezoidal rule (:mod:`washout_ros.core.lti`): ``tau`` is close to the
    sample interval, where FOH reads the derivative of a smooth signal late and low.
    """
    a, b, c, d = derivative_blocks(float(cutoff_hz))
    eye = np.eye(n_axes)
    return ContinuousSystem(a[0, 0] * eye, b[0] * eye, c[0, 0] * eye, d[0] * eye, 'tustin')


def derivative_blocks(cutoff_hz):
    """The derivative of one axis, ``(A, B, C, D)`` of shapes (..., 1, 1), (..., 1), (..., 1,
    1), (..., 1) over the shape of ``cutoff_hz`` (the banks of the washout kernel; Tustin)."""
    tau = _derivative_tau(cutoff_hz)[..., None]
    # e' = (u - e) / tau is a first-order low-pass; the derivative estimate is (u - e) / tau.
    return (-1.0 / tau)[..., None], 1.0 / tau, (-1.0 / tau)[..., None], 1.0 / tau
