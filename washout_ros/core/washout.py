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
kernel, :func:`washout_kernel`, so they agree bit for bit.
"""

from dataclasses import dataclass, field, fields, replace
import math

import numba
import numpy as np

from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.lti import ContinuousSystem, DiscretizationCache, foh_sample
from washout_ros.core.transfer import cross3, derivative_system, transfer_point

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


def _translation_system(scale, wn, zeta, wb):
    # s / ((s^2 + 2 zeta wn s + wn^2)(s + wb)) in controllable form: state [v, v', v''],
    # displacement = v', velocity = v'', high-passed acceleration = v''' (direct feedthrough).
    a2 = 2.0 * zeta * wn + wb
    a1 = wn * wn + 2.0 * zeta * wn * wb
    a0 = wn * wn * wb
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-a0, -a1, -a2]])
    b = np.array([[0.0], [0.0], [scale]])
    c = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-a0, -a1, -a2]])
    d = np.array([[0.0], [0.0], [scale]])
    return ContinuousSystem(a, b, c, d)


def _lowpass_system(scale, wn, zeta):
    a = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]])
    return ContinuousSystem(a, np.array([[0.0], [scale]]), np.array([[wn * wn, 0.0]]),
                            np.zeros((1, 1)))


def _rotation_system(scale, wn, zeta):
    # s / (s^2 + 2 zeta wn s + wn^2): angle = q', high-passed rate = q''.
    a = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]])
    return ContinuousSystem(a, np.array([[0.0], [scale]]), np.array([[0.0, 1.0], a[1]]),
                            np.array([[0.0], [scale]]))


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
def tilt_update(lp_x, lp_y, gravity, tilt_max, tilt_rate_max, tilt_acc_max, h, tilt, tilt_rate):
    """Tilt coordination for one sample, updating ``tilt`` and ``tilt_rate`` in place.

    The target is the tilt whose gravity component equals the low-passed specific force
    ``(lp_x, lp_y)``, clipped to ``tilt_max`` (pitch, roll); the tilt ([roll, pitch], rad) moves
    toward it over ``h`` s with its rate ``tilt_rate`` ([roll, pitch], rad/s) at most
    ``tilt_rate_max`` and its rate change at most ``tilt_acc_max * h`` (both per axis, in
    (pitch, roll) order like every ``tilt.*`` parameter). ``h`` 0: no motion (first sample).
    """
    sp = min(max(lp_x / gravity, -1.0), 1.0)
    pitch_target = -np.arcsin(sp)
    cp = np.cos(pitch_target)
    sr = min(max(lp_y / (gravity * cp), -1.0), 1.0)
    roll_target = np.arcsin(sr)
    # A braking tilt lands within acc h^2 / 8 past its target (its last step cannot always be
    # a whole deceleration step): aim that much inside the angle limit. Where that is not small
    # (a huge acceleration limit, a long interval) the step lands exactly or the clip below
    # catches it.
    roll_max = _inside(tilt_max[1], 0.125 * tilt_acc_max[1] * h * h)
    pitch_max = _inside(tilt_max[0], 0.125 * tilt_acc_max[0] * h * h)
    roll_target = min(max(roll_target, -roll_max), roll_max)
    pitch_target = min(max(pitch_target, -pitch_max), pitch_max)
    if h <= 0.0:
        tilt_rate[0] = 0.0
        tilt_rate[1] = 0.0
        return
    tilt_rate[0] = _braked_rate(roll_target - tilt[0], tilt_rate[0], tilt_rate_max[1],
                                tilt_acc_max[1], h)
    tilt_rate[1] = _braked_rate(pitch_target - tilt[1], tilt_rate[1], tilt_rate_max[0],
                                tilt_acc_max[0], h)
    # never past the angle limit, even after a long interval (a stamp gap) left a rate behind
    for i in range(2):
        limit = tilt_max[1 - i]
        moved = min(max(tilt[i] + tilt_rate[i] * h, -limit), limit)
        tilt_rate[i] = (moved - tilt[i]) / h
        tilt[i] = moved


def settled_rates(w0):
    """The rotational input the rotation high-pass starts settled on, from the first sample's
    ``[roll, pitch, yaw]`` rates: the yaw rate (a turn can be sustained), roll and pitch zero
    (they cannot: module doc, *Initial state*). ``w0`` may carry leading axes."""
    settled = np.array(w0, dtype=float)
    settled[..., :2] = 0.0
    return settled


@numba.njit(cache=True, inline='always')
def soft_limit(u, limit):
    """``limit tanh(u / limit)``: unity slope at 0, never beyond ``limit``; ``limit`` 0: ``u``."""
    if limit > 0.0:
        return limit * math.tanh(u / limit)
    return u


@numba.njit(cache=True, inline='always')
def rotate_zyx(roll, pitch, yaw, v):
    """``Rz(yaw) Ry(pitch) Rx(roll) v`` for a 3-vector ``v``, as three scalars."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return ((cy * cp * v[0] + (cy * sp * sr - sy * cr) * v[1] + (cy * sp * cr + sy * sr) * v[2]),
            (sy * cp * v[0] + (sy * sp * sr + cy * cr) * v[1] + (sy * sp * cr - cy * sr) * v[2]),
            -sp * v[0] + cp * sr * v[1] + cp * cr * v[2])


@numba.njit(cache=True)
def washout_kernel(deriv, att, trans, index, dt_s, specific_force, angular_velocity, r, offset,
                   limits, soft, inertial, states, primed, out):
    """The whole washout for a block of samples (state updated in place); see module doc.

    ``deriv``, ``att``, ``trans``: the discrete derivative, attitude and translation systems
    as ``(Phi, P, Q, C, D)`` stacks (``index`` picks the interval per sample). ``limits``:
    gravity, then tilt max angle (2), rate (2), acceleration (2), all (pitch, roll).
    ``soft``: the soft input limits, translation (3) then rotation (3), 0 for none.
    ``inertial``: the translational channel takes the specific force in the cabin's inertial
    frame (``gravity_mode 'reid_nahon'``). ``states``: derivative x and u, attitude x and u,
    translation x and u, tilt [roll, pitch] and its rate. ``out`` (N, 25) receives pose (6),
    pose rate (6), high-passed acceleration (3), specific force at the washout position (3),
    angular acceleration (3), tilt [roll, pitch] (2) and its rate (2).
    """
    n = specific_force.shape[0]
    d_x, d_u, a_x, a_u, t_x, t_u, tilt, tilt_rate = states
    gravity = limits[0]
    tilt_max, tilt_rate_max, tilt_acc_max = limits[1:3], limits[3:5], limits[5:7]
    dw = np.empty(3)
    fw = np.empty(3)
    ua = np.empty(5)
    ya = np.empty(8)
    ut = np.empty(3)
    yt = np.empty(9)
    for k in range(n):
        propagate = primed or k > 0
        j = index[k]
        foh_sample(deriv[0][j], deriv[1][j], deriv[2][j], deriv[3], deriv[4], d_x, d_u,
                   angular_velocity[k], dw, propagate)
        transfer_point(specific_force[k], angular_velocity[k], dw, r, fw)
        ua[0] = fw[0]
        ua[1] = fw[1]
        for i in range(3):
            ua[2 + i] = soft_limit(angular_velocity[k, i], soft[3 + i])
        foh_sample(att[0][j], att[1][j], att[2][j], att[3], att[4], a_x, a_u, ua, ya, propagate)
        # tilt whose gravity component equals the low-passed specific force (module doc)
        h = dt_s[k] if propagate else 0.0
        tilt_update(ya[0], ya[1], gravity, tilt_max, tilt_rate_max, tilt_acc_max, h, tilt,
                    tilt_rate)
        o = out[k]
        o[3] = ya[2] + tilt[0]
        o[4] = ya[3] + tilt[1]
        o[5] = ya[4]
        o[9] = ya[5] + tilt_rate[0]
        o[10] = ya[6] + tilt_rate[1]
        o[11] = ya[7]
        if inertial:
            # Reid & Nahon: the specific force in the cabin's attitude, less gravity, so the
            # gravity component the cabin's own tilt renders is not cued again as translation
            ut[0], ut[1], ut[2] = rotate_zyx(o[3], o[4], o[5], fw)
        else:
            ut[0], ut[1], ut[2] = fw[0], fw[1], fw[2]
        ut[2] -= gravity
        for i in range(3):
            ut[i] = soft_limit(ut[i], soft[i])
        foh_sample(trans[0][j], trans[1][j], trans[2][j], trans[3], trans[4], t_x, t_u, ut, yt,
                   propagate)
        for i in range(3):
            o[i] = yt[i]              # displacement
            o[6 + i] = yt[3 + i]      # velocity
            o[12 + i] = yt[6 + i]     # high-passed acceleration
            o[15 + i] = fw[i]
            o[18 + i] = dw[i]
        o[21] = tilt[0]
        o[22] = tilt[1]
        o[23] = tilt_rate[0]
        o[24] = tilt_rate[1]
        centre_from_washout_point(o, offset)


@numba.njit(cache=True)
def centre_from_washout_point(o, offset):
    """Turn the pose and rate of the washout point W (``o[0:12]``, in place) into those of the
    platform centre C, ``offset`` from C in the platform frame: C follows rigidly,
    ``C = W - (R - I) offset``, ``v_C = v_W - w x (R offset)``. Every cueing method ends here.
    """
    if offset[0] != 0.0 or offset[1] != 0.0 or offset[2] != 0.0:
        rd0, rd1, rd2 = rotate_zyx(o[3], o[4], o[5], offset)
        cp, sp = np.cos(o[4]), np.sin(o[4])
        cy, sy = np.cos(o[5]), np.sin(o[5])
        # world angular velocity from Euler rates: [Rz Ry e_x, Rz e_y, e_z] . rates
        w0 = cy * cp * o[9] - sy * o[10]
        w1 = sy * cp * o[9] + cy * o[10]
        w2 = -sp * o[9] + o[11]
        v0, v1, v2 = cross3(w0, w1, w2, rd0, rd1, rd2)
        o[0] -= rd0 - offset[0]
        o[1] -= rd1 - offset[1]
        o[2] -= rd2 - offset[2]
        o[6] -= v0
        o[7] -= v1
        o[8] -= v2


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

    def _build(self):
        p = self.params
        self._deriv = derivative_system(p.angular_acceleration_cutoff_hz)
        self._att = attitude_system(p)
        self._trans = translation_system(p)
        self._caches = tuple(DiscretizationCache(s) for s in (self._deriv, self._att,
                                                               self._trans))
        self._limits = np.concatenate([[p.gravity_m_s2], p.tilt_max_angle_rad,
                                       p.tilt_max_rate_rad_s, p.tilt_max_acceleration_rad_s2])
        self._inertial = p.gravity_mode == 'reid_nahon'
        self._soft = np.concatenate([p.translation_limit, p.rotation_limit])
        self._last_dt_ns = None

    def set_params(self, params):
        """New filter parameters; the state restarts from the current input (see reset)."""
        self.params = params
        self._build()
        self.reset()

    def reset(self):
        """Forget the past: the next sample starts the filters (platform at neutral)."""
        self._states = tuple(np.zeros(n) for s in (self._deriv, self._att, self._trans)
                             for n in (s.n_states, s.n_inputs)) + (np.zeros(2), np.zeros(2))
        self._f_row = np.zeros((1, 3))
        self._w_row = np.zeros((1, 3))
        self._primed = False
        self._last_stamp_ns = None

    @property
    def primed(self):
        return self._primed

    def _initialise(self, f0, w0):
        # High-pass and derivative states at the steady state of the first sample; the tilt
        # low-pass at rest (module doc, *Initial state*). The cabin starts level, so the
        # translational input is the same under either gravity mode.
        d_x, _, a_x, _, t_x, _, tilt, tilt_rate = self._states
        d_x[:] = self._deriv.steady_state(w0)
        fw = np.empty(3)
        transfer_point(f0, w0, np.zeros(3), self._r, fw)
        soft = [soft_limit(float(u), float(lim)) for u, lim in
                zip(np.concatenate([fw - [0.0, 0.0, self.params.gravity_m_s2], w0]), self._soft)]
        a_x[:] = self._att.steady_state(np.concatenate([fw[:2], settled_rates(soft[3:])]))
        a_x[:4] = 0.0   # the two tilt low-pass blocks come first
        t_x[:] = self._trans.steady_state(np.array(soft[:3]))
        tilt[:] = 0.0
        tilt_rate[:] = 0.0

    def _designs(self, stacks):
        return tuple(stack + (s.C, s.D) for stack, s in
                     zip(stacks, (self._deriv, self._att, self._trans)))

    def _kernel(self, designs, index, dt_s, f, w, out):
        offset = self._r - self._centre if self.params.pivot_mode == 'washout_point' else \
            np.zeros(3)
        washout_kernel(*designs, index, dt_s, f, w, self._r, offset, self._limits, self._soft,
                       self._inertial, self._states, self._primed, out)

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
        stacks = [c.stacks(dt_ns) for c in self._caches]
        index = stacks[0][3]
        out = np.empty((stamps.size, _N_OUT))
        self._kernel(self._designs([st[:3] for st in stacks]), index, dt_ns * 1e-9, f, w, out)
        self._primed = True
        self._last_stamp_ns = int(stamps[-1])
        return WashoutOutput.from_block(out)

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
            self._step_designs = self._designs(
                [(d.Phi[None], d.P[None], d.Q[None]) for d in
                 (c.get(dt_ns) for c in self._caches)])
            self._step_dt = np.array([dt_ns * 1e-9])
            self._last_dt_ns = dt_ns
        out = np.empty((1, _N_OUT))
        self._kernel(self._step_designs, _INDEX0, self._step_dt, f, w, out)
        self._primed = True
        self._last_stamp_ns = stamp_ns
        return out[0]


_INDEX0 = np.zeros(1, dtype=np.int64)
