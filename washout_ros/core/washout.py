"""Classical washout filter (eqs. 1-4) fed with the motion transferred to the washout position.

Per sample, from the vehicle's specific force ``f`` and angular velocity ``w`` at the CG (body
frame, REP-103, ``f = [0, 0, +g]`` at rest):

1. angular acceleration by the band-limited derivative of ``w``
   (:func:`washout_ros.core.transfer.derivative_system`);
2. transfer to the washout position ``r_w`` (eq. 5, :func:`washout_ros.core.transfer.transfer`);
3. translation: the scaled specific force in the cabin's attitude with ``g`` removed (*Gravity*
   below), through the third-order high-pass of eq. 1,
   :math:`\\frac{s^2}{s^2 + 2\\zeta\\omega_n s + \\omega_n^2}\\cdot\\frac{s}{s + \\omega_b}`,
   and integrated twice. The three steps are one strictly proper system,
   :math:`\\frac{s}{(s^2 + 2\\zeta\\omega_n s + \\omega_n^2)(s + \\omega_b)}` from specific force
   to displacement, realised with displacement, velocity and the high-passed acceleration as
   outputs, so there is no separate (drifting) integrator;
4. tilt coordination: ``f_x, f_y`` scaled by the tilt's own gain (``tilt_scale``) through the
   second-order low-pass of eq. 2, turned into the tilt whose gravity component reproduces them
   (eq. 3, see *Signs* below), clipped to ``tilt_max_angle_rad``, its rate limited to
   ``tilt_max_rate_rad_s`` (under the rotation perception threshold, about 3 deg/s, Groen &
   Bles 2004; the paper quotes 5 deg/s from Dagdelen et al. 2009) and its angular acceleration
   to ``tilt_max_acceleration_rad_s2``: the rate toward the target is at most the one it can
   still brake from within the remaining angle, ``sqrt(2 a |e|)``, and changes by at most
   ``a h`` per sample, so a reversal takes ``2 rate / a`` instead of one sample;
5. rotation: the scaled angular velocity through the second-order high-pass of eq. 4 and
   integrated, again one system :math:`\\frac{s}{s^2 + 2\\zeta\\omega_n s + \\omega_n^2}`.

The pose is ``[x, y, z, roll, pitch, yaw]`` of the upper platform centre relative to neutral:
translation from step 3, ``roll = roll_hp + roll_tilt``, ``pitch = pitch_hp + pitch_tilt``,
``yaw = yaw_hp``.

Decisions where the paper is loose
----------------------------------
Gravity
    ``gravity_mode 'reid_nahon'`` (default): the translational channel takes
    ``R(roll, pitch, yaw) f_w - [0, 0, g]``, the specific force at the washout position in the
    cabin's commanded attitude of this sample (rotation channel plus tilt), less gravity, as in
    Reid & Nahon (1985, UTIAS Report 296). Whatever gravity component the cabin's attitude
    already renders is then not cued again as translation: a vehicle resting tilted is rendered
    by the tilt alone. ``'paper'``: the body-frame ``f_w`` with ``g`` removed from ``z``
    (eqs. 1-4 as printed); linear in ``r_w``, but it cues the vehicle's own attitude twice.
Limiting
    The classical washout's "scaling and limiting" block (Reid & Nahon 1985; Nahon & Reid 1990
    use a cubic): each translational and rotational input passes ``L tanh(u / L)`` before its
    high-pass, unity slope for small cues and at most ``L`` for large sustained ones, so a gain
    that renders a lane change well does not drive a long curve or a hard braking into the
    limits. ``L = 0`` switches it off (the default, the paper's linear filter).
Pivot
    ``pivot_mode 'washout_point'`` (default): the cabin moves about the washout point (see the
    class notes). ``'paper'``: the literal step 5, the platform rotates about its own centre
    whatever the washout position; the motion at ``r_w`` still drives the filters.
Signs
    Tilt signs come from physics, not from the paper's eq. 3 (whose frame is not given): with
    REP-103 axes and ``R = Rz(yaw) Ry(pitch) Rx(roll)``, a tilted occupant at rest feels
    :math:`R^T [0, 0, g] = g\\,[-\\sin\\theta,\\ \\cos\\theta\\sin\\varphi,\\
    \\cos\\theta\\cos\\varphi]`. So a sustained ``f_x`` is reproduced by
    ``pitch = -asin(f_x / g)`` (nose up: pushed back into the seat when accelerating) and a
    sustained ``f_y`` by ``roll = asin(f_y / (g cos(pitch)))``; eq. 3 is the small-angle form.
Angular rates
    The high-passed body rate is integrated as the Euler-angle rate (small-angle kinematics, as in
    the paper's Fig. 1); the error is second order in the platform angles (below 1 % at 8 deg).
Initial state
    The translational high-pass and the derivative start at the steady state of the first
    sample (a bag that starts in a sustained manoeuvre does not kick the platform); the tilt
    starts at neutral and ramps in at the rate limit. The rotational high-pass starts settled on
    the first sample's yaw rate (a bag that starts in a curve) but at rest in roll and pitch
    (:func:`settled_rates`): a vehicle cannot sustain a roll or pitch rate, so what the first
    sample has of them is transient, road noise above all. Settled on it, the filter took the
    first sample's noise for a rate held since for ever and its end for a step: on a rough
    road that rolled the cabin by ``|w_0| / (e omega_n)`` (3.4 deg for 0.1 rad/s through the
    0.62 rad/s roll high-pass) for several seconds, a false lateral cue of 0.6 m/s^2 that made
    a 20 s motorway bag worse than standing still (README, "Decisions where the paper is
    loose", start-up).
Discretisation
    Exact first-order hold per sample interval (:mod:`washout_ros.core.lti`): accurate and stable
    at any rate (checked against ``scipy.signal.lsim`` at 100 Hz and 1 kHz in the tests), and
    irregular stamps are handled exactly.

Streaming (:meth:`WashoutFilter.step`) and batch (:meth:`WashoutFilter.run`) run one compiled
kernel, :func:`washout_kernel`, so they agree bit for bit. It steps P copies of the washout at
once (:func:`washout_step`), each with its own washout position and per-axis parameters
(:data:`TABLE_FIELDS`): the filter is the case P = 1, the optimiser's swarm
(:mod:`~washout_ros.core.fitness`) the case of one copy per particle. The design is a pure
function from parameters to coefficients (:func:`washout_banks`, banks of single-input blocks
discretised for every copy at once), the state explicit (:func:`washout_initial_state`).
"""

from collections import OrderedDict
from dataclasses import dataclass, field, fields, replace
import math

import numba
import numpy as np

from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.lti import (
    bank,
    bank_concat,
    bank_entry,
    bank_steady,
    bank_step,
    ContinuousSystem,
)
from washout_ros.core.transfer import cross3, derivative_blocks, transfer_scalars

__all__ = ['WashoutParameters', 'WashoutFilter', 'WashoutOutput', 'washout_system',
           'check_signals', 'block_intervals', 'step_interval', 'tilt_update', 'rotate_zyx',
           'POSE_NAMES', 'STANDARD_GRAVITY', 'GRAVITY_MODES', 'PIVOT_MODES',
           'translation_system', 'attitude_system', 'soft_limit', 'centre_from_washout_point',
           'N_OUT', 'settled_rates']

STANDARD_GRAVITY = 9.80665
POSE_NAMES = ('x', 'y', 'z', 'roll', 'pitch', 'yaw')
#: Choices of the mode fields of :class:`WashoutParameters`; the first is the default.
GRAVITY_MODES = ('reid_nahon', 'paper')
PIVOT_MODES = ('washout_point', 'paper')
_MODES = {'gravity_mode': GRAVITY_MODES, 'pivot_mode': PIVOT_MODES}


def _vec(n, *values):
    return field(default_factory=lambda: np.array(values, dtype=float).reshape(n))


@dataclass(frozen=True)
class WashoutParameters:
    """Parameters of the classical washout, per axis.

    Defaults: the classical tuning (Reid & Nahon 1985, UTIAS Report 296; Nahon & Reid 1990,
    J. Guidance 13(2)) in the form used for ground-vehicle simulators (Stahl et al. 2014, the
    paper's ref. 7): critically damped filters, gains 0.6, tilt at 3 deg/s and 10 deg/s^2,
    no soft limits, Reid & Nahon gravity. A tuning belongs to a platform and its workspace:
    the shipped configuration (``config/washout.yaml``, which ``config/spaag.yaml`` repeats)
    carries the default tuned by ``bench/tune_default.py`` for the default platform, which on
    the bundled manoeuvres beats this one (README, "What the occupants feel").

    Attributes
    ----------
    translation_scale : (3,) gain on specific force x, y, z (dimensionless)
    translation_cutoff_rad_s : (3,) natural frequency of the second-order high-pass, rad/s
    translation_damping_ratio : (3,)
    translation_break_rad_s : (3,) break frequency ``omega_b`` of the first-order high-pass
    tilt_cutoff_rad_s : (2,) low-pass natural frequency for the x (pitch) and y (roll) channel
    tilt_damping_ratio : (2,)
    tilt_max_angle_rad : (2,) tilt-coordination angle limit (pitch, roll), rad
    tilt_max_rate_rad_s : (2,) tilt-coordination rate limit (pitch, roll), rad/s
    translation_limit : (3,) soft limit of the translational channel's input, m/s^2 per axis:
        ``L tanh(u / L)`` (0: none); module doc, *Limiting*
    rotation_limit : (3,) the same for the rotational channel's input, rad/s
    tilt_scale : (2,) gain of the tilt channel on the low-passed specific force x, y
        (dimensionless), independent of ``translation_scale``
    tilt_max_acceleration_rad_s2 : (2,) tilt-coordination angular-acceleration limit (pitch,
        roll), rad/s^2; the tilt brakes in time to stop at its target (module doc)
    rotation_scale : (3,) gain on angular velocity (roll, pitch, yaw rates)
    rotation_cutoff_rad_s : (3,)
    rotation_damping_ratio : (3,)
    angular_acceleration_cutoff_hz : corner of the angular-acceleration estimate, Hz
    gravity_m_s2 : local gravity, m/s^2
    gravity_mode : ``'reid_nahon'`` (default) or ``'paper'`` (module doc, *Gravity*)
    pivot_mode : ``'washout_point'`` (default: the cabin moves about the washout position) or
        ``'paper'`` (the literal step 5: the platform rotates about its own centre)
    """

    # The classical, platform-agnostic tuning; the shipped configs carry the tuned default of
    # the default platform (class doc).
    translation_scale: np.ndarray = _vec(3, 0.6, 0.6, 0.6)
    translation_cutoff_rad_s: np.ndarray = _vec(3, 2.5, 2.5, 4.0)
    translation_damping_ratio: np.ndarray = _vec(3, 1.0, 1.0, 1.0)
    translation_break_rad_s: np.ndarray = _vec(3, 0.25, 0.25, 0.4)
    tilt_cutoff_rad_s: np.ndarray = _vec(2, 2.0, 2.0)
    tilt_damping_ratio: np.ndarray = _vec(2, 1.0, 1.0)
    tilt_max_angle_rad: np.ndarray = _vec(2, 0.2618, 0.2618)
    tilt_max_rate_rad_s: np.ndarray = _vec(2, 0.05236, 0.05236)
    translation_limit: np.ndarray = _vec(3, 0.0, 0.0, 0.0)
    rotation_limit: np.ndarray = _vec(3, 0.0, 0.0, 0.0)
    tilt_scale: np.ndarray = _vec(2, 0.6, 0.6)
    tilt_max_acceleration_rad_s2: np.ndarray = _vec(2, 0.1745, 0.1745)
    rotation_scale: np.ndarray = _vec(3, 0.6, 0.6, 0.6)
    rotation_cutoff_rad_s: np.ndarray = _vec(3, 1.0, 1.0, 1.0)
    rotation_damping_ratio: np.ndarray = _vec(3, 1.0, 1.0, 1.0)
    angular_acceleration_cutoff_hz: float = 20.0
    gravity_m_s2: float = STANDARD_GRAVITY
    gravity_mode: str = 'reid_nahon'
    pivot_mode: str = 'washout_point'

    _SHAPES = {'translation': 3, 'tilt': 2, 'rotation': 3}

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _MODES:
                if value not in _MODES[f.name]:
                    raise ConfigError(f'{f.name} must be one of {", ".join(_MODES[f.name])}, '
                                      f'got {value!r}')
                continue
            if f.name in ('angular_acceleration_cutoff_hz', 'gravity_m_s2'):
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise ConfigError(f'{f.name} must be a number, got {value!r}') from None
                if not (np.isfinite(value) and value > 0.0):
                    raise ConfigError(f'{f.name} must be a positive finite number, got {value}')
                object.__setattr__(self, f.name, value)
                continue
            n = self._SHAPES[f.name.split('_')[0]]
            try:
                arr = np.array(value, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise ConfigError(f'{f.name} must be {n} numbers, got {value!r}') from None
            if arr.size == 1:
                arr = np.repeat(arr, n)
            if arr.shape != (n,):
                raise ConfigError(f'{f.name} must have {n} values (one per axis), got {arr.size}')
            if not np.all(np.isfinite(arr)):
                raise ConfigError(f'{f.name} must be finite, got {arr.tolist()}')
            scale = f.name.endswith('_scale')
            if scale and np.any(arr < 0.0):
                raise ConfigError(f'{f.name} must be >= 0 (0 switches the axis off), '
                                  f'got {arr.tolist()}')
            if f.name.endswith('_limit'):
                if np.any(arr < 0.0):
                    raise ConfigError(f'{f.name} must be >= 0 (0: no limit), got {arr.tolist()}')
                arr.setflags(write=False)
                object.__setattr__(self, f.name, arr)
                continue
            if not scale and np.any(arr <= 0.0):
                raise ConfigError(f'{f.name} must be > 0 on every axis, got {arr.tolist()}')
            arr.setflags(write=False)
            object.__setattr__(self, f.name, arr)
        if np.any(self.tilt_max_angle_rad >= np.pi / 2):
            raise ConfigError('tilt_max_angle_rad must be below pi/2 (a tilt coordination over '
                              f'90 deg is meaningless), got {self.tilt_max_angle_rad.tolist()}')

    def replace(self, **changes):
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)


def _translation_block(scale, wn, zeta, wb):
    # s / ((s^2 + 2 zeta wn s + wn^2)(s + wb)) in controllable form: state [v, v', v''],
    # displacement = v', velocity = v'', high-passed acceleration = v''' (direct feedthrough).
    # Arguments broadcast: (A, B, C, D) of shapes (..., 3, 3), (..., 3), (..., 3, 3), (..., 3).
    scale, wn, zeta, wb = np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                                for v in (scale, wn, zeta, wb)))
    a = np.zeros(scale.shape + (3, 3))
    a[..., 0, 1] = 1.0
    a[..., 1, 2] = 1.0
    a[..., 2, 0] = -(wn * wn * wb)
    a[..., 2, 1] = -(wn * wn + 2.0 * zeta * wn * wb)
    a[..., 2, 2] = -(2.0 * zeta * wn + wb)
    b = np.zeros(scale.shape + (3,))
    b[..., 2] = scale
    return a, b, a.copy(), b.copy()


def _lowpass_block(scale, wn, zeta):
    # wn^2 / (s^2 + 2 zeta wn s + wn^2): (A, B, C, D) of shapes (..., 2, 2), (..., 2),
    # (..., 1, 2), (..., 1)
    scale, wn, zeta = np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                            for v in (scale, wn, zeta)))
    a = np.zeros(scale.shape + (2, 2))
    a[..., 0, 1] = 1.0
    a[..., 1, 0] = -wn * wn
    a[..., 1, 1] = -2.0 * zeta * wn
    b = np.zeros(scale.shape + (2,))
    b[..., 1] = scale
    c = np.zeros(scale.shape + (1, 2))
    c[..., 0, 0] = wn * wn
    return a, b, c, np.zeros(scale.shape + (1,))


def _rotation_block(scale, wn, zeta):
    # s / (s^2 + 2 zeta wn s + wn^2): angle = q', high-passed rate = q''. Shapes as
    # _lowpass_block's, with two outputs.
    a, b, _, _ = _lowpass_block(scale, wn, zeta)
    c = np.zeros(a.shape[:-2] + (2, 2))
    c[..., 0, 1] = 1.0
    c[..., 1, :] = a[..., 1, :]
    d = np.zeros(a.shape[:-2] + (2,))
    d[..., 1] = b[..., 1]
    return a, b, c, d


def _system(block):
    a, b, c, d = block
    return ContinuousSystem(a, b[:, None], c, d[:, None])


def _translation_system(scale, wn, zeta, wb):
    return _system(_translation_block(scale, wn, zeta, wb))


def _lowpass_system(scale, wn, zeta):
    return _system(_lowpass_block(scale, wn, zeta))


def _rotation_system(scale, wn, zeta):
    return _system(_rotation_block(scale, wn, zeta))


def _permute_outputs(system, order):
    return ContinuousSystem(system.A, system.B, system.C[order], system.D[order], system.method)


def _translation_blocks(p):
    return [_translation_system(p.translation_scale[i], p.translation_cutoff_rad_s[i],
                                p.translation_damping_ratio[i], p.translation_break_rad_s[i])
            for i in range(3)]


def _attitude_blocks(p):
    return ([_lowpass_system(p.tilt_scale[i], p.tilt_cutoff_rad_s[i], p.tilt_damping_ratio[i])
             for i in range(2)]
            + [_rotation_system(p.rotation_scale[i], p.rotation_cutoff_rad_s[i],
                                p.rotation_damping_ratio[i]) for i in range(3)])


def translation_system(params):
    """The translational channel (eq. 1 and the double integration) as one system.

    Inputs (3): specific force minus gravity, x, y, z (body frame under ``gravity_mode
    'paper'``, inertial frame under ``'reid_nahon'``). Outputs (9): displacement (3), velocity
    (3), high-passed (scaled) acceleration (3).
    """
    system = ContinuousSystem.block_diag(_translation_blocks(params))
    return _permute_outputs(system, [0, 3, 6, 1, 4, 7, 2, 5, 8])


def attitude_system(params):
    """The tilt low-pass (eq. 2) and the rotational channel (eq. 4) as one system.

    Inputs (5): transferred specific force x, y; angular velocity x, y, z. Outputs (8):
    low-passed, tilt-scaled specific force x, y (2), high-pass angles (3), high-passed rates
    (3). States: the two low-pass blocks first (4), then the rotation blocks.
    """
    system = ContinuousSystem.block_diag(_attitude_blocks(params))
    return _permute_outputs(system, [0, 1, 2, 4, 6, 3, 5, 7])


def washout_system(params):
    """The linear part of the washout as one system (the channels side by side).

    Inputs (8): specific force x, y, z-g into the translational channel, transferred specific
    force x, y (tilt low-pass), angular velocity x, y, z. Outputs (17): displacement (3),
    velocity (3), high-passed acceleration (3), low-passed specific force x, y (2), high-pass
    angles (3), high-passed rates (3). Under ``gravity_mode 'paper'`` the translational input
    is the transferred specific force itself, so this one linear system is the whole linear
    part of the filter; under ``'reid_nahon'`` it is rotated by the cabin attitude first.
    """
    system = ContinuousSystem.block_diag(_translation_blocks(params) + _attitude_blocks(params))
    # block order is (pos, vel, acc) per axis; regroup to pos xyz, vel xyz, acc xyz, ...
    order = [0, 3, 6, 1, 4, 7, 2, 5, 8, 9, 10, 11, 13, 15, 12, 14, 16]
    return _permute_outputs(system, order)


# Column layout of the kernel's output block.
_POSE, _RATE, _ACC, _FW, _DW, _TILT, _TILT_RATE = (
    slice(0, 6), slice(6, 12), slice(12, 15), slice(15, 18), slice(18, 21), slice(21, 23),
    slice(23, 25))
N_OUT = _N_OUT = 25


@numba.njit(cache=True, inline='always')
def _braked_rate(error, rate, rate_max, acc_max, h):
    # The rate toward the target: no faster than rate_max, than the rate it can still brake
    # from within the error at acc_max, or than reaches the target in one step; within
    # acc_max * h of the previous rate, so the angular acceleration never exceeds acc_max. The
    # braking rate of a discrete step h, sqrt((a h / 2)^2 + 2 a |e|) - a h / 2, stops on the
    # target where the continuous sqrt(2 a |e|) would overshoot it by about rate * h / 2.
    half = 0.5 * acc_max * h
    mag = min(rate_max, math.sqrt(half * half + 2.0 * acc_max * abs(error)) - half,
              abs(error) / h)
    wanted = mag if error >= 0.0 else -mag
    return min(max(wanted, rate - acc_max * h), rate + acc_max * h)


@numba.njit(cache=True, inline='always')
def _inside(limit, margin):
    return limit - margin if margin < 0.01 * limit else limit


@numba.njit(cache=True, inline='always')
def tilt_update(lp_x, lp_y, gravity, max_pitch, max_roll, rate_pitch, rate_roll, acc_pitch,
                acc_roll, h, roll, pitch, roll_rate, pitch_rate):
    """Tilt coordination for one sample: the new ``(roll, pitch, roll_rate, pitch_rate)``.

    The target is the tilt whose gravity component equals the low-passed specific force
    ``(lp_x, lp_y)``, clipped to the max angles; the tilt (rad) moves toward it over ``h`` s
    with its rate (rad/s) at most the max rates and its rate change at most the max
    accelerations times ``h`` (the ``tilt.*`` parameters, per axis). ``h`` 0: no motion (first
    sample).
    """
    sp = min(max(lp_x / gravity, -1.0), 1.0)
    pitch_target = -math.asin(sp)
    cp = math.cos(pitch_target)
    sr = min(max(lp_y / (gravity * cp), -1.0), 1.0)
    roll_target = math.asin(sr)
    # A braking tilt lands within acc h^2 / 8 past its target (its last step cannot always be
    # a whole deceleration step): aim that much inside the angle limit. Where that is not small
    # (a huge acceleration limit, a long interval) the step lands exactly or the clip below
    # catches it.
    roll_max = _inside(max_roll, 0.125 * acc_roll * h * h)
    pitch_max = _inside(max_pitch, 0.125 * acc_pitch * h * h)
    roll_target = min(max(roll_target, -roll_max), roll_max)
    pitch_target = min(max(pitch_target, -pitch_max), pitch_max)
    if h <= 0.0:
        return roll, pitch, 0.0, 0.0
    roll_rate = _braked_rate(roll_target - roll, roll_rate, rate_roll, acc_roll, h)
    pitch_rate = _braked_rate(pitch_target - pitch, pitch_rate, rate_pitch, acc_pitch, h)
    # never past the angle limit, even after a long interval (a stamp gap) left a rate behind
    inv_h = 1.0 / h
    moved = min(max(roll + roll_rate * h, -max_roll), max_roll)
    roll_rate = (moved - roll) * inv_h
    roll = moved
    moved = min(max(pitch + pitch_rate * h, -max_pitch), max_pitch)
    pitch_rate = (moved - pitch) * inv_h
    return roll, moved, roll_rate, pitch_rate


def settled_rates(w0):
    """The rotational input the rotation high-pass starts settled on, from the first sample's
    ``[roll, pitch, yaw]`` rates: the yaw rate (a turn can be sustained), roll and pitch zero
    (they cannot: module doc, *Initial state*). ``w0`` may carry leading axes."""
    settled = np.array(w0, dtype=float)
    settled[..., :2] = 0.0
    return settled


@numba.njit(cache=True, inline='always')
def soft_limit(u, limit):
    """``limit tanh(u / limit)``: unity slope at 0, never beyond ``limit``; ``limit`` 0: ``u``.

    ``tanh |z| = -t / (t + 2)`` with ``t = expm1(-2 |z|)``, glibc's own formula for ``tanh``
    below 1 (within 3 ulp of ``math.tanh`` everywhere, test_washout), inlined: a third faster
    than the libm call, which the optimiser's swarm makes three times per copy and sample.
    """
    if limit > 0.0:
        z = u / limit
        t = math.expm1(-2.0 * abs(z))
        a = limit * (-t / (t + 2.0))
        return a if z >= 0.0 else -a
    return u


@numba.njit(cache=True, inline='always')
def rotate_zyx(roll, pitch, yaw, v):
    """``Rz(yaw) Ry(pitch) Rx(roll) v`` for a 3-vector ``v``, as three scalars."""
    return rotate_trig(np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw),
                       np.sin(yaw), v[0], v[1], v[2])


@numba.njit(cache=True, inline='always')
def rotate_trig(cr, sr, cp, sp, cy, sy, v0, v1, v2):
    """:func:`rotate_zyx` from the angles' cosines and sines."""
    return ((cy * cp * v0 + (cy * sp * sr - sy * cr) * v1 + (cy * sp * cr + sy * sr) * v2),
            (sy * cp * v0 + (sy * sp * sr + cy * cr) * v1 + (sy * sp * cr - cy * sr) * v2),
            -sp * v0 + cp * sr * v1 + cp * cr * v2)


@numba.njit(cache=True)
def washout_scratch(state):
    """Scratch of :func:`washout_step` for the copies of ``state``
    (:func:`washout_initial_state`); its last entry (P, 6) holds, after a step, the cosines and
    sines of each copy's commanded roll, pitch and yaw."""
    n_p, n_r = state[8].shape[0], state[4].shape[2]
    return (np.zeros((3, 1)), np.zeros((3, 1)), np.zeros((2, n_p)), np.zeros((2, n_p)),
            np.zeros((3, n_r)), np.zeros((6, n_r)), np.zeros((3, n_p)), np.zeros((9, n_p)),
            np.zeros((n_p, 6)))


@numba.njit(cache=True, inline='always')
def washout_step(banks, j, dt, f, w, k, copies, inertial, state, scratch, propagate, o):
    """The whole washout for one sample of P copies (state updated in place); module doc.

    ``banks``: the derivative, tilt low-pass, rotation and translation banks
    (:func:`washout_banks`), ``j`` this sample's interval entry, ``dt`` its length (s); ``f[k]``,
    ``w[k]`` (``f``, ``w`` (N, 3)) the vehicle's specific force and angular velocity at the CG
    (the same for every copy; read by index: a view of an array the threads share would make
    them contend for its reference count). ``copies``:
    ``(r, offset, limits, soft)`` (:func:`washout_copies`): per copy the washout position
    (P, 3), its offset from the platform centre (P, 3; zero under ``pivot_mode 'paper'``),
    gravity and the tilt's max angle, rate and acceleration (P, 7; each (pitch, roll)) and the
    soft input limits (P, 6; translation, then rotation; 0 for none). ``inertial``: the
    translational channel takes the specific force in the cabin's attitude (``gravity_mode
    'reid_nahon'``). ``state``: the four banks' states and previous inputs, tilt [roll,
    pitch] (P, 2) and its rate (P, 2) (:func:`washout_initial_state`); the rotation bank's
    state has one copy where every copy's rotational channel is the same (:func:`washout_banks`),
    and is then stepped once for all. ``o`` (P, 25) receives per copy: pose (6), pose rate (6),
    high-passed acceleration (3), specific force at the washout position (3), angular
    acceleration (3), tilt [roll, pitch] (2) and its rate (2). The copies are innermost in the
    banks, so a swarm of them vectorises.
    """
    deriv, low, rot, trans = banks
    x_d, u_d_prev, x_l, u_l_prev, x_r, u_r_prev, x_t, u_t_prev, tilt, tilt_rate = state
    u_d, y_d, u_l, y_l, u_r, y_r, u_t, y_t, cs = scratch
    r, offset, limits, soft = copies
    n_p = r.shape[0]
    n_r = x_r.shape[2]
    f0, f1, f2 = f[k, 0], f[k, 1], f[k, 2]
    w0, w1, w2 = w[k, 0], w[k, 1], w[k, 2]
    # the angular acceleration, one for all copies
    u_d[0, 0], u_d[1, 0], u_d[2, 0] = w0, w1, w2
    bank_step(deriv, j, u_d, x_d, u_d_prev, propagate, y_d)
    dw0, dw1, dw2 = y_d[0, 0], y_d[1, 0], y_d[2, 0]
    # the rotational high-pass: its input is the vehicle's angular velocity alone, so copies
    # whose rotational channel is the same share one (n_r 1)
    for q in range(n_r):
        u_r[0, q] = soft_limit(w0, soft[q, 3])
        u_r[1, q] = soft_limit(w1, soft[q, 4])
        u_r[2, q] = soft_limit(w2, soft[q, 5])
    bank_step(rot, j, u_r, x_r, u_r_prev, propagate, y_r)
    for q in range(n_p):
        fw0, fw1, fw2 = transfer_scalars(f0, f1, f2, w0, w1, w2, dw0, dw1, dw2, r[q, 0],
                                         r[q, 1], r[q, 2])
        o[q, 15], o[q, 16], o[q, 17] = fw0, fw1, fw2
        u_l[0, q] = fw0
        u_l[1, q] = fw1
    bank_step(low, j, u_l, x_l, u_l_prev, propagate, y_l)
    h = dt if propagate else 0.0
    # the yaw, which no tilt adds to, and its cosine and sine, once where the copies share it
    cy, sy = math.cos(y_r[2, 0]), math.sin(y_r[2, 0])
    for q in range(n_p):
        gravity = limits[q, 0]
        qr = q if n_r > 1 else 0
        # tilt whose gravity component equals the low-passed specific force (module doc)
        roll_t, pitch_t, roll_r, pitch_r = tilt_update(
            y_l[0, q], y_l[1, q], gravity, limits[q, 1], limits[q, 2], limits[q, 3],
            limits[q, 4], limits[q, 5], limits[q, 6], h, tilt[q, 0], tilt[q, 1],
            tilt_rate[q, 0], tilt_rate[q, 1])
        tilt[q, 0], tilt[q, 1], tilt_rate[q, 0], tilt_rate[q, 1] = roll_t, pitch_t, roll_r, pitch_r
        roll = y_r[0, qr] + roll_t
        pitch = y_r[1, qr] + pitch_t
        yaw = y_r[2, qr]
        o[q, 3], o[q, 4], o[q, 5] = roll, pitch, yaw
        o[q, 9] = y_r[3, qr] + roll_r
        o[q, 10] = y_r[4, qr] + pitch_r
        o[q, 11] = y_r[5, qr]
        # the commanded attitude's cosines and sines, for every rotation by it here and after
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        if n_r > 1:
            cy, sy = math.cos(yaw), math.sin(yaw)
        cs[q, 0], cs[q, 1], cs[q, 2], cs[q, 3], cs[q, 4], cs[q, 5] = cr, sr, cp, sp, cy, sy
        if inertial:
            # Reid & Nahon: the specific force in the cabin's attitude, less gravity, so the
            # gravity component the cabin's own tilt renders is not cued again as translation
            t0, t1, t2 = rotate_trig(cr, sr, cp, sp, cy, sy, o[q, 15], o[q, 16], o[q, 17])
        else:
            t0, t1, t2 = o[q, 15], o[q, 16], o[q, 17]
        u_t[0, q] = soft_limit(t0, soft[q, 0])
        u_t[1, q] = soft_limit(t1, soft[q, 1])
        u_t[2, q] = soft_limit(t2 - gravity, soft[q, 2])
    bank_step(trans, j, u_t, x_t, u_t_prev, propagate, y_t)
    for q in range(n_p):
        for i in range(3):
            o[q, i] = y_t[i, q]              # displacement
            o[q, 6 + i] = y_t[3 + i, q]      # velocity
            o[q, 12 + i] = y_t[6 + i, q]     # high-passed acceleration
        o[q, 18], o[q, 19], o[q, 20] = dw0, dw1, dw2
        o[q, 21], o[q, 22] = tilt[q, 0], tilt[q, 1]
        o[q, 23], o[q, 24] = tilt_rate[q, 0], tilt_rate[q, 1]
        d0, d1, d2 = offset[q, 0], offset[q, 1], offset[q, 2]
        if d0 != 0.0 or d1 != 0.0 or d2 != 0.0:
            centre_shift(o, q, d0, d1, d2, cs[q, 0], cs[q, 1], cs[q, 2], cs[q, 3], cs[q, 4],
                         cs[q, 5])


@numba.njit(cache=True)
def washout_kernel(banks, index, dt_s, specific_force, angular_velocity, copies, inertial,
                   state, primed, out):
    """:func:`washout_step` over a block of N samples (``index``: each one's interval entry,
    ``dt_s`` its length); ``out`` (N, P, 25). ``primed`` False: the first sample starts the
    filters (not propagated)."""
    _washout_samples(banks, index, dt_s, specific_force, angular_velocity, copies, inertial,
                     state, washout_scratch(state), primed, out)


# _nrt=False (numba's option for code that allocates nothing, numba.extending): no reference
# counts in the loop. washout_step unpacks some 80 arrays from its tuples every sample, and
# counting them (an atomic increment and decrement each) cost a third of the washout of one
# copy: WashoutFilter.run on 20 s at 100 Hz took 1.28-1.43 ms with them, 0.83-0.96 without,
# bit for bit the same (README, *Speed*).
@numba.njit(cache=True, _nrt=False)
def _washout_samples(banks, index, dt_s, specific_force, angular_velocity, copies, inertial,
                     state, scratch, primed, out):
    for k in range(specific_force.shape[0]):
        washout_step(banks, index[k], dt_s[k], specific_force, angular_velocity, k, copies,
                     inertial, state, scratch, primed or k > 0, out[k])


@numba.njit(cache=True)
def centre_from_washout_point(o, offset):
    """Turn the pose and rate of the washout point W (``o[0:12]``, in place) into those of the
    platform centre C, ``offset`` from C in the platform frame: C follows rigidly,
    ``C = W - (R - I) offset``, ``v_C = v_W - w x (R offset)``. Every cueing method ends here.
    """
    if offset[0] != 0.0 or offset[1] != 0.0 or offset[2] != 0.0:
        centre_shift(o[None], 0, offset[0], offset[1], offset[2], np.cos(o[3]), np.sin(o[3]),
                     np.cos(o[4]), np.sin(o[4]), np.cos(o[5]), np.sin(o[5]))


@numba.njit(cache=True, inline='always')
def centre_shift(o, q, d0, d1, d2, cr, sr, cp, sp, cy, sy):
    """:func:`centre_from_washout_point` of row ``q`` of ``o`` (P, >= 12) for the offset
    ``(d0, d1, d2)``, from the cosines and sines of the row's angles."""
    rd0, rd1, rd2 = rotate_trig(cr, sr, cp, sp, cy, sy, d0, d1, d2)
    # world angular velocity from Euler rates: [Rz Ry e_x, Rz e_y, e_z] . rates
    w0 = cy * cp * o[q, 9] - sy * o[q, 10]
    w1 = sy * cp * o[q, 9] + cy * o[q, 10]
    w2 = -sp * o[q, 9] + o[q, 11]
    v0, v1, v2 = cross3(w0, w1, w2, rd0, rd1, rd2)
    o[q, 0] -= rd0 - d0
    o[q, 1] -= rd1 - d1
    o[q, 2] -= rd2 - d2
    o[q, 6] -= v0
    o[q, 7] -= v1
    o[q, 8] -= v2


#: The fields of :class:`WashoutParameters` a copy of the washout has of its own
#: (:func:`parameter_table`): the per-axis arrays, which the optimiser's swarm can tune per
#: particle. The scalars (derivative corner, gravity) and the modes are shared.
TABLE_FIELDS = tuple(f.name for f in fields(WashoutParameters)
                     if f.name.split('_')[0] in WashoutParameters._SHAPES)


def parameter_table(params, n_copies=1):
    """``{field: (n_copies, axes) array}`` of the :data:`TABLE_FIELDS` of ``params``."""
    return {name: np.repeat(np.asarray(getattr(params, name), dtype=float)[None], n_copies, 0)
            for name in TABLE_FIELDS}


#: The fields of the rotational channel (its high-pass and its soft input limit). Its input is
#: the vehicle's angular velocity, whatever the washout position: where every copy has the same
#: values (a swarm that tunes the washout position or the translational channel), the channel
#: is designed and stepped once for them all (:func:`rotation_copies`).
ROTATION_FIELDS = ('rotation_scale', 'rotation_cutoff_rad_s', 'rotation_damping_ratio',
                   'rotation_limit')


def rotation_copies(table):
    """How many copies of the rotational channel a :func:`parameter_table` needs: 1 where every
    row has the same :data:`ROTATION_FIELDS`, else one per row."""
    rows = np.column_stack([table[name] for name in ROTATION_FIELDS])
    return 1 if np.array_equal(rows, np.broadcast_to(rows[:1], rows.shape)) else rows.shape[0]


def _block_arrays(params, table):
    # The continuous blocks of the four banks, copies second: derivative (3 axes), tilt
    # low-pass (x, y), rotation (roll, pitch, yaw; rotation_copies(table) copies) and
    # translation (x, y, z).
    t = table
    n_r = rotation_copies(t)
    # one derivative for every copy: its corner is a shared scalar
    deriv = derivative_blocks(np.full((3, 1), params.angular_acceleration_cutoff_hz))
    low = _lowpass_block(t['tilt_scale'].T, t['tilt_cutoff_rad_s'].T, t['tilt_damping_ratio'].T)
    rot = _rotation_block(t['rotation_scale'][:n_r].T, t['rotation_cutoff_rad_s'][:n_r].T,
                          t['rotation_damping_ratio'][:n_r].T)
    trans = _translation_block(t['translation_scale'].T, t['translation_cutoff_rad_s'].T,
                               t['translation_damping_ratio'].T, t['translation_break_rad_s'].T)
    return deriv, low, rot, trans


# Input row of each block and output rows of its outputs (-1: none), per bank: the derivative
# per axis; the tilt low-passed specific force x, y; the rotation's angles (0-2) and rates
# (3-5); the translation's displacement, velocity, acceleration. ``pose_only``: the outputs the
# pose needs (the rotation's rates, the translation's velocity and acceleration left out).
_BANK_WIRING = {False: (([0, 1, 2], [[0], [1], [2]]),
                        ([0, 1], [[0], [1]]),
                        ([0, 1, 2], [[0, 3], [1, 4], [2, 5]]),
                        ([0, 1, 2], [[0, 3, 6], [1, 4, 7], [2, 5, 8]])),
                True: (([0, 1, 2], [[0], [1], [2]]),
                       ([0, 1], [[0], [1]]),
                       ([0, 1, 2], [[0, -1], [1, -1], [2, -1]]),
                       ([0, 1, 2], [[0, -1, -1], [1, -1, -1], [2, -1, -1]]))}


def washout_banks(params, table, dt_ns, pose_only=False):
    """The washout's design for P copies and K intervals: its derivative (one for all copies:
    its corner is shared), tilt low-pass, rotation (:func:`rotation_copies` copies) and
    translation banks (:func:`~washout_ros.core.lti.bank`), from the shared scalars of
    ``params`` and each copy's :func:`parameter_table` row. The same matrices as
    :func:`attitude_system` and :func:`translation_system` discretised (to rounding).
    ``pose_only``: the banks compute what the pose needs, and :func:`washout_step` leaves the
    pose rate and the acceleration at zero (they still carry the tilt's rate and the centre's
    shift): the optimiser's swarm, which needs the pose alone."""
    blocks = _block_arrays(params, table)
    methods = ('tustin', 'foh', 'foh', 'foh')
    return tuple(bank(*blk, ins, outs, dt_ns, m)
                 for blk, (ins, outs), m in zip(blocks, _BANK_WIRING[bool(pose_only)], methods))


def washout_steady(params, table):
    """Steady state per unit input of every block of the four banks, (G, nb, P) each (the
    rotation's with :func:`rotation_copies` copies)."""
    return tuple(bank_steady(blk[0], blk[1]) for blk in _block_arrays(params, table))


def washout_copies(params, table, washout_positions, platform_centre):
    """``(r, offset, limits, soft)`` of P copies for :func:`washout_step`, from their washout
    positions (P, 3) and :func:`parameter_table` rows."""
    t = table
    r = np.ascontiguousarray(np.atleast_2d(washout_positions), dtype=float)
    offset = r - np.asarray(platform_centre, dtype=float) if \
        params.pivot_mode == 'washout_point' else np.zeros_like(r)
    limits = np.column_stack([np.full(r.shape[0], params.gravity_m_s2), t['tilt_max_angle_rad'],
                              t['tilt_max_rate_rad_s'], t['tilt_max_acceleration_rad_s2']])
    soft = np.column_stack([t['translation_limit'], t['rotation_limit']])
    return (r, np.ascontiguousarray(offset), np.ascontiguousarray(limits),
            np.ascontiguousarray(soft))


@numba.njit(cache=True)
def _soft_limits(u, limit):
    # soft_limit over (P, 3) arrays
    out = np.empty(u.shape)
    for i in range(u.shape[0]):
        for j in range(u.shape[1]):
            out[i, j] = soft_limit(u[i, j], limit[i, j])
    return out


@numba.njit(cache=True)
def _initial_translation_input(f0, w0, r, limits):
    # each copy's first translational input before its soft limits: eq. 5 at its washout
    # position with no angular acceleration, less gravity (P, 3)
    out = np.empty((r.shape[0], 3))
    for q in range(r.shape[0]):
        out[q, 0], out[q, 1], out[q, 2] = transfer_scalars(
            f0[0], f0[1], f0[2], w0[0], w0[1], w0[2], 0.0, 0.0, 0.0, r[q, 0], r[q, 1], r[q, 2])
        out[q, 2] -= limits[q, 0]
    return out


def washout_initial_state(steady, copies, specific_force0, angular_velocity0):
    """State of P copies before their first sample (module doc, *Initial state*).

    The derivative and the high-passes at the steady state of the first sample, transferred
    with no angular acceleration; the tilt low-pass at rest, the roll and pitch high-passes
    too (:func:`settled_rates`). The cabin starts level, so the translational input is the
    same under either gravity mode.
    """
    r, _, limits, soft = copies
    n_p = r.shape[0]
    f0 = np.asarray(specific_force0, dtype=float)
    w0 = np.asarray(angular_velocity0, dtype=float)
    s_d, s_l, s_r, s_t = steady
    n_r = s_r.shape[-1]
    trans_in = _soft_limits(_initial_translation_input(f0, w0, r, limits),
                            np.ascontiguousarray(soft[:, :3]))
    rate_in = settled_rates(_soft_limits(np.repeat(w0[None], n_r, axis=0),
                                         np.ascontiguousarray(soft[:n_r, 3:])))
    x_d = s_d * w0[:, None, None]       # one derivative for all copies
    x_r = s_r * rate_in.T[:, None, :]
    x_t = s_t * trans_in.T[:, None, :]
    # the tilt low-pass at rest
    return (np.ascontiguousarray(x_d), np.zeros((3, 1)), np.zeros_like(s_l), np.zeros((2, n_p)),
            np.ascontiguousarray(x_r), np.zeros((3, n_r)), np.ascontiguousarray(x_t),
            np.zeros((3, n_p)), np.zeros((n_p, 2)), np.zeros((n_p, 2)))


@dataclass(frozen=True)
class WashoutOutput:
    """Batch output of :meth:`WashoutFilter.run`; N samples.

    Attributes
    ----------
    pose : (N, 6) commanded platform pose relative to neutral: x, y, z (m), roll, pitch, yaw (rad)
    pose_rate : (N, 6) its rate: m/s and Euler-angle rates, rad/s
    acceleration : (N, 3) high-passed (scaled) specific force, the platform's translational
        acceleration command, m/s^2
    specific_force_at_washout : (N, 3) eq. 5 at the washout position, m/s^2
    angular_acceleration : (N, 3) estimated vehicle angular acceleration, rad/s^2
    tilt : (N, 2) tilt-coordination part of [roll, pitch], rad (the MPC and the optimal
        cueing, which have no separate channel: their own roll and pitch, without the
        classical part above the frequency split)
    tilt_rate : (N, 2) its rate, rad/s (the MPC and the optimal cueing: the rate of their own
        roll and pitch beyond the vehicle rotation they render, :func:`~washout_ros.core.mpc.
        tilt_beyond`, which is their tilt coordination)
    """

    pose: np.ndarray
    pose_rate: np.ndarray
    acceleration: np.ndarray
    specific_force_at_washout: np.ndarray
    angular_acceleration: np.ndarray
    tilt: np.ndarray
    tilt_rate: np.ndarray

    @classmethod
    def from_block(cls, block):
        return cls(block[:, _POSE], block[:, _RATE], block[:, _ACC], block[:, _FW],
                   block[:, _DW], block[:, _TILT], block[:, _TILT_RATE])


def check_signals(t, specific_force, angular_velocity, min_samples=1):
    """Validate batch signals; returns ``(stamps_ns (N,), f (N, 3), w (N, 3))``.

    ``t`` is in seconds (float) or integer nanoseconds (an int64 array).
    """
    t = np.asarray(t)
    if t.ndim != 1:
        raise InputError(f't must be a 1-D array of sample times, got shape {t.shape}')
    n = t.shape[0]
    if n < min_samples:
        raise InputError(f'need at least {min_samples} samples, got {n}')
    arrays = []
    for name, a in (('specific_force', specific_force), ('angular_velocity', angular_velocity)):
        a = np.ascontiguousarray(a, dtype=float)
        if a.shape != (n, 3):
            raise InputError(f'{name} must have shape ({n}, 3) to match t, got {a.shape}')
        bad = ~np.isfinite(a)
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise InputError(f'{name} has NaN or Inf (first at sample {row}); clean or drop '
                             'those samples before filtering')
        arrays.append(a)
    if np.issubdtype(t.dtype, np.integer):
        stamps = t.astype(np.int64)
    else:
        if not np.all(np.isfinite(t)):
            raise InputError('t has NaN or Inf; sample times must be finite seconds')
        stamps = np.rint(t.astype(float) * 1e9).astype(np.int64)
    dt = np.diff(stamps)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        raise InputError(f'time must increase strictly: sample {k} is not after sample {k - 1} '
                         f'({stamps[k - 1]} ns, then {stamps[k]} ns); drop repeated or '
                         'out-of-order samples')
    return stamps, arrays[0], arrays[1]


def _not_after(stamp_ns, last_stamp_ns):
    return InputError(f'sample at {stamp_ns} ns is not after the previous one '
                      f'({last_stamp_ns} ns); time must increase strictly')


def step_interval(stamp_ns, last_stamp_ns, first_dt_ns):
    """Interval before one streamed sample (int ns), the one-sample twin of block_intervals.

    ``last_stamp_ns`` None: the stream's first sample, which gets ``first_dt_ns`` (the filters
    ignore it). Raises InputError if ``stamp_ns`` is not after ``last_stamp_ns``.
    """
    if last_stamp_ns is None:
        return first_dt_ns
    dt_ns = stamp_ns - last_stamp_ns
    if dt_ns <= 0:
        raise _not_after(stamp_ns, last_stamp_ns)
    return dt_ns


def block_intervals(stamps, last_stamp_ns):
    """Interval before each stamp of a block (int64 ns), continuing from ``last_stamp_ns``.

    ``last_stamp_ns`` None: the block starts a stream; its first interval is a stand-in (the
    filters ignore it). Raises InputError if the block does not start after the last stamp.
    """
    if last_stamp_ns is not None and stamps[0] <= last_stamp_ns:
        raise _not_after(stamps[0], last_stamp_ns)
    prev = last_stamp_ns if last_stamp_ns is not None else stamps[0] - (
        stamps[1] - stamps[0] if stamps.size > 1 else 1_000_000)
    return np.diff(stamps, prepend=prev)


class WashoutFilter:
    """Streaming and batch classical washout with transfer to the washout position.

    Parameters
    ----------
    params : WashoutParameters, optional
    washout_position : array_like, shape (3,)
        ``r_w``: vehicle body frame, metres, relative to the vehicle's CG.
    platform_centre : array_like, shape (3,), optional
        The vehicle point (from the CG) that the upper platform centre stands for; default:
        the washout position itself (the filter then commands the platform centre directly).

    Notes
    -----
    The washout position is a point of the cabin, the *motion reference point*: the filter
    commands the motion of the point ``W`` of the cabin that stands for ``r_w``, and the platform
    centre ``C`` follows rigidly, ``C = W - (R - I) d`` with ``d = r_w - platform_centre`` (the
    offset of ``W`` from ``C``, platform frame), ``v_C = v_W - w x (R d)``. An occupant sitting
    at ``W`` thus feels the translational rendering of the vehicle motion at their own head,
    without the lever arm of the platform's rotation about its centre; with ideal filters every
    occupant feels the exact motion whatever ``r_w`` is. Whether the occupant at ``W`` is the
    best reproduced (the paper's premise, section 2.2) depends on the tuning: see README, "Who
    sits at the washout position", and ``test/test_premise.py``. With ``r_w`` at the platform
    centre (``d = 0``, the paper's common washout position) this and the reading of the paper's
    step 5 (the platform rotating about its centre) coincide.
    """

    def __init__(self, params=None, washout_position=(0.0, 0.0, 0.0), platform_centre=None):
        self.params = params if params is not None else WashoutParameters()
        self.washout_position = washout_position
        self.platform_centre = self._r if platform_centre is None else platform_centre
        self._build()
        self.reset()

    @property
    def washout_position(self):
        return self._r.copy()

    @washout_position.setter
    def washout_position(self, value):
        try:
            r = np.array(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ConfigError(f'washout_position must be three numbers (metres), got {value!r}') \
                from None
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise ConfigError('washout_position must be three finite numbers (x, y, z in metres '
                              f'from the vehicle CG), got {np.atleast_1d(value).tolist()}')
        self._r = r
        self._copy = None

    @property
    def platform_centre(self):
        return self._centre.copy()

    @platform_centre.setter
    def platform_centre(self, value):
        c = np.array(value, dtype=float).reshape(-1) if np.size(value) else np.zeros(0)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ConfigError('platform_centre must be three finite numbers (metres from the '
                              f'vehicle CG), got {value!r}')
        self._centre = c
        self._copy = None

    def _build(self):
        p = self.params
        self._table = parameter_table(p)
        self._steady = washout_steady(p, self._table)
        self._inertial = p.gravity_mode == 'reid_nahon'
        self._memo = OrderedDict()      # interval (ns) -> the banks of that interval
        self._copy = None
        self._last_dt_ns = None

    def _copies(self):
        if self._copy is None:
            self._copy = washout_copies(self.params, self._table, self._r[None], self._centre)
        return self._copy

    def _banks(self, keys):
        """The banks for the distinct intervals ``keys`` (int ns), from a memo per interval."""
        if len(keys) > _MEMO_MAX:
            return washout_banks(self.params, self._table, np.asarray(keys, dtype=np.int64))
        missing = [int(k) for k in keys if int(k) not in self._memo]
        if missing:
            banks = washout_banks(self.params, self._table, np.array(missing, dtype=np.int64))
            for i, key in enumerate(missing):
                self._memo[key] = tuple(bank_entry(b, i) for b in banks)
        per = [self._memo[int(k)] for k in keys]
        while len(self._memo) > _MEMO_MAX:
            self._memo.popitem(last=False)
        if len(per) == 1:
            return per[0]
        return tuple(bank_concat([pk[i] for pk in per]) for i in range(len(per[0])))

    def set_params(self, params):
        """New filter parameters; the state restarts from the current input (see reset)."""
        self.params = params
        self._build()
        self.reset()

    def reset(self):
        """Forget the past: the next sample starts the filters (platform at neutral)."""
        self._state = None
        self._f_row = np.zeros((1, 3))
        self._w_row = np.zeros((1, 3))
        self._primed = False
        self._last_stamp_ns = None

    @property
    def primed(self):
        return self._primed

    def _initialise(self, f0, w0):
        self._state = washout_initial_state(self._steady, self._copies(), f0, w0)

    def run(self, t, specific_force, angular_velocity):
        """Filter a block of samples, continuing from the current state.

        Parameters
        ----------
        t : array_like, shape (N,)
            Sample times: float seconds, or int64 nanoseconds (header stamps).
        specific_force : array_like, shape (N, 3)
            At the vehicle CG, body frame, m/s^2 (``[0, 0, +g]`` at rest).
        angular_velocity : array_like, shape (N, 3)
            Body frame, rad/s.

        Returns
        -------
        WashoutOutput
        """
        stamps, f, w = check_signals(t, specific_force, angular_velocity)
        if stamps.size == 0:
            return WashoutOutput.from_block(np.zeros((0, _N_OUT)))
        dt_ns = block_intervals(stamps, self._last_stamp_ns if self._primed else None)
        if not self._primed:
            self._initialise(f[0], w[0])
        keys, index = np.unique(dt_ns, return_inverse=True)
        out = np.empty((stamps.size, 1, _N_OUT))
        washout_kernel(self._banks(keys), index.astype(np.int64).reshape(-1), dt_ns * 1e-9, f,
                       w, self._copies(), self._inertial, self._state, self._primed, out)
        self._primed = True
        self._last_stamp_ns = int(stamps[-1])
        return WashoutOutput.from_block(out[:, 0])

    def step(self, stamp_ns, specific_force, angular_velocity):
        """One sample (the live node's path, same kernel as :meth:`run`).

        Parameters
        ----------
        stamp_ns : int
            Sample time, nanoseconds (e.g. the message's header stamp).
        specific_force, angular_velocity : array_like, shape (3,)

        Returns
        -------
        ndarray, shape (25,)
            pose (6), pose rate (6), acceleration (3), specific force at the washout position
            (3), angular acceleration (3), tilt [roll, pitch] (2) and its rate (2); see
            :class:`WashoutOutput`.
        """
        # Copy into preallocated rows and check finiteness on six Python floats: on the 1 kHz
        # path this is several microseconds cheaper than np.asarray + np.isfinite.
        f, w = self._f_row, self._w_row
        try:
            if len(specific_force) != 3 or len(angular_velocity) != 3:
                raise ValueError
            f[0] = specific_force
            w[0] = angular_velocity
        except (TypeError, ValueError):
            raise InputError('specific force and angular velocity must be 3 numbers each') \
                from None
        fr, wr = f[0], w[0]
        if not math.isfinite(fr[0] + fr[1] + fr[2] + wr[0] + wr[1] + wr[2]):
            raise InputError('sample has NaN or Inf in specific force or angular velocity')
        stamp_ns = int(stamp_ns)
        dt_ns = step_interval(stamp_ns, self._last_stamp_ns if self._primed else None,
                              self._last_dt_ns or 1_000_000)
        if not self._primed:
            self._initialise(f[0], w[0])
        if dt_ns != self._last_dt_ns:
            self._step_banks = self._banks([dt_ns])
            self._step_dt = np.array([dt_ns * 1e-9])
            self._last_dt_ns = dt_ns
        out = np.empty((1, 1, _N_OUT))
        washout_kernel(self._step_banks, _INDEX0, self._step_dt, f, w, self._copies(),
                       self._inertial, self._state, self._primed, out)
        self._primed = True
        self._last_stamp_ns = stamp_ns
        return out[0, 0]


_INDEX0 = np.zeros(1, dtype=np.int64)
_MEMO_MAX = 256
