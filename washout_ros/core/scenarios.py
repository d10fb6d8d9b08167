"""Named test signals: vehicle motion at the CG, at any sample rate.

Every scenario gives specific force (body frame, m/s^2, ``+g`` on z at rest, REP-145) and angular
velocity (rad/s), plus the exact angular acceleration where it is known in closed form (tests use
it to check the estimate). The paper's signals are reproduced as printed: they are test inputs,
not physically consistent trajectories (the paper does not add the gravity component of the
vehicle's own pitch in Fig. 6, and neither do we).

- ``fig5``: 1 m/s^2 surge step from 2 to 12 s (paper section 6.1, Fig. 5).
- ``launch_brake``, ``lane_change``, ``slalom_rough`` (:data:`REALISTIC`): realistic
  manoeuvres, driver commands through :class:`washout_ros.core.vehicle.VehicleModel` (physically
  consistent: gravity through the body's pitch and roll, centripetal term); ``slalom_rough`` adds
  seeded road roughness. These are the manoeuvres the default cueing is tuned on.
- ``double_lane_change``, ``brake_in_curve``, ``motorway_rough`` (:data:`HELD_OUT`): realistic
  manoeuvres made the same way that no tuning ever sees, so that a tuned default can be checked
  on motion it was not fitted to. Each differs from the tuning set in speed, in the shape of the
  motion or in how its axes combine:

  - ``double_lane_change``: an ISO 3888-1-style evasive double lane change at 30 m/s
    (108 km/h): 3 s straight, out by 3.5 m to the left in 2 s, 1 s in the side lane, back by
    3.5 m in 2 s, straight again. Each lane change is one sine period of yaw-rate command sized
    so that the path's lateral offset is exactly 3.5 m (see :func:`lane_offset_yaw_rate`); peak
    lateral acceleration about 4.2 m/s^2 (``v r``), 4.6 m/s^2 specific force with the roll's
    gravity component. The ISO track itself is laid out for 80 km/h with 30 m transitions; at
    motorway speed that would need about 17 m/s^2, so the transitions are time-scaled to 60 m.
    Held out: a faster speed and a two-way (out and back) lateral cue than ``lane_change``.
  - ``brake_in_curve``: ISO 7975-style braking in a turn on a 100 m radius: straight at 20 m/s,
    curve entry over 2-4 s, steady cornering at 4 m/s^2 (``v^2 / R``) until 9 s, then braking
    (speed command ramp -8 m/s^2 to 5 m/s; peak deceleration about 5.7 m/s^2) while the driver
    holds the curve, so the lateral acceleration falls with the speed squared. Held out: surge
    and sway cues at once (a combined, not a single-axis, cue).
  - ``motorway_rough``: a motorway cruise at 120 km/h (33.3 m/s) with a gentle lane drift
    (0.6 m to the left over 6 s, back over 6 s; about 0.1 m/s^2) on a smoother, faster road than
    ``slalom_rough`` (another seed; heave 0.4 m/s^2 rms over 1-12 Hz, pitch and roll 0.0025 rad
    rms over 1-8 Hz). Held out: road content that is mostly above the cueing's pass band, with
    almost no manoeuvre under it.
- ``hull_rocking``: the hull rocking at rest on its suspension (roll 0.8 Hz, pitch 1.1 Hz, yaw
  1.3 Hz, faded in over 2 s), gravity through the hull's attitude to first order: rotation cues
  with their lever arms and nothing else (used to test who sits at the washout position).
- ``firing_halt``: a self-propelled anti-aircraft gun (the SPAAG cabin) at a firing halt, so
  that its crew's stations feel different motion (:func:`firing_halt`): the hull rocks back
  on its suspension after a hard stop; two turret slews rock the hull in yaw by
  their reaction torque; a 1 s burst of two guns after each pushes the hull back and pitches
  and rolls it (recoil at the trunnions high above the CG), with the 18 Hz ripple of the
  rounds. A rotation reaches each station through its own lever arm: the
  driver, 2.2 m ahead of the CG, feels the pitch as heave and the yaw as sway; the commander,
  whose hatch is 1.35 m above the platform centre, feels the pitch as surge. Not used for
  tuning.
- ``fig6``: the same step plus a pitch angular acceleration of +2 deg/s^2 over 2-5.5 s,
  -2 deg/s^2 over 5.5-12.5 s and +2 deg/s^2 over 12.5-16 s (paper Fig. 6). The pitch rate is the
  exact integral: a triangle peaking at +/-7 deg/s, back to zero at 16 s. "Positive" is taken about
  the body y axis (REP-103: nose down).
"""

from dataclasses import dataclass

import numpy as np

from washout_ros.core.errors import ConfigError
from washout_ros.core.washout import STANDARD_GRAVITY

__all__ = ['Scenario', 'make_scenario', 'SCENARIOS', 'scenario_names', 'REALISTIC',
           'HELD_OUT', 'lane_offset_yaw_rate', 'CORPUS_KINDS', 'corpus_scenario']


@dataclass(frozen=True)
class Scenario:
    """Sampled vehicle motion at the CG.

    Attributes
    ----------
    name : str
    t : (N,) seconds from the start
    specific_force : (N, 3) m/s^2, body frame
    angular_velocity : (N, 3) rad/s, body frame
    angular_acceleration : (N, 3) rad/s^2, exact where known
    description : str
    """

    name: str
    t: np.ndarray
    specific_force: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray
    description: str

    @property
    def rate_hz(self):
        return 1.0 / (self.t[1] - self.t[0]) if self.t.size > 1 else float('nan')


def _time(rate_hz, duration_s):
    rate_hz = float(rate_hz)
    duration_s = float(duration_s)
    if not (np.isfinite(rate_hz) and 1.0 <= rate_hz <= 100_000.0):
        raise ConfigError(f'rate_hz must be between 1 and 100000 Hz, got {rate_hz}')
    if not (np.isfinite(duration_s) and duration_s > 0.0):
        raise ConfigError(f'duration_s must be a positive number of seconds, got {duration_s}')
    n = int(round(duration_s * rate_hz)) + 1
    return np.arange(n) / rate_hz


def _at_rest(t):
    f = np.zeros((t.size, 3))
    f[:, 2] = STANDARD_GRAVITY
    return f, np.zeros((t.size, 3)), np.zeros((t.size, 3))


def _surge_step(t, f):
    f[(t >= 2.0) & (t < 12.0), 0] += 1.0


def fig5(rate_hz=100.0, duration_s=20.0):
    t = _time(rate_hz, duration_s)
    f, w, dw = _at_rest(t)
    _surge_step(t, f)
    return Scenario('fig5', t, f, w, dw, 'paper Fig. 5: 1 m/s^2 surge step from 2 to 12 s')


def fig6(rate_hz=100.0, duration_s=20.0):
    t = _time(rate_hz, duration_s)
    f, w, dw = _at_rest(t)
    _surge_step(t, f)
    a = np.radians(2.0)
    knots = np.array([0.0, 2.0, 5.5, 12.5, 16.0])
    rates = np.array([0.0, 0.0, 3.5 * a, -3.5 * a, 0.0])
    w[:, 1] = np.interp(t, knots, rates, right=0.0)
    dw[:, 1] = np.select([(t >= 2.0) & (t < 5.5), (t >= 5.5) & (t < 12.5),
                          (t >= 12.5) & (t < 16.0)], [a, -a, a], 0.0)
    return Scenario('fig6', t, f, w, dw,
                    'paper Fig. 6: the Fig. 5 surge step plus pitch angular acceleration '
                    '+2/-2/+2 deg/s^2 over 2-5.5/5.5-12.5/12.5-16 s')


def hull_rocking(rate_hz=100.0, duration_s=20.0):
    t = _time(rate_hz, duration_s)
    amplitude = np.array([0.08, 0.10, 0.06])         # rad/s: roll, pitch, yaw
    freq = 2 * np.pi * np.array([0.8, 1.1, 1.3])     # rad/s
    phase = np.array([0.0, 1.0, 2.0])
    fade = np.minimum(t / 2.0, 1.0)[:, None]
    d_fade = (t < 2.0)[:, None] / 2.0
    arg = freq * t[:, None] + phase
    w = fade * amplitude * np.sin(arg)
    dw = fade * amplitude * freq * np.cos(arg) + d_fade * amplitude * np.sin(arg)
    angle = np.concatenate([np.zeros((1, 3)),
                            np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None], axis=0)])
    g = STANDARD_GRAVITY
    f = np.column_stack([-g * np.sin(angle[:, 1]), g * np.sin(angle[:, 0]),
                         g * np.cos(angle[:, 0]) * np.cos(angle[:, 1])])
    return Scenario('hull_rocking', t, f, w, dw,
                    'hull rocking at rest: roll 0.8 Hz, pitch 1.1 Hz, yaw 1.3 Hz (0.08, 0.10, '
                    '0.06 rad/s), gravity through the attitude')


SCENARIOS = {'fig5': fig5, 'fig6': fig6, 'hull_rocking': hull_rocking}


def scenario_names():
    return sorted(SCENARIOS)


def make_scenario(name, rate_hz=100.0, duration_s=20.0):
    """The scenario ``name`` sampled at ``rate_hz`` for ``duration_s`` seconds."""
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise ConfigError(f'unknown scenario {name!r}; choose one of '
                          f'{", ".join(scenario_names())}') from None
    return factory(rate_hz, duration_s)


# -- realistic manoeuvres: driver commands through the vehicle model ---------------------------
# Physically consistent (gravity rotated by the body's pitch and roll, centripetal term, body
# rates from the attitude), unlike the paper's printed test signals.

def _drive(name, t, speed_cmd, yaw_cmd, description, initial_speed=0.0, rough=None):
    from washout_ros.core.vehicle import VehicleModel
    model = VehicleModel()
    model.reset(initial_speed)
    out = model.run(t, speed_cmd, yaw_cmd)
    f = np.array(out.specific_force)
    w = np.array(out.angular_velocity)
    if rough is not None:
        f, w = _rough_ground(t, f, w, *rough)
    dw = np.gradient(w, t, axis=0) if t.size > 1 else np.zeros_like(w)
    return Scenario(name, t, f, w, dw, description)


def _band_limited(rng, t, sigma, f_lo, f_hi):
    """Seeded Gaussian noise with energy between ``f_lo`` and ``f_hi`` Hz, std ``sigma``."""
    n = t.size
    if n < 4:
        return np.zeros(n)
    dt = t[1] - t[0]
    spectrum = np.fft.rfft(rng.normal(size=n))
    freq = np.fft.rfftfreq(n, dt)
    spectrum[(freq < f_lo) | (freq > f_hi)] = 0.0
    x = np.fft.irfft(spectrum, n)
    std = x.std()
    return x * (sigma / std if std > 0 else 0.0)


def _rough_ground(t, f, w, seed, heave_sigma, angle_sigma, heave_band_hz=(1.0, 8.0),
                  angle_band_hz=(1.0, 6.0)):
    """Road roughness: body heave acceleration and small pitch/roll oscillations.

    Seeded band-limited noise: heave acceleration with std ``heave_sigma`` (m/s^2) over
    ``heave_band_hz``, pitch and roll perturbations ``d`` with std ``angle_sigma`` (rad) over
    ``angle_band_hz`` (defaults: those of ``slalom_rough``). The perturbations are applied
    consistently to first order: gravity's component ``g d`` appears in the specific force and
    ``d'`` in the body rates.
    """
    rng = np.random.default_rng(seed)
    heave = _band_limited(rng, t, heave_sigma, *heave_band_hz)
    d_roll = _band_limited(rng, t, angle_sigma, *angle_band_hz)
    d_pitch = _band_limited(rng, t, angle_sigma, *angle_band_hz)
    f = f.copy()
    w = w.copy()
    f[:, 2] += heave
    f[:, 0] += -STANDARD_GRAVITY * d_pitch
    f[:, 1] += STANDARD_GRAVITY * d_roll
    w[:, 0] += np.gradient(d_roll, t)
    w[:, 1] += np.gradient(d_pitch, t)
    return f, w


def launch_brake(rate_hz=100.0, duration_s=20.0):
    t = _time(rate_hz, duration_s)
    # speed command ramps: +3 m/s^2 from 1 s to 15 m/s, then -7 m/s^2 (0.7 g) from 11 s
    v = np.where(t < 11.0, np.clip(3.0 * (t - 1.0), 0.0, 15.0),
                 np.clip(15.0 - 7.0 * (t - 11.0), 0.0, 15.0))
    return _drive('launch_brake', t, v, np.zeros(t.size),
                  'launch at 1 s to 15 m/s (3 m/s^2 command ramp), hard braking at 11 s '
                  '(0.7 g command ramp) to rest')


def lane_change(rate_hz=100.0, duration_s=20.0):
    t = _time(rate_hz, duration_s)
    # a single lane change at 20 m/s: yaw-rate command one period of a sine, 4 s long
    r = np.where((t >= 4.0) & (t < 8.0), 0.12 * np.sin(2 * np.pi * (t - 4.0) / 4.0), 0.0)
    return _drive('lane_change', t, np.full(t.size, 20.0), r,
                  'lane change at 20 m/s (yaw-rate command one 4 s sine period)',
                  initial_speed=20.0)


def slalom_rough(rate_hz=100.0, duration_s=20.0):
    t = _time(rate_hz, duration_s)
    r = np.where(t >= 2.0, 0.25 * np.sin(2 * np.pi * 0.4 * (t - 2.0)), 0.0)
    return _drive('slalom_rough', t, np.full(t.size, 12.0), r,
                  'slalom at 12 m/s (0.4 Hz) over rough ground (seeded, 1-8 Hz)',
                  initial_speed=12.0, rough=(7, 0.6, 0.004))


def lane_offset_yaw_rate(t, start_s, duration_s, offset_m, speed_m_s):
    """Yaw-rate command of one lane change: one sine period that moves the path sideways.

    .. math::

        r_c(t) = \\frac{2\\pi d}{v T^2}\\sin\\frac{2\\pi (t - t_0)}{T}, \\qquad
        t_0 \\le t < t_0 + T,

    zero elsewhere. Its heading ``psi = int r_c dt`` starts and ends at zero, and at constant
    speed ``v`` the lateral offset ``v int psi dt`` is ``d`` (small heading angles). The
    vehicle's first-order yaw response has unit DC gain, so it keeps both integrals: the path
    of the vehicle itself ends ``d`` to the side, heading straight, only later.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
    start_s, duration_s : float
        ``t_0`` and ``T``, s.
    offset_m : float
        ``d``, m; positive to the left (REP-103).
    speed_m_s : float
        ``v``, m/s (> 0), constant over the lane change.

    Returns
    -------
    ndarray, shape (N,)
        Yaw-rate command, rad/s.
    """
    peak = 2.0 * np.pi * offset_m / (speed_m_s * duration_s ** 2)
    phase = (t - start_s) / duration_s
    return np.where((phase >= 0.0) & (phase < 1.0), peak * np.sin(2.0 * np.pi * phase), 0.0)


def double_lane_change(rate_hz=100.0, duration_s=20.0):
    """Held out: double lane change at 30 m/s, 3.5 m out and back (module docstring)."""
    t = _time(rate_hz, duration_s)
    speed = 30.0
    r = (lane_offset_yaw_rate(t, 3.0, 2.0, 3.5, speed)
         + lane_offset_yaw_rate(t, 6.0, 2.0, -3.5, speed))
    return _drive('double_lane_change', t, np.full(t.size, speed), r,
                  'double lane change at 30 m/s: 3.5 m to the left over 3-5 s, 1 s in the side '
                  'lane, back over 6-8 s (yaw-rate command two 2 s sine periods)',
                  initial_speed=speed)


#: ``brake_in_curve``: curve radius (m), speed before braking and after (m/s), braking command
#: ramp (m/s^2), start of braking (s).
_CURVE_RADIUS_M = 100.0
_CURVE_SPEED_M_S = 20.0
_CURVE_EXIT_SPEED_M_S = 5.0
_CURVE_BRAKE_M_S2 = 8.0
_CURVE_BRAKE_START_S = 9.0


def brake_in_curve(rate_hz=100.0, duration_s=20.0):
    """Held out: braking from 20 to 5 m/s on a 100 m curve (module docstring)."""
    from washout_ros.core.vehicle import VehicleModel
    t = _time(rate_hz, duration_s)
    v0, radius = _CURVE_SPEED_M_S, _CURVE_RADIUS_M
    v_cmd = np.clip(v0 - _CURVE_BRAKE_M_S2 * (t - _CURVE_BRAKE_START_S), _CURVE_EXIT_SPEED_M_S,
                    v0)
    # The driver holds the 100 m curve: yaw rate r = e v / R, with e a smoothstep curve entry
    # over 2-4 s. The speed does not depend on the yaw rate, so a first run gives it; the yaw
    # command leads the wanted rate by the yaw time constant (r_c = r + tau_r dr/dt, the
    # inverse of the first-order yaw response), as a driver who anticipates the car.
    model = VehicleModel()
    model.reset(v0)
    speed = np.array(model.run(t, v_cmd, np.zeros(t.size)).speed)
    accel = (v_cmd - speed) / model.params.speed_time_constant_s
    s = np.clip((t - 2.0) / 2.0, 0.0, 1.0)
    entry = s * s * (3.0 - 2.0 * s)
    d_entry = np.where((t > 2.0) & (t < 4.0), 3.0 * s * (1.0 - s), 0.0)
    rate = entry * speed / radius
    d_rate = (d_entry * speed + entry * accel) / radius
    r_cmd = rate + model.params.yaw_rate_time_constant_s * d_rate
    return _drive('brake_in_curve', t, v_cmd, r_cmd,
                  'braking in a 100 m curve: 20 m/s, curve entry over 2-4 s, steady at 4 m/s^2 '
                  'lateral, braking from 9 s (-8 m/s^2 command ramp) to 5 m/s in the curve',
                  initial_speed=v0)


def motorway_rough(rate_hz=100.0, duration_s=20.0):
    """Held out: 120 km/h cruise, 0.6 m lane drift, rough road (module docstring)."""
    t = _time(rate_hz, duration_s)
    speed = 120.0 / 3.6
    r = (lane_offset_yaw_rate(t, 3.0, 6.0, 0.6, speed)
         + lane_offset_yaw_rate(t, 11.0, 6.0, -0.6, speed))
    return _drive('motorway_rough', t, np.full(t.size, speed), r,
                  'motorway cruise at 120 km/h with a gentle 0.6 m lane drift and back, over a '
                  'smoother, faster road (seeded, heave 1-12 Hz)',
                  initial_speed=speed, rough=(11, 0.4, 0.0025, (1.0, 12.0), (1.0, 8.0)))


def _hull_modes(t, u, freq_hz, damping):
    """Hull angles, rates and angular accelerations (N, 3) of roll, pitch and yaw modes
    ``a'' + 2 zeta omega a' + omega^2 a = u`` driven by ``u`` (N, 3) rad/s^2 from rest (exact
    for ``u`` piecewise linear between samples: ``scipy.signal.lsim``)."""
    from scipy.signal import lsim

    angle, rate, acc = (np.zeros_like(u) for _ in range(3))
    for k in range(3):
        omega, zeta = 2.0 * np.pi * freq_hz[k], damping[k]
        a = [[0.0, 1.0], [-omega ** 2, -2.0 * zeta * omega]]
        _, y, _ = lsim((a, [[0.0], [1.0]], np.eye(2), np.zeros((2, 1))), u[:, k], t - t[0])
        angle[:, k], rate[:, k] = y[:, 0], y[:, 1]
        acc[:, k] = u[:, k] - 2.0 * zeta * omega * rate[:, k] - omega ** 2 * angle[:, k]
    return angle, rate, acc


def _pulse(t, start_s, duration_s):
    """A raised-cosine pulse of unit area over [start, start + duration]."""
    x = (t - start_s) / duration_s
    return np.where((x >= 0.0) & (x <= 1.0), (1.0 - np.cos(2.0 * np.pi * x)) / duration_s, 0.0)


def firing_halt(rate_hz=100.0, duration_s=20.0):
    """A SPAAG stops hard, slews its turret and fires (module docstring).

    Figures of a 47 t tracked SPAAG with two 35 mm guns (Gepard class, order of magnitude):

    - the end of a stop from 10 m/s: the deceleration rose to 5 m/s^2 over 0.4 s and ended
      when the vehicle stood, as the scenario starts (the stop itself runs in a
      pre-roll). The braking moment (mass x CG height 1 m / pitch inertia 220 t m^2:
      0.21 rad/s^2 per m/s^2) dived the hull on its suspension's pitch mode (1.1 Hz, damping
      0.2: torsion bars) by about 1.3 deg, and its sudden end rocks it back;
    - two slews, 60 deg to the left at 2 s and back at 9 s (turret angular acceleration
      2 rad/s^2 at each end, raised-cosine pulses), of which 12 % reaches the hull as a reaction
      (turret-to-hull yaw inertia ratio), through a yaw mode of the hull on its tracks (1.3 Hz,
      damping 0.4);
    - a 1 s burst after each slew (at 5 and 12 s), 18 rounds/s from the two guns: a mean recoil
      of 0.45 m/s^2 on the standing hull, each round a 10 ms half-sine, with a nose-up pitch
      moment from trunnions 1.6 m above the CG (0.35 rad/s^2 per m/s^2 of recoil) and a roll
      moment of the guns' lateral offset (0.1 rad/s^2 per m/s^2; roll mode 0.8 Hz, damping
      0.3).

    Gravity follows the hull's attitude to first order, as in :func:`_rough_ground`. A rotation
    reaches each station through its own lever arm.
    """
    t = _time(rate_hz, duration_s)
    # the stop happens in a pre-roll of 2.2 s: the scenario starts as the vehicle stands, its
    # hull rocking back (the braking before it is the platform's ordinary surge cue, the same
    # at every station, which would swamp the stations' differences)
    pre = 2.2
    tp = np.concatenate([t[0] - pre + np.arange(int(round(pre * rate_hz))) / rate_hz, t])
    decel = 5.0 * np.clip((tp + pre) / 0.4, 0.0, 1.0)
    dt = np.diff(tp, prepend=tp[0])
    speed = 10.0 - np.cumsum(decel * dt)
    decel = np.where(speed > 0.0, decel, 0.0)            # standing: the brakes hold
    slew = np.zeros(tp.size)
    for start, angle_deg in ((2.0, 60.0), (9.0, -60.0)):
        peak = 0.5                           # rad/s gained by a 0.5 s pulse of mean 1 rad/s^2
        coast = max(abs(np.radians(angle_deg)) / peak - 0.5, 0.0)
        slew += np.sign(angle_deg) * peak * 2.0 * (
            _pulse(tp, start, 0.5) - _pulse(tp, start + 0.5 + coast, 0.5))
    recoil = np.zeros(tp.size)
    for start in (5.0, 12.0):
        for k in range(18):
            x = (tp - start - k / 18.0) / 0.01
            recoil += np.where((x >= 0.0) & (x <= 1.0), np.sin(np.pi * x), 0.0)
    recoil *= 0.45 / (18.0 * 0.02 / np.pi)   # a 10 ms half-sine has area 0.02 / pi
    # roll, pitch (+: nose down, REP-103), yaw
    u = np.column_stack([0.1 * recoil, 0.21 * decel - 0.35 * recoil, -0.12 * slew])
    angle, rate, _ = _hull_modes(tp, u, (0.8, 1.1, 1.3), (0.3, 0.2, 0.4))
    g = STANDARD_GRAVITY
    f = np.column_stack([-decel - recoil - g * angle[:, 1], g * angle[:, 0],
                         np.full(tp.size, g)])
    keep = tp.size - t.size
    f, rate = f[keep:], rate[keep:]
    dw = np.gradient(rate, t, axis=0) if t.size > 1 else np.zeros_like(rate)
    return Scenario('firing_halt', t, f, rate, dw,
                    'SPAAG at a firing halt: the hull rocking back after a hard stop, two turret '
                    'slews (hull yaw reaction), a 1 s burst after each (recoil: surge, '
                    'nose-up pitch, roll)')


SCENARIOS.update({'launch_brake': launch_brake, 'lane_change': lane_change,
                  'slalom_rough': slalom_rough, 'double_lane_change': double_lane_change,
                  'brake_in_curve': brake_in_curve, 'motorway_rough': motorway_rough,
                  'firing_halt': firing_halt})

#: The realistic manoeuvres the cueing may be tuned on.
REALISTIC = ('launch_brake', 'lane_change', 'slalom_rough')
#: Realistic manoeuvres held out: never used for tuning, only to check a tuning generalises.
HELD_OUT = ('double_lane_change', 'brake_in_curve', 'motorway_rough')


# -- a corpus: realistic manoeuvres with drawn parameters ---------------------------------------

#: Kinds of the corpus (:func:`corpus_scenario`).
CORPUS_KINDS = ('launch_brake', 'lane_change', 'slalom_rough', 'cornering', 'motorway_rough')


def corpus_scenario(kind, seed, rate_hz=100.0, duration_s=20.0):
    """One realistic manoeuvre of ``kind`` with its parameters drawn from ``seed``.

    The same vehicle model and road as the bundled manoeuvres, with speeds, timings,
    amplitudes and road roughness drawn uniformly from ranges a road vehicle drives
    (numpy's ``default_rng(seed)``: the same seed gives the same scenario):

    - ``launch_brake``: launch at 2-4 m/s^2 to 10-20 m/s from 0.5-2 s, braking at 4-8 m/s^2
      from 9-12 s;
    - ``lane_change``: one lane change of 2.8-3.8 m to either side over 3-5 s at 12-30 m/s,
      starting at 3-8 s;
    - ``slalom_rough``: a slalom at 8-15 m/s, 0.3-0.5 Hz, yaw-rate command 0.12-0.3 rad/s, over
      rough ground (heave 0.3-0.8 m/s^2 rms, pitch and roll 0.002-0.005 rad rms, 1-8 Hz);
    - ``cornering``: into a curve of 60-150 m radius at 12-22 m/s (smoothstep entry over 2 s at
      2-5 s), held, and out again (over 2 s at 11-15 s), to either side;
    - ``motorway_rough``: a cruise at 25-36 m/s with a lane drift of 0.3-1.0 m and back, over a
      smoother, faster road (heave 0.2-0.5 m/s^2 rms, 1-12 Hz).

    The name is ``<kind>_<seed>``.
    """
    if kind not in CORPUS_KINDS:
        raise ConfigError(f'unknown corpus kind {kind!r}; choose one of '
                          f'{", ".join(CORPUS_KINDS)}')
    rng = np.random.default_rng([CORPUS_KINDS.index(kind), int(seed)])
    t = _time(rate_hz, duration_s)
    name = f'{kind}_{seed}'
    if kind == 'launch_brake':
        a, top, t0 = rng.uniform(2.0, 4.0), rng.uniform(10.0, 20.0), rng.uniform(0.5, 2.0)
        brake, tb = rng.uniform(4.0, 8.0), rng.uniform(9.0, 12.0)
        v = np.where(t < tb, np.clip(a * (t - t0), 0.0, top),
                     np.clip(min(top, a * (tb - t0)) - brake * (t - tb), 0.0, top))
        return _drive(name, t, v, np.zeros(t.size),
                      f'launch at {a:.1f} m/s^2 to {top:.1f} m/s, braking at {brake:.1f} m/s^2 '
                      f'from {tb:.1f} s')
    if kind == 'lane_change':
        speed, d = rng.uniform(12.0, 30.0), rng.uniform(2.8, 3.8) * rng.choice([-1.0, 1.0])
        span, t0 = rng.uniform(3.0, 5.0), rng.uniform(3.0, 8.0)
        r = lane_offset_yaw_rate(t, t0, span, d, speed)
        return _drive(name, t, np.full(t.size, speed), r,
                      f'lane change of {d:+.2f} m over {span:.1f} s at {speed:.1f} m/s',
                      initial_speed=speed)
    if kind == 'slalom_rough':
        speed, freq, amp = rng.uniform(8.0, 15.0), rng.uniform(0.3, 0.5), rng.uniform(0.12, 0.3)
        heave, angle = rng.uniform(0.3, 0.8), rng.uniform(0.002, 0.005)
        r = np.where(t >= 2.0, amp * np.sin(2 * np.pi * freq * (t - 2.0)), 0.0)
        return _drive(name, t, np.full(t.size, speed), r,
                      f'slalom at {speed:.1f} m/s, {freq:.2f} Hz over rough ground',
                      initial_speed=speed,
                      rough=(int(rng.integers(1 << 30)), heave, angle))
    if kind == 'cornering':
        speed, radius = rng.uniform(12.0, 22.0), rng.uniform(60.0, 150.0)
        t_in, t_out = rng.uniform(2.0, 5.0), rng.uniform(11.0, 15.0)
        side = rng.choice([-1.0, 1.0])
        s_in = np.clip((t - t_in) / 2.0, 0.0, 1.0)
        s_out = np.clip((t - t_out) / 2.0, 0.0, 1.0)
        shape = s_in * s_in * (3 - 2 * s_in) - s_out * s_out * (3 - 2 * s_out)
        return _drive(name, t, np.full(t.size, speed), side * shape * speed / radius,
                      f'a {radius:.0f} m curve at {speed:.1f} m/s', initial_speed=speed)
    speed, d = rng.uniform(25.0, 36.0), rng.uniform(0.3, 1.0) * rng.choice([-1.0, 1.0])
    r = (lane_offset_yaw_rate(t, 3.0, 6.0, d, speed)
         + lane_offset_yaw_rate(t, 11.0, 6.0, -d, speed))
    return _drive(name, t, np.full(t.size, speed), r,
                  f'motorway cruise at {speed:.1f} m/s with a {d:+.2f} m drift',
                  initial_speed=speed,
                  rough=(int(rng.integers(1 << 30)), rng.uniform(0.2, 0.5), 0.0025,
                         (1.0, 12.0), (1.0, 8.0)))
