"""Model predictive cueing (``method: mpc``): the platform motion that minimises what the occupant
at the washout position would perceive wrongly over a horizon, inside the actuator limits.

The classical washout (:mod:`~washout_ros.core.washout`) fixes its cues in advance by filter
design and cannot see the workspace it has left. This method chooses, every control period, the
platform accelerations over a horizon by a quadratic programme (solved with OSQP, warm-started),
and applies the first of them until the next solve. It takes the same inputs as the classical
filter (the vehicle's motion at the CG, transferred to the washout position by eq. 5 with the
same derivative estimate: the classical filter runs beside it and supplies that, and the
fallback) and produces the same output rows, so the limiter, the fault fade, the safety
envelope, the perception and the fidelity after it are unchanged.

Model (linear, about the platform at neutral)
---------------------------------------------
State: the pose ``q = [x, y, z, roll, pitch, yaw]`` of the washout point W and its rate (Euler
rates), double integrators of the input ``u`` (translational and Euler-angle accelerations,
held over each step), and the states of the vestibular model (the package's otolith and canal
models, :mod:`~washout_ros.core.vestibular`, three axes each) driven by the error between what
the simulator renders at the occupant's head and the vehicle's motion at W:

.. math::

    e_f = u_{xyz} + \\alpha \\times r + g\\,[-\\theta,\\ \\varphi,\\ 0] - (f_W - [0, 0, g]),
    \\qquad e_\\omega = \\dot q_{rpy} - \\omega

(the small-angle specific force of a tilted cabin, the signs of the classical filter's tilt,
:mod:`~washout_ros.core.washout`, *Signs*; ``alpha = u_{rpy}``). Because the vestibular models
are linear, the perceived error is the model applied to the error, so the cost sees what the
occupant perceives.

The head
--------
``r`` is the lever arm from W to the head the model perceives at, ``mpc.head_position_m``
(relative to the platform centre, as an occupant's) less W's offset from the centre: the
platform turns about W (about its centre under ``pivot_mode 'paper'``, where the offset is
zero), so its angular acceleration moves a head above W through ``alpha x r``. The tilt that
cues a braking starts by throwing the head the other way: a pitch acceleration of 0.5 rad/s^2
under a head 0.85 m above W is 0.43 m/s^2 of surge, what a tilt of 2.5 degrees cues. The
perception that measures every
method (:mod:`~washout_ros.core.perception`) feels it, and a model without it does not: on
motorway_rough the MPC that knew the future did worse than the one that held the present
(README, *Model predictive cueing*). The vehicle's side needs no term: the classical part
above the split renders the vehicle's own rotation about the same point, so its lever arm at
the head is the vehicle's, and the centripetal ``omega x (omega x r)`` is second order. A
washout position set at runtime (a ramp) updates ``r`` in place (:meth:`_CueingQP.fill`).

Cost, over horizon steps of length ``h_k`` (an integral, so the steps may differ):
``sum_k h_k (|W_f y_f|^2 + |W_w y_w|^2 + |W_q q|^2 + |W_v qdot|^2 + |W_u u|^2)
+ |W_j (u_k - u_{k-1})|^2 / h_k``, with ``y`` the perceived errors. The pose and rate terms pull
the platform home (the washout); the last two keep it smooth. With ``terminal_weight`` the
state where the horizon ends also pays its cost-to-go: the Riccati solution of the last step's
model with the same stage cost and a zero reference, so a plan cannot leave an excursion or a
perceived error it never pays for (without it the held prediction over-commits).

Constraints at the end of every step:

- actuator lengths inside ``[min + margin, max - margin]``, linearised through the
  inverse-kinematics Jacobian about the current pose (re-linearised at every solve), the pose of
  the platform centre ``C = W + [d]_x theta`` to first order (``d`` the offset of W from C);
- actuator rates inside ``(1 - rate_margin)`` of the rate limit through the same Jacobian;
- the tilt rate: roll and pitch rates stay within ``[min(0, w), max(0, w)]`` widened by the
  classical filter's ``tilt_max_rate_rad_s`` (the rotation perception threshold, Groen & Bles
  2004), ``w`` the vehicle's rate as predicted over the step: the platform may turn as the
  vehicle does, but any rotation it adds to tilt the occupant (tilt coordination) or takes
  away stays below the threshold, so it is not felt.

Horizon
-------
``horizon_steps`` steps over ``horizon_s``: the first ``fine_steps`` of one control period
each, the rest equal (a long horizon at a small cost, as in move-blocking MPC cueing).

Prediction
----------
``'constant'`` (live): the vehicle's motion low-passed at ``prediction_cutoff_hz`` is held over
the horizon (decaying with ``prediction_decay_s`` when that is set), and what lies above the
cutoff (road noise, 1-8 Hz, which cannot be predicted) fades from its present value with the
cutoff's time constant. With ``prediction_persistence_s`` the part of the low-passed motion
that has lasted is held without decay: on each axis, when the low-passed motion has kept one
sign over the last ``prediction_persistence_s``, ``prediction_persistence_share`` of the least
magnitude it had over that window is predicted to last the whole horizon, and only the rest
decays. A curve or a braking that has lasted a few seconds is predicted to go on (with the
decay alone the MPC sees every sustained motion end within a fraction of a second, so it
never tilts far enough for it, and lets the tilt fall back while the vehicle still brakes or
corners); a
lane change or a slalom, whose motion reverses within the window, keeps the decaying
prediction. The share is the odds that what has lasted lasts the horizon, the prediction
their expected value: held whole, the tilt built for a launch that then ends takes seconds to
unwind within the tilt-rate threshold, a false cue the horizon did not foresee. With
``prediction_age_gain`` (per axis) the fade of the rest lengthens with the age of the motion:
its time constant is ``prediction_decay_s + gain * max(0, age - prediction_age_onset_s)``,
``age`` how long the low-passed motion on that axis has kept its sign and not begun to ease
(the present motion at least its low-pass; counted at the solves, and a turn or an easing
starts it afresh). What has lasted longer is predicted to last longer (the expected remaining
life grows with the life so far, as for most things that last a random time), what eases is
predicted to end (with the sign alone, the tilt built for a launch lingered after it: false
cues on 26 % of launch_brake's time against 13 %), and unlike the persistence it works from
the start: a braking of two seconds is over before a window of four has seen it. The
defaults lengthen surge from its start (launches and braking last) and sway after 2.5 s (a
lane change's or a slalom's sway reverses within that; a curve's lasts). ``'preview'``
(replay): the bag's own future, averaged over each step.

Frequency split
---------------
``split_hz`` (per axis, [x, y, z, roll, pitch, yaw]; 0 on every axis: off): on each axis the
MPC renders the vehicle's motion low-passed at the split, and the classical filter running
beside renders what lies above it: its commanded pose and rate, without its tilt
coordination, through the complementary high-pass (:func:`split_system`), added to the
MPC's. Road noise (1-8 Hz) cannot be predicted, and an MPC that holds its input for a control
period renders it late: on motorway_rough that made the cue worse than a platform standing
still, where the classical filter, which follows every sample, renders it well. The split is
the structure of frequency-splitting MPC cueing (arXiv 2309.01689). The defaults
(``bench/tune_mpc.py``) leave the MPC surge and sway below 1.2 Hz, where prediction and the
workspace matter and tilt coordination lives (at 2.46 Hz, the value before a rough motorway
was in the tuning set, the MPC rendered the 1.2-3 Hz part of its road noise late, and the
driver's surge and sway error on that road was the classical filter's or worse), and give
heave and the vehicle's own rotation to the classical filter almost whole (splits of
0.04-0.08 Hz): the MPC cannot
sustain them either, and rendered late they were most of its error on the rough roads
(README, *Model predictive cueing*). The MPC still tilts the cabin for surge and sway. The
part beside it is inside its constraints where it can be: the actuator lengths are
linearised about the whole pose commanded, the classical part's pose included (live, its
present value held over the horizon; the bound, :class:`OptimalCueing`, knows it all). Its
rates are not under the tilt-rate bounds, which keep the MPC's own rotation below the
threshold: the classical part's rotation is the vehicle's, high-passed (held over the
horizon, the road noise in it shook the bounds: rough slalom 0.66 -> 0.80 of the default's
MSE, the whole platform's rotation beyond the vehicle's 5.6 -> 9.3 deg/s). ``rate_margin``
keeps actuator speed in reserve for its rates, and the limiter after the method catches the
rest (its share is reported). The split starts from rest, not settled on the first sample:
a first sample is no estimate of the motion below a split of 0.04-0.08 Hz (on a rough road it
is mostly noise), and settled on it the low-pass held a rough road's first heave and roll
sample for ten seconds as a cue to render (motorway_rough: the MPC heaved 5 cm, the bound
10 cm, and their heave error rose above a platform standing still's; README, *Model
predictive cueing*). From rest the MPC's low-pass rises to a motion the bag starts in with the
split's own step response, and the measure's occupants start settled on the first sample
(:mod:`~washout_ros.core.perception`, *One initial state*), so the MPC's modelled error starts
at zero like theirs.

Time
----
A solve runs when a sample reaches the next control instant; between solves the state
advances exactly along the held acceleration at every input sample, so the output is
interpolated to the input rate. Live (``realtime=True``) a solve that fails or overruns
``budget_s`` (OSQP's time limit) falls back for that control period (counted in
:attr:`MpcCueing.fallbacks`): the platform follows the last plan, which was feasible when it
was made and stays so (the state evolves exactly as the plan assumed), or, with no plan left,
brakes to rest. The pose and its rate stay continuous. (Not the classical filter's
accelerations: applied to a state the classical filter did not produce they drift, and they
know nothing of the constraints.) Before it is applied, the first step of every plan is
checked with the exact inverse kinematics (the QP saw the limits linearised); a step that
would leave them counts as ``outside_limits`` and falls back the same way. Across a stamp gap
longer than a control period (no output in between; the live ``washout_filter`` resets after
``max_gap_s`` anyway) the platform completes the control period it was in and rests there.
The reference is clipped to :data:`REFERENCE_LIMITS`. Offline (replay, the optimiser) the
budget is not applied, so results do not depend on the machine's load.
"""

import collections
from dataclasses import dataclass, field, fields, replace
import math
import time

import numpy as np
import osqp
import scipy.linalg
import scipy.sparse as sp

from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.lti import ContinuousSystem, StateSpaceFilter
from washout_ros.core.platform import leg_lengths, length_jacobian
from washout_ros.core.transfer import skew
from washout_ros.core.vestibular import canal_system, otolith_system
from washout_ros.core.washout import (
    block_intervals,
    centre_from_washout_point,
    check_signals,
    N_OUT,
    rotate_zyx,
    WashoutFilter,
    WashoutOutput,
)

__all__ = ['MpcParameters', 'MpcCueing', 'OptimalCueing', 'horizon_steps_s',
           'tilt_beyond', 'tilt_rate_excess', 'REFERENCE_LIMITS', 'split_system']

_N_PLATFORM = 12
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
#: A solve that ran out of iterations is used when its constraints hold to this (m, m/s, rad/s)
_MAX_ITER_PRIMAL_RESIDUAL = 1e-3
#: OSQP meets constraints to its tolerance (1e-3): the tilt-rate bounds keep this in reserve
_TILT_RATE_RESERVE_RAD_S = 2e-3
#: OSQP's Ruiz equilibration passes (its default 10). The QP is written in physical units of
#: similar size, and equilibrating it made the warm-started solves slower where the reference
#: changes fast: over 60 s at 100 Hz (``bench/mpc_step.py``'s path, iterations per solve
#: p99 / max) with 10 passes slalom_rough 190 / 300, double_lane_change 170 / 560,
#: motorway_rough 130 / 230, lane_change 60 / 100; with none 40 / 80, 40 / 60, 40 / 70,
#: 20 / 60, and the same perceived error to 0.2 % (OSQP's tolerance).
_OSQP_SCALING = 0


def _vec(*values):
    return field(default_factory=lambda: np.array(values, dtype=float))


@dataclass(frozen=True)
class MpcParameters:
    """Parameters of the model predictive cueing (module doc).

    Defaults: tuned by hand and grid search for the default platform on the tuning set (fig6
    and ``scenarios.REALISTIC``, one-occupant cabin, constant prediction) to the lowest worst
    ratio of the driver's perceived specific-force MSE to the shipped classical default's,
    with no fallbacks and the limits cutting nothing; then the split per axis, the
    angular-velocity weight, the prediction cutoff and the terminal weight by
    ``bench/tune_mpc.py`` (both cabins), and last the surge and sway split, then the surge
    and sway weights, the horizon and the decay (``--group weights``) by the same bench on a
    tuning set that also holds a curve and a rough motorway, and with the head model
    (``head_position_m``) the persistence of the prediction (``--group persistence``; the
    weights re-searched about their values kept them), and last the age of the prediction
    (``--sweep age_gain...``); README, "Model predictive cueing".

    Attributes
    ----------
    control_period_s : time between solves, s
    horizon_s : prediction horizon, s
    horizon_steps : number of steps over the horizon
    fine_steps : leading steps of one control period each (the rest share the remainder)
    weight_specific_force : (3,) on the perceived specific-force error x, y, z, per m/s^2
    weight_angular_velocity : (3,) on the perceived angular-velocity error, per rad/s
    weight_position : (6,) home pull on the pose, per m and per rad
    weight_velocity : (6,) on the pose rate, per m/s and rad/s
    weight_acceleration : (6,) on the input, per m/s^2 and rad/s^2
    weight_jerk : (6,) on the change of the input, per m/s^3 and rad/s^3
    prediction_cutoff_hz : the constant prediction holds the motion below this frequency
    prediction_decay_s : time constant of the held motion's decay, s (0: held)
    prediction_persistence_s : the low-passed motion that has kept its sign this long is held
        without decay, its least magnitude over that window (module doc, *Prediction*), s
        (0: off)
    prediction_persistence_share : the share of that least magnitude held (0-1)
    prediction_age_gain : (6,) per axis [x, y, z, roll, pitch, yaw], s per s: the decay's time
        constant lengthens by this much per second the low-passed motion has kept its sign
        without easing beyond ``prediction_age_onset_s`` (module doc, *Prediction*; 0: a
        fixed decay)
    prediction_age_onset_s : (6,) per axis, s
    split_hz : (6,) frequency split per axis [x, y, z, roll, pitch, yaw], Hz: above it the
        classical filter running beside renders the motion, below it the MPC; 0 on every axis:
        the MPC renders everything; module doc, *Frequency split*
    terminal_weight : scale of the terminal cost on the platform's state at the end of the
        horizon: the cost-to-go (LQR, Riccati) of bringing the platform home under the home
        pull and input weights, so that a plan pays for the excursion it leaves (0: none)
    budget_s : time budget of one live solve, s (OSQP's time limit)
    length_margin_m : actuator length margin inside the stroke, m
    rate_margin : fraction of the actuator rate limit kept in reserve (for the classical
        filter's part above the split: road noise moves the actuators fast over millimetres)
    max_iter : OSQP iteration limit
    head_position_m : (3,) the head whose perception the model describes, relative to the
        upper-platform centre, platform frame, m (the master occupant's ``head_position_m``):
        the platform's angular acceleration moves it through its lever arm from the washout
        point (module doc, *The head*)
    """

    control_period_s: float = 0.02
    horizon_s: float = 1.4
    horizon_steps: int = 20
    fine_steps: int = 5
    weight_specific_force: np.ndarray = _vec(1.46, 1.46, 1.0)
    weight_angular_velocity: np.ndarray = _vec(9.9, 9.9, 9.9)
    weight_position: np.ndarray = _vec(0.6, 0.6, 1.0, 1.0, 1.0, 1.0)
    weight_velocity: np.ndarray = _vec(0.186, 0.186, 1.0, 1.0, 1.0, 1.0)
    weight_acceleration: np.ndarray = _vec(0.139, 0.139, 0.05, 0.05, 0.05, 0.05)
    weight_jerk: np.ndarray = _vec(0.01, 0.01, 0.01, 0.01, 0.01, 0.01)
    prediction_cutoff_hz: float = 0.323
    prediction_decay_s: float = 0.287
    prediction_persistence_s: float = 4.01
    prediction_persistence_share: float = 0.478
    prediction_age_gain: np.ndarray = _vec(0.5, 1.0, 0.0, 0.0, 0.0, 0.0)
    prediction_age_onset_s: np.ndarray = _vec(0.0, 2.5, 0.0, 0.0, 0.0, 0.0)
    terminal_weight: float = 1.94
    split_hz: np.ndarray = _vec(1.2, 1.2, 0.062, 0.0373, 0.0373, 0.0848)
    budget_s: float = 0.005
    length_margin_m: float = 0.005
    rate_margin: float = 0.3
    max_iter: int = 4000
    head_position_m: np.ndarray = _vec(0.0, 0.0, 0.85)

    _MAY_BE_ZERO = ('prediction_decay_s', 'prediction_persistence_s',
                    'prediction_persistence_share', 'terminal_weight',
                    'budget_s', 'length_margin_m', 'rate_margin', 'fine_steps')
    _SIZES = {'weight_specific_force': 3, 'weight_angular_velocity': 3, 'weight_position': 6,
              'weight_velocity': 6, 'weight_acceleration': 6, 'weight_jerk': 6,
              'split_hz': 6, 'prediction_age_gain': 6, 'prediction_age_onset_s': 6}

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == 'head_position_m':
                try:
                    head = np.array(value, dtype=float).reshape(-1)
                except (TypeError, ValueError):
                    head = np.zeros(0)
                if head.shape != (3,) or not np.all(np.isfinite(head)) or \
                        np.linalg.norm(head) > 10.0:
                    raise ConfigError(f'head_position_m must be three finite numbers within 10 '
                                      f'm of the platform centre (metres, platform frame), got '
                                      f'{value!r}')
                head.setflags(write=False)
                object.__setattr__(self, f.name, head)
                continue
            if f.name in self._SIZES:
                n = self._SIZES[f.name]
                try:
                    arr = np.array(value, dtype=float).reshape(-1)
                except (TypeError, ValueError):
                    raise ConfigError(f'{f.name} must be {n} numbers, got {value!r}') from None
                if arr.size == 1:
                    arr = np.repeat(arr, n)
                if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
                    raise ConfigError(f'{f.name} must be {n} finite numbers >= 0, got '
                                      f'{np.atleast_1d(value).tolist()}')
                arr.setflags(write=False)
                object.__setattr__(self, f.name, arr)
                continue
            integer = f.name in ('horizon_steps', 'fine_steps', 'max_iter')
            try:
                number = int(value) if integer else float(value)
            except (TypeError, ValueError):
                raise ConfigError(f'{f.name} must be a number, got {value!r}') from None
            if integer and number != value:
                raise ConfigError(f'{f.name} must be a whole number, got {value!r}')
            if not math.isfinite(number) or number < 0 or (
                    number == 0 and f.name not in self._MAY_BE_ZERO):
                raise ConfigError(f'{f.name} must be a positive finite number, got {value!r}')
            object.__setattr__(self, f.name, number)
        if self.prediction_persistence_share > 1.0:
            raise ConfigError(f'prediction_persistence_share must be within 0-1, got '
                              f'{self.prediction_persistence_share!r}')
        if self.fine_steps > self.horizon_steps:
            raise ConfigError(f'fine_steps ({self.fine_steps}) must not exceed horizon_steps '
                              f'({self.horizon_steps})')
        if self.horizon_s < self.fine_steps * self.control_period_s * (1 + 1e-9) and \
                self.fine_steps < self.horizon_steps:
            raise ConfigError(f'horizon_s ({self.horizon_s}) must be longer than fine_steps x '
                              f'control_period_s ({self.fine_steps * self.control_period_s:g})')
        if np.any(self.split_hz > 0) and not np.all(self.split_hz > 0):
            raise ConfigError(f'split_hz must be positive on every axis (a split) or 0 on every '
                              f'axis (the MPC renders everything), got {self.split_hz.tolist()}')
        if self.rate_margin >= 1.0:
            raise ConfigError(f'rate_margin must be below 1, got {self.rate_margin}')

    @property
    def split(self):
        """Whether the motion is split between the MPC and the classical filter."""
        return bool(np.all(self.split_hz > 0))

    def replace(self, **changes):
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)


def horizon_steps_s(p):
    """The step lengths of the horizon, s (module doc, *Horizon*)."""
    fine = [p.control_period_s] * p.fine_steps
    rest = p.horizon_steps - p.fine_steps
    if rest == 0:
        return np.array(fine)
    return np.array(fine + [(p.horizon_s - p.fine_steps * p.control_period_s) / rest] * rest)


def tilt_beyond(rate, rendered):
    """The signed part of the roll and pitch rates ``rate`` outside the interval between 0 and
    the vehicle rates they render, ``rendered`` (same shape, ``(..., 2)`` or any): the rotation
    the platform adds to tilt the occupant (or takes away), which must stay below the
    perception threshold. Zero inside the interval: rendering the vehicle's rotation, or less
    of it, adds no tilt."""
    return rate - np.clip(rate, np.minimum(0.0, rendered), np.maximum(0.0, rendered))


def tilt_rate_excess(pose_rate, angular_velocity):
    """How far the whole platform's roll and pitch rates leave the vehicle's, (N, 2) rad/s
    >= 0 (:func:`tilt_beyond`, columns pitch, roll: the order of the tilt limits).

    Of the whole platform: for the MPC this counts the classical part's rotation above the
    split too (its washout return leaves the vehicle's rate), as it counts the classical
    filter's rotational channel; the MPC's own tilt is its output's ``tilt_rate``.
    """
    return np.abs(tilt_beyond(pose_rate[:, [4, 3]], angular_velocity[:, [1, 0]]))


#: The reference is clipped to what a vehicle plausibly does (specific force less gravity,
#: m/s^2, then angular velocity, rad/s): beyond, no platform renders anything more, and a
#: wild sample (a sensor glitch of 1e4) would otherwise scale the QP out of its tolerances.
REFERENCE_LIMITS = np.array([30.0, 30.0, 30.0, 5.0, 5.0, 5.0])


def _inputs(classical, angular_velocity, gravity):
    """What the MPC takes from the classical filter running beside it, a block
    (:class:`~washout_ros.core.washout.WashoutOutput`, N samples): the reference (N, 6), the
    specific force at the washout position less gravity and the vehicle's angular velocity,
    clipped to :data:`REFERENCE_LIMITS`; and the classical filter's pose and pose rate without
    its tilt coordination (N, 12), the part the frequency split hands over (the tilt is the
    low-frequency cue the MPC gives itself, within its own rate bound)."""
    ref = np.concatenate([classical.specific_force_at_washout - (0.0, 0.0, gravity),
                          angular_velocity], axis=1)
    motion = np.concatenate([classical.pose, classical.pose_rate], axis=1)
    motion[:, 3:5] -= classical.tilt
    motion[:, 9:11] -= classical.tilt_rate
    return np.clip(ref, -REFERENCE_LIMITS, REFERENCE_LIMITS), motion


def _split_block(system, stamps, ref, motion):
    """The split filter over a block from rest (module doc, *Frequency split*): (N, 18), the
    low-passed reference then the high-passed motion."""
    split = StateSpaceFilter(system)
    return split.run(block_intervals(stamps, None), np.concatenate([ref, motion], axis=1))


def _pivot(params, washout_position, platform_centre):
    """The offset ``d`` of the washout point from the platform centre (zero under
    ``pivot_mode 'paper'``) and the first-order map of the washout point's pose to the
    centre's, ``p_C = p_W + [d]_x theta`` (6, 6)."""
    d = washout_position - platform_centre if params.pivot_mode == 'washout_point' else \
        np.zeros(3)
    m = np.eye(6)
    m[0:3, 3:6] = skew(d)
    return d, m


class _Held:
    """A signal held from each sample to the next, and its means over any intervals (past
    the last sample the last value is held)."""

    def __init__(self, t, samples):
        span = np.diff(t, append=t[-1] + (t[-1] - t[-2] if t.size > 1 else 0.01))
        self.integral = np.concatenate([np.zeros((1, samples.shape[1])),
                                        np.cumsum(samples * span[:, None], axis=0)])
        self.ends = np.concatenate([t, [t[-1] + span[-1]]])
        self.last = samples[-1]

    def means(self, edges):
        """Mean over each interval between consecutive ``edges`` (s), (len(edges) - 1, m)."""
        inside = np.minimum(edges, self.ends[-1])
        cum = np.stack([np.interp(inside, self.ends, self.integral[:, i])
                        for i in range(self.integral.shape[1])], axis=1)
        cum += np.maximum(0.0, edges - self.ends[-1])[:, None] * self.last[None, :]
        return np.diff(cum, axis=0) / np.diff(edges)[:, None]


def _zoh(a, b, h):
    """Exact zero-order-hold discretisation ``(Ad, Bd)`` over ``h`` seconds."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a * h
    block[:n, n:] = b * h
    e = scipy.linalg.expm(block)
    return e[:n, :n], e[:n, n:]


def split_system(split_hz, damping=0.7071):
    """The frequency split (module doc): inputs the reference (6) and the classical filter's
    pose and pose rate without its tilt (12); outputs the reference through the low-pass
    ``(2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2)`` (6), and the pose and rate through its
    complement, the high-pass ``s^2 / (s^2 + 2 zeta w s + w^2)`` (12), ``w`` the split of the
    axis (``split_hz``, one frequency for every axis or six, [x, y, z, roll, pitch, yaw]: the
    specific force along x and the angular velocity about it split as the pose along and about
    x). The two sum to one, so what the MPC leaves the classical filter renders. The high-pass
    falls steeply (a 0.25 Hz lane change reaches the classical part at 6 % with a 1 Hz split),
    the low-pass slowly (road noise at 4 Hz reaches the MPC at 37 %). The other complementary
    pair, a Butterworth low-pass for the MPC and its complement for the classical filter,
    measured worse on the tuning set (README, *Model predictive cueing*): its complement passes
    70 % of a 0.5 Hz slalom to the classical part, which then cues it on top of the MPC."""
    wn = 2.0 * math.pi * np.broadcast_to(np.asarray(split_hz, dtype=float), (6,))

    def pair(w):
        den = [1.0, 2.0 * damping * w, w * w]
        return (ContinuousSystem.from_tf([2.0 * damping * w, w * w], den),
                ContinuousSystem.from_tf([1.0, 0.0, 0.0], den))

    pairs = [pair(w) for w in wn]
    return ContinuousSystem.block_diag([low for low, _ in pairs]
                                       + [high for _, high in pairs] * 2)


def _lag_form(a, b, c):
    """The same system with one first-order lag per state, ``x_i' = (u_j - x_i) / tau_i``,
    each state of the size of its input: the controllable canonical form of ``tf2ss`` scales
    states by up to the product of the time constants and slows OSQP down. Works on each block
    of states one input drives (an axis of the vestibular models, whose poles are real and
    distinct); a block that is not of that kind is left as it is.
    """
    a2, b2, c2 = a.copy(), b.copy(), c.copy()
    n = a.shape[0]
    owner = np.argmax(np.abs(np.linalg.matrix_power(np.abs(a) + np.eye(n), n) @ np.abs(b)),
                      axis=1)
    for j in range(b.shape[1]):
        idx = np.nonzero(owner == j)[0]
        if idx.size == 0:
            continue
        block = np.ix_(idx, idx)
        w, v = np.linalg.eig(a[block])
        distinct = idx.size == 1 or np.min(np.abs(np.subtract.outer(w, w))
                                           + np.eye(idx.size) * 1e9) > 1e-9
        if np.any(np.abs(w.imag) > 0) or np.any(w.real >= 0) or not distinct:
            continue
        w, v = w.real, v.real
        bm = np.linalg.solve(v, b[idx, j])
        t = v * (bm / -w)[None, :]
        a2[block] = np.diag(w)
        b2[idx, j] = np.linalg.solve(t, b[idx, j])
        c2[:, idx] = c[:, idx] @ t
    return a2, b2, c2


class _Model:
    """The linear model of the module doc: platform double integrators and the vestibular model
    of the error at the head; continuous matrices and their discretisations per step length.
    The head's lever arm ``r`` from the washout point (:meth:`set_lever`) enters the error
    through the input, ``e_f += alpha x r = -[r]_x alpha``, so every discretisation is the one
    at ``r = 0`` plus ``sum_j r_j S_j``: a lever arm that changes (a washout position ramped
    at runtime) updates values, not the QP's structure."""

    def __init__(self, gravity):
        vest = [otolith_system(), canal_system()]
        self.av, self.bv, self.cv = _lag_form(scipy.linalg.block_diag(*[s.A for s in vest]),
                                              scipy.linalg.block_diag(*[s.B for s in vest]),
                                              scipy.linalg.block_diag(*[s.C for s in vest]))
        if np.any(scipy.linalg.block_diag(*[s.D for s in vest])):
            raise ConfigError('the MPC needs strictly proper vestibular models')
        self.nv = self.av.shape[0]
        self.nx = _N_PLATFORM + self.nv
        # error e (6) = ce x_platform + de u - r
        self.ce = np.zeros((6, _N_PLATFORM))
        self.ce[0, 4] = -gravity
        self.ce[1, 3] = gravity
        self.ce[3:6, 9:12] = np.eye(3)
        self.de = np.zeros((6, 6))
        self.de[0:3, 0:3] = np.eye(3)
        a = np.zeros((self.nx, self.nx))
        a[0:6, 6:12] = np.eye(6)
        a[_N_PLATFORM:, :_N_PLATFORM] = self.bv @ self.ce
        a[_N_PLATFORM:, _N_PLATFORM:] = self.av
        b = np.zeros((self.nx, 6 + 6))
        b[6:12, 0:6] = np.eye(6)
        b[_N_PLATFORM:, 0:6] = self.bv @ self.de
        b[_N_PLATFORM:, 6:12] = -self.bv
        self.a, self.b = a, b
        # the input matrix of a unit lever arm along x, y and z (the angular acceleration's
        # part of the head's specific-force error), each (nx, 6)
        self._b_lever = []
        for j in range(3):
            bj = np.zeros((self.nx, 6))
            bj[_N_PLATFORM:, 3:6] = self.bv[:, 0:3] @ -skew(np.eye(3)[j])
            self._b_lever.append(bj)
        self.lever = np.zeros(3)
        self._cache = {}

    def set_lever(self, r):
        """The head's lever arm from the washout point, platform frame, (3,) m."""
        self.lever = np.array(r, dtype=float)
        self.de[0:3, 3:6] = -skew(self.lever)

    def discrete_parts(self, h):
        """``(A, B_u at r = 0, B_r, S)`` of one step of ``h`` seconds, input and reference
        held; ``S`` (3, nx, 6) the change of ``B_u`` per metre of lever arm along x, y, z."""
        key = round(h * 1e9)
        found = self._cache.get(key)
        if found is None:
            ad, bd = _zoh(self.a, np.concatenate([self.b] + self._b_lever, axis=1), h)
            found = self._cache[key] = (ad, bd[:, :6], bd[:, 6:12],
                                        bd[:, 12:].reshape(self.nx, 3, 6).transpose(1, 0, 2))
        return found

    def discrete(self, h):
        """``(A, B_u, B_r)`` of one step of ``h`` seconds at the present lever arm."""
        ad, bu, br, sens = self.discrete_parts(h)
        return ad, bu + np.einsum('j,jab->ab', self.lever, sens), br


def _cost_to_go(step, h, qx, wu, wj):
    """``P`` of the cost-to-go ``x' P x`` of the state at the end of the horizon: the
    unconstrained LQR (Riccati) of the last step's model with the horizon's stage cost and a
    zero reference (the motion over; the jerk weight taken as an input weight). It prices
    both the platform's excursion and the perceived error still in the vestibular states."""
    a, bu, _ = step
    r = np.diag(h * wu + wj / h + 1e-9)
    try:
        sol = scipy.linalg.solve_discrete_are(a, bu, h * qx + 1e-12 * np.eye(qx.shape[0]), r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ConfigError(f'the MPC terminal cost has no solution ({exc}); give every axis a '
                          'weight_position and a weight_velocity') from None
    return 0.5 * (sol + sol.T)


class _CueingQP:
    """The quadratic programme of the module doc over given step lengths, built once.

    Variables: the states at the end of every step, then the inputs of every step. Rows: the
    dynamics, the linearised actuator lengths and rates, the tilt rates. :meth:`fill` updates
    the bounds and the Jacobian's values (one linearisation point for every step, or one per
    step); :meth:`solve` warm-starts from the last solution.
    """

    def __init__(self, model, steps_s, mpc, geometry, tilt_rate_rp, time_limit=None, eps=1e-3):
        self.model, self.h, self.mpc, self.geometry = model, np.asarray(steps_s), mpc, geometry
        self.tilt_rate_rp = np.maximum(0.0, np.asarray(tilt_rate_rp, dtype=float)
                                       - _TILT_RATE_RESERVE_RAD_S)
        self.parts = [model.discrete_parts(h) for h in self.h]
        self.steps = [model.discrete(h) for h in self.h]
        p, nx, nu = mpc, model.nx, 6
        n_steps = self.n_steps = len(self.h)
        n_x_all = n_steps * nx
        n_z = n_x_all + n_steps * nu

        def xi(k):     # first variable of state x_{k+1}
            return k * nx

        def ui(k):     # first variable of input u_k
            return n_x_all + k * nu

        # cost
        qx = np.zeros((nx, nx))
        qx[0:6, 0:6] = np.diag(p.weight_position ** 2)
        qx[6:12, 6:12] = np.diag(p.weight_velocity ** 2)
        wy = np.concatenate([p.weight_specific_force, p.weight_angular_velocity]) ** 2
        qx[_N_PLATFORM:, _N_PLATFORM:] = model.cv.T @ np.diag(wy) @ model.cv
        wu = p.weight_acceleration ** 2
        wj = p.weight_jerk ** 2
        blocks = [2.0 * h * qx for h in self.h]
        if p.terminal_weight > 0:
            blocks[-1] = blocks[-1] + 2.0 * p.terminal_weight * _cost_to_go(
                self.steps[-1], self.h[-1], qx, wu, wj)
        px = sp.block_diag([sp.coo_matrix(b) for b in blocks])
        pu = sp.lil_matrix((n_steps * nu, n_steps * nu))
        for k, h in enumerate(self.h):
            for i in range(nu):
                a = k * nu + i
                pu[a, a] += 2.0 * h * wu[i] + 2.0 * wj[i] / h
                if k > 0:
                    b = a - nu
                    pu[b, b] += 2.0 * wj[i] / h
                    pu[a, b] -= 2.0 * wj[i] / h
                    pu[b, a] -= 2.0 * wj[i] / h
        self.jerk0 = 2.0 * wj / self.h[0]
        self.P = sp.triu(sp.block_diag([px, pu.tocsc()]).tocsc()).tocsc()

        rows, cols, vals = [], [], []

        def put(r0, c0, block, dense=False, mask=None):
            block = np.asarray(block, dtype=float)
            rr, cc = np.nonzero(np.ones(block.shape, dtype=bool) if dense else
                                block if mask is None else mask)
            rows.extend(r0 + rr)
            cols.extend(c0 + cc)
            vals.extend(block[rr, cc])
            return rr, cc

        # the input blocks hold every entry a lever arm can make nonzero, so that a new one
        # (_Model.set_lever) only updates their values (fill follows it)
        input_entries = []
        for k in range(n_steps):
            a, bu, _ = self.steps[k]
            _, bu0, _, sens = self.parts[k]
            r0 = k * nx
            put(r0, xi(k), np.eye(nx))
            if k > 0:
                put(r0, xi(k - 1), -a)
            first = len(vals)
            mask = (bu0 != 0.0) | np.any(sens != 0.0, axis=0)
            input_entries.append((first, put(r0, ui(k), -bu, mask=mask)))
        self.n_dyn = n_steps * nx
        first_jacobian = len(vals)
        row = self.n_dyn
        for k in range(n_steps):          # lengths: J M q_{k+1}
            put(row, xi(k), np.ones((6, 6)), dense=True)
            row += 6
        for k in range(n_steps):          # rates: J M qdot_{k+1}
            put(row, xi(k) + 6, np.ones((6, 6)), dense=True)
            row += 6
        n_jacobian = len(vals) - first_jacobian
        for k in range(n_steps):          # tilt rates: roll and pitch rate of x_{k+1}
            put(row, xi(k) + 9, np.eye(2))
            row += 2
        m = row
        # every (row, column) is put once; numbering the entries tells where each lands in
        # the CSC data, so the Jacobian's values can be updated in place
        order = sp.csc_matrix((np.arange(1.0, len(vals) + 1), (rows, cols)), shape=(m, n_z))
        order.sort_indices()
        entry = order.data.astype(np.int64) - 1
        self.A = sp.csc_matrix((np.array(vals)[entry], order.indices, order.indptr),
                               shape=(m, n_z))
        where = np.empty(len(vals), dtype=np.int64)
        where[entry] = np.arange(len(vals))       # entry number -> place in the CSC data
        jac_pos = where[first_jacobian:first_jacobian + n_jacobian]
        input_pos = np.concatenate([where[first:first + rr.size]
                                    for first, (rr, _) in input_entries])
        self.ax_pos = np.concatenate([jac_pos, input_pos])
        self.input_index = [rc for _, rc in input_entries]
        self.lever = model.lever.copy()
        self.input_values = np.concatenate([-self.steps[k][1][rr, cc]
                                            for k, (rr, cc) in enumerate(self.input_index)])
        self.ui0 = ui(0)
        self.lower = np.zeros(m)
        self.upper = np.zeros(m)
        self.q = np.zeros(n_z)
        self.solver = osqp.OSQP()
        self.solver.setup(self.P, self.q, self.A, self.lower, self.upper, verbose=False,
                          warm_starting=True, polishing=False, eps_abs=eps, eps_rel=eps,
                          max_iter=p.max_iter, adaptive_rho=True, check_termination=10,
                          scaling=_OSQP_SCALING,
                          **({'time_limit': time_limit} if time_limit else {}))
        self.jac_values = None

    def _follow_lever(self):
        """The input blocks of the dynamics at the model's present lever arm
        (:meth:`_Model.set_lever`; a washout position set at runtime). The terminal cost keeps
        the lever arm the QP was built with (it is the cost-to-go of bringing the platform
        home, and hardly depends on it)."""
        r = self.model.lever
        if np.array_equal(r, self.lever):
            return
        self.lever = r.copy()
        self.input_values = np.concatenate(
            [-(bu0[rr, cc] + np.einsum('j,jn->n', r, sens[:, rr, cc]))
             for (_, bu0, _, sens), (rr, cc) in zip(self.parts, self.input_index)])

    def fill(self, x0, ref, lin_w, offset, to_centre, u_prev, turn_rates, added=None):
        """Bounds and Jacobian for the start state ``x0``, the reference ``ref`` (N, 6), the
        washout-point pose(s) ``lin_w`` ((6,) or (N, 6)) to linearise about, the offset of W
        from the centre, the input before the first step (for the jerk term), the
        vehicle's roll and pitch rates the platform may follow, (2,) or (N, 2), and the pose
        ``added`` to the platform centre's beside the MPC ((6,) or (N, 6): the classical
        filter's part above the split), which the actuator lengths must make room for."""
        p, nx, g = self.mpc, self.model.nx, self.geometry
        n = self.n_steps
        self._follow_lever()
        lo, up = self.lower, self.upper
        for k in range(n):
            a, _, br = self.steps[k]
            rhs = br @ ref[k]
            if k == 0:
                rhs = rhs + a @ x0
            lo[k * nx:(k + 1) * nx] = rhs
            up[k * nx:(k + 1) * nx] = rhs
        lin = np.atleast_2d(lin_w)
        if added is not None and np.ndim(added) == 2 and lin.shape[0] == 1:
            lin = np.repeat(lin, n, axis=0)
        q_c = lin.copy()
        for i in range(q_c.shape[0]):
            q_c[i, 0:3] -= np.array(rotate_zyx(*lin[i, 3:6], offset)) - offset
        if added is not None:
            q_c += added          # linearised about the whole pose commanded
        jac = length_jacobian(g, q_c).reshape(-1, 6, 6) @ to_centre
        lengths = leg_lengths(g, q_c).reshape(-1, 6)
        base = np.einsum('kij,kj->ki', jac, lin) - lengths
        if base.shape[0] == 1:
            base = np.repeat(base, n, axis=0)
            jac = np.repeat(jac, n, axis=0)
        n_l = 6 * n
        r0 = self.n_dyn
        lo[r0:r0 + n_l] = (g.min_length_m + p.length_margin_m + base).reshape(-1)
        up[r0:r0 + n_l] = (g.max_length_m - p.length_margin_m + base).reshape(-1)
        rate = g.max_rate_m_s * (1.0 - p.rate_margin)
        lo[r0 + n_l:r0 + 2 * n_l] = -rate
        up[r0 + n_l:r0 + 2 * n_l] = rate
        r1 = r0 + 2 * n_l
        w = np.broadcast_to(turn_rates, (n, 2))
        lo[r1:] = (np.minimum(0.0, w) - self.tilt_rate_rp).reshape(-1)
        up[r1:] = (np.maximum(0.0, w) + self.tilt_rate_rp).reshape(-1)
        self.jac_values = np.concatenate([jac.reshape(-1), jac.reshape(-1),
                                          self.input_values])
        self.q[self.ui0:self.ui0 + 6] = -self.jerk0 * u_prev

    def solve(self):
        """``(None, result)`` when solved, else ``(reason, result)``: ``'over_budget'`` or
        ``'solver_failed'``."""
        self.solver.update(q=self.q, l=self.lower, u=self.upper, Ax=self.jac_values,
                           Ax_idx=self.ax_pos)
        result = self.solver.solve(raise_error=False)
        status = result.info.status_val
        usable = status in _SOLVED or (
            status == osqp.SolverStatus.OSQP_MAX_ITER_REACHED and
            result.info.prim_res < _MAX_ITER_PRIMAL_RESIDUAL)
        if not usable or not np.all(np.isfinite(result.x)):
            return ('over_budget' if status == osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED
                    else 'solver_failed'), result
        return None, result

    def inputs(self, result):
        """The inputs of every step, (N, 6)."""
        return result.x[self.ui0:].reshape(-1, 6)

    def states(self, result):
        """The states at the end of every step, (N, nx)."""
        return result.x[:self.ui0].reshape(self.n_steps, -1)


def _step_means_of_decay(edges, tau):
    """The mean of ``exp(-t / tau)`` over each horizon step between ``edges`` (N + 1, ...),
    ``tau`` broadcasting against them: (N, ...)."""
    return (np.exp(-edges[:-1] / tau) - np.exp(-edges[1:] / tau)) * tau / np.diff(edges, axis=0)


class _SignAge:
    """Per axis, how long the low-passed motion has kept its sign without easing, s: the
    age restarts where it is 0, turns, or the present motion has fallen below it (module doc,
    *Prediction*)."""

    def __init__(self):
        self.age = np.zeros(6)
        self.sign = np.zeros(6)
        self.stamp_ns = None

    def update(self, stamp_ns, lowpassed, now):
        """The ages at ``stamp_ns``, from the low-passed and the present motion, (6,)."""
        sign = np.sign(lowpassed)
        dt = 0.0 if self.stamp_ns is None else (stamp_ns - self.stamp_ns) * 1e-9
        # not easing: the present motion at least its low-pass (to rounding: a motion held
        # from the first sample is its low-pass)
        holding = now * sign >= np.abs(lowpassed) * (1.0 - 1e-9)
        self.age = np.where((sign == self.sign) & (sign != 0.0) & holding, self.age + dt, 0.0)
        self.sign = sign
        self.stamp_ns = stamp_ns
        return self.age


class MpcCueing:
    """Streaming and batch model predictive cueing (module doc); the interface of
    :class:`~washout_ros.core.washout.WashoutFilter`, the same output rows.

    Parameters
    ----------
    params : WashoutParameters
        The classical filter's: it runs beside (transfer to the washout position, fallback);
        its ``gravity_m_s2``, ``tilt_max_rate_rad_s`` and ``pivot_mode`` apply here too.
    mpc : MpcParameters
    geometry : PlatformGeometry
        For the actuator constraints.
    washout_position, platform_centre : as for WashoutFilter.
    realtime : bool
        Apply ``mpc.budget_s`` (live nodes); offline runs leave it out (module doc, *Time*).
    """

    def __init__(self, params, mpc, geometry, washout_position=(0.0, 0.0, 0.0),
                 platform_centre=None, realtime=False):
        self.mpc = mpc
        self.geometry = geometry
        self.realtime = bool(realtime)
        self._classical = WashoutFilter(params, washout_position, platform_centre)
        self.params = self._classical.params
        self._model = _Model(self.params.gravity_m_s2)
        self._h = horizon_steps_s(mpc)
        self._edges = np.concatenate([[0.0], np.cumsum(self._h)])
        self._set_offset()
        self._setup()
        self._vestibular_steps = {}    # per sample interval, ns -> ZOH matrices
        self._split_system = split_system(mpc.split_hz) if mpc.split else None
        self.solves = 0
        self.fallbacks = {}
        self.solve_times_s = None   # a list to record each solve's wall time (benchmarks)
        self.reset()

    # -- the WashoutFilter interface ---------------------------------------------------------

    @property
    def washout_position(self):
        return self._classical.washout_position

    @washout_position.setter
    def washout_position(self, value):
        self._classical.washout_position = value
        self._set_offset()

    @property
    def platform_centre(self):
        return self._classical.platform_centre

    @property
    def primed(self):
        return self._classical.primed

    def _set_offset(self):
        self._offset, self._to_centre = _pivot(self.params, self._classical.washout_position,
                                               self._classical.platform_centre)
        self._model.set_lever(self.mpc.head_position_m - self._offset)

    def reset(self):
        """Forget the past: the next sample starts at neutral, at rest."""
        self._classical.reset()
        self._set_offset()
        self._x = np.zeros(self._model.nx)
        self._u = np.zeros(6)
        self._next_solve_ns = None
        self._last_stamp_ns = None
        self._lp = None
        self._lp_history = collections.deque()     # (stamp ns, low-passed motion) per solve
        self._age = _SignAge()
        self._last_error = np.zeros(6)
        self._plan = None
        self._plan_start_ns = None
        self._added = None
        self._split = StateSpaceFilter(self._split_system) if self._split_system else None

    def set_params(self, params):
        """New classical parameters (those the MPC shares); restarts like WashoutFilter."""
        self.__init__(params, self.mpc, self.geometry, self.washout_position,
                      self.platform_centre, self.realtime)

    # -- the quadratic programme -------------------------------------------------------------

    def _setup(self):
        """The QP of the horizon; solves only update vectors and the Jacobian's values."""
        p = self.mpc
        th = self.params.tilt_max_rate_rad_s
        self._qp = _CueingQP(self._model, self._h, p, self.geometry, (th[1], th[0]),
                             p.budget_s if self.realtime and p.budget_s > 0 else None)

    def _solve(self, x0, ref):
        """Solve for the present state; True with the new plan in ``_plan``, False (counted in
        :attr:`fallbacks`) when the solve failed or overran its budget."""
        started = time.perf_counter()
        self._qp.fill(x0, ref, x0[0:6], self._offset, self._to_centre, self._u, ref[:, 3:5],
                      self._added)
        status, result = self._qp.solve()
        elapsed = time.perf_counter() - started
        self.solves += 1
        if self.solve_times_s is not None:
            self.solve_times_s.append(elapsed)
        if status is not None:
            self.fallbacks[status] = self.fallbacks.get(status, 0) + 1
            return False
        plan = self._qp.inputs(result)
        if not self._exactly_inside(x0, plan[0]):
            self.fallbacks['outside_limits'] = self.fallbacks.get('outside_limits', 0) + 1
            return False
        self._plan = plan.copy()
        return True

    def _exactly_inside(self, x0, u):
        """Whether the first step of a plan ends inside the actuator limits by the exact
        inverse kinematics (the QP saw them linearised)."""
        h = self._h[0]
        q = x0[0:6] + x0[6:12] * h + 0.5 * u * h * h
        if not np.all(np.isfinite(q)) or np.any(np.abs(q[3:6]) > 1.4):
            return False
        row = np.zeros(12)
        row[0:6] = q
        centre_from_washout_point(row, self._offset)
        if self._added is not None:
            row[0:6] += self._added
        lengths = leg_lengths(self.geometry, row[0:6])
        return bool(np.all(lengths >= self.geometry.min_length_m) and
                    np.all(lengths <= self.geometry.max_length_m))

    # -- prediction --------------------------------------------------------------------------

    def _persistent(self, stamp_ns):
        """The part of the low-passed motion predicted to last (module doc, *Prediction*): per
        axis, where it kept its sign over the last ``prediction_persistence_s``, the share
        ``prediction_persistence_share`` of its least magnitude there, with that sign, else 0;
        (6,)."""
        window = self.mpc.prediction_persistence_s
        lp = self._lp
        if window <= 0.0:
            return np.zeros(6)
        history = self._lp_history
        history.append((stamp_ns, lp.copy()))
        start = stamp_ns - round(window * 1e9)
        while len(history) > 1 and history[1][0] <= start:
            history.popleft()
        if history[0][0] > start:            # not that long yet
            return np.zeros(6)
        past = np.array([v for _, v in history])
        same = np.all(past * lp > 0.0, axis=0)
        return np.where(same, np.sign(lp) * np.abs(past).min(axis=0), 0.0) * \
            self.mpc.prediction_persistence_share

    def _reference(self, r_now, stamp_ns):
        """Constant prediction over the horizon (module doc, *Prediction*), (N, 6)."""
        persistent = self._persistent(stamp_ns)
        lp = self._lp - persistent
        edges = self._edges
        h = self._h
        fade = _step_means_of_decay(edges, 1.0 / (2.0 * math.pi * self.mpc.prediction_cutoff_hz))
        tau0 = self.mpc.prediction_decay_s
        if tau0 > 0:
            age = self._age.update(stamp_ns, self._lp, r_now)
            lasted = np.maximum(age - self.mpc.prediction_age_onset_s, 0.0)
            tau = tau0 + self.mpc.prediction_age_gain * lasted
            hold = _step_means_of_decay(edges[:, None], tau)
        else:
            hold = np.ones((h.size, 6))
        return (persistent[None, :] + hold * lp[None, :]
                + fade[:, None] * (r_now - self._lp)[None, :])

    def _update_lowpass(self, r_now, dt_s):
        if self._lp is None:
            self._lp = r_now.copy()
        else:
            a = math.exp(-2.0 * math.pi * self.mpc.prediction_cutoff_hz * dt_s)
            self._lp = a * self._lp + (1.0 - a) * r_now

    # -- stepping ----------------------------------------------------------------------------

    def _advance(self, dt_s):
        """The state from the last sample to this one along the held input. Across a gap
        longer than a control period the platform ends the control period it was in (a step
        the exact kinematics checked) and rests there (module doc, *Time*)."""
        x = self._x
        if dt_s <= self.mpc.control_period_s * 1.5:
            self._integrate(self._u, dt_s)
        else:
            remaining = max(0.0, (self._next_solve_ns - self._last_stamp_ns) * 1e-9) \
                if self._next_solve_ns is not None else 0.0
            self._integrate(self._u, min(dt_s, remaining))
            x[6:12] = 0.0
            self._u = np.zeros(6)
            self._plan = None
        ad, bd = self._vestibular_step(dt_s)
        x[_N_PLATFORM:] = ad @ x[_N_PLATFORM:] + bd @ self._last_error

    def _integrate(self, u, dt_s):
        x = self._x
        x[0:6] += x[6:12] * dt_s + 0.5 * u * dt_s * dt_s
        x[6:12] += u * dt_s

    def _vestibular_step(self, dt_s):
        key = round(dt_s * 1e9)
        found = self._vestibular_steps.get(key)
        if found is None:
            found = self._vestibular_steps[key] = _zoh(self._model.av, self._model.bv, dt_s)
        return found

    def _sample(self, stamp_ns, dt_s, r_raw, motion, fw, dw, row_out, preview):
        """One input sample, from what the classical filter beside made of it (the reference,
        its motion without the tilt, the transferred force and the angular acceleration,
        :func:`_inputs`): maybe a solve, the output row."""
        first = self._last_stamp_ns is None
        if self._split is not None:
            split = self._split.step(round(dt_s * 1e9), np.concatenate([r_raw, motion]))
            r_now = split[0:6]
            # the classical part's pose, held over the horizon: the actuator lengths make
            # room for it. Not its rates in the tilt-rate bounds (module doc, *Frequency
            # split*; low-passed at the prediction cutoff they still cost: rough slalom 0.74)
            self._added = split[6:12].copy()
        else:
            r_now = r_raw
        if not first:
            self._advance(dt_s)
        self._update_lowpass(r_now, 0.0 if first else dt_s)
        if self._next_solve_ns is None or stamp_ns >= self._next_solve_ns:
            ref = preview(stamp_ns) if preview is not None else \
                self._reference(r_now, stamp_ns)
            if self._solve(self._x, ref):
                self._plan_start_ns = stamp_ns
                self._u = self._plan[0].copy()
            else:
                self._u = self._fallback_input(stamp_ns)
            period = round(self.mpc.control_period_s * 1e9)
            self._next_solve_ns = (stamp_ns if self._next_solve_ns is None else
                                   self._next_solve_ns) + period
            if self._next_solve_ns <= stamp_ns:     # a gap: the schedule restarts here
                self._next_solve_ns = stamp_ns + period
        x = self._x
        self._last_error = self._model.ce @ x[:_N_PLATFORM] + self._model.de @ self._u - r_now
        row_out[0:12] = x[0:12]
        centre_from_washout_point(row_out, self._offset)
        if self._split is not None:
            row_out[0:12] += split[6:18]    # the classical filter's motion above the split
        row_out[12:15] = self._u[0:3]
        row_out[15:18] = fw
        row_out[18:21] = dw
        # its own roll and pitch, and the tilt: their rates beyond the vehicle rotation they
        # render (the reference below the split), what the tilt-rate bounds keep in
        row_out[21:23] = x[3:5]
        row_out[23:25] = tilt_beyond(x[9:11], r_now[3:5])
        self._last_stamp_ns = stamp_ns

    def _fallback_input(self, stamp_ns):
        """The input when a solve failed (module doc, *Time*): the last plan where it still
        reaches, else braking the platform to rest over one control period."""
        if self._plan is not None:
            k = int(np.searchsorted(self._edges, (stamp_ns - self._plan_start_ns) * 1e-9,
                                    side='right')) - 1
            if k < len(self._plan):
                return self._plan[k].copy()
        return -self._x[6:12] / self.mpc.control_period_s

    def step(self, stamp_ns, specific_force, angular_velocity):
        """One sample (the live node's path); the output row of WashoutFilter.step."""
        stamp_ns = int(stamp_ns)
        last = self._last_stamp_ns
        dt_s = 0.0 if last is None else (stamp_ns - last) * 1e-9
        # the classical filter beside checks the sample first (InputError before any state
        # of the MPC changes)
        row = self._classical.step(stamp_ns, specific_force, angular_velocity)
        ref, motion = _inputs(WashoutOutput.from_block(row[None]),
                              np.asarray(angular_velocity, dtype=float).reshape(1, 3),
                              self.params.gravity_m_s2)
        out = np.empty(N_OUT)
        self._sample(stamp_ns, dt_s, ref[0], motion[0], row[15:18], row[18:21], out, None)
        return out

    def run(self, t, specific_force, angular_velocity, preview=False):
        """A block of samples, continuing from the current state; ``preview``: the MPC sees
        the block's future (replay). Returns WashoutOutput."""
        stamps, f, w = check_signals(t, specific_force, angular_velocity)
        out = np.empty((stamps.size, N_OUT))
        if stamps.size == 0:
            return WashoutOutput.from_block(out)
        dt_ns = block_intervals(stamps, self._last_stamp_ns)
        classical = self._classical.run(stamps, f, w)
        ref, motion = _inputs(classical, w, self.params.gravity_m_s2)
        look = self._preview_function(stamps, ref, motion) if preview else None
        fw, dw = classical.specific_force_at_washout, classical.angular_acceleration
        for k in range(stamps.size):
            dt_s = 0.0 if (k == 0 and self._last_stamp_ns is None) else dt_ns[k] * 1e-9
            self._sample(int(stamps[k]), dt_s, ref[k], motion[k], fw[k], dw[k], out[k], look)
        return WashoutOutput.from_block(out)

    def _preview_function(self, stamps, ref, motion):
        """``stamp -> (N, 6)`` the block's own reference (what the MPC renders: below the split)
        averaged over each horizon step."""
        if self._split_system is not None:
            ref = _split_block(self._split_system, stamps, ref, motion)[:, 0:6]
        held = _Held((stamps - stamps[0]) * 1e-9, ref)

        def look(stamp_ns):
            return held.means((stamp_ns - stamps[0]) * 1e-9 + self._edges)

        return look


class OptimalCueing:
    """The best any cueing could do on this platform for a motion known in full
    (``method: optimal``, offline only: ``washout_replay --method optimal``).

    One QP over the whole motion on a grid of ``mpc.control_period_s``: the MPC's model, cost
    (weights of ``mpc``), perception thresholds (the tilt-rate bounds), actuator limits and
    frequency split (the classical filter's motion above ``split_hz``), with the whole future
    known and no horizon: the bound of the MPC's structure. The actuator constraints are
    linearised about the platform at neutral, then re-linearised ``relinearisations`` times
    about the previous solution's own poses (one Jacobian per step). The result runs through
    the same limiter, perception and fidelity as every method
    (:func:`~washout_ros.core.chain.simulate`), which checks it with the exact inverse
    kinematics: the limited share says whether the linearisation held. Its perceived error is
    what the methods are compared with: the best the MPC's structure and cost can do with the
    motion known. It is a bound of that cost, not of every method's MSE (it minimises the MPC's
    cost, with its home pull and smoothness, not the MSE alone), so another method can beat
    its MSE. The interface of :class:`MpcCueing` for ``run``; it cannot ``step``.
    """

    #: OSQP for the one large solve: tighter and longer than the live MPC's
    EPS = 1e-4
    MAX_ITER = 20000

    def __init__(self, params, mpc, geometry, washout_position=(0.0, 0.0, 0.0),
                 platform_centre=None, relinearisations=2):
        self.mpc = mpc
        self.geometry = geometry
        self.relinearisations = int(relinearisations)
        self._probe = WashoutFilter(params, washout_position, platform_centre)
        self.params = self._probe.params
        self._model = _Model(self.params.gravity_m_s2)
        self.fallbacks = {}
        self.iterations = []

    @property
    def washout_position(self):
        return self._probe.washout_position

    @washout_position.setter
    def washout_position(self, value):
        self._probe.washout_position = value

    @property
    def platform_centre(self):
        return self._probe.platform_centre

    @property
    def primed(self):
        return False

    def reset(self):
        self._probe.reset()

    def step(self, stamp_ns, specific_force, angular_velocity):
        raise ConfigError('method optimal needs the whole motion in advance: it runs offline '
                          'only (washout_replay --method optimal); use classical or mpc live')

    def run(self, t, specific_force, angular_velocity, preview=True):
        """The optimal platform motion for the whole block; WashoutOutput at its samples."""
        stamps, f, w = check_signals(t, specific_force, angular_velocity, min_samples=2)
        self._probe.reset()
        probe = self._probe.run(stamps, f, w)
        ref_samples, motion = _inputs(probe, w, self.params.gravity_m_s2)
        high = None
        if self.mpc.split:
            # the MPC's structure: the classical filter's motion above the split, the
            # optimisation below it (MpcCueing, *Frequency split*)
            split = _split_block(split_system(self.mpc.split_hz), stamps, ref_samples, motion)
            ref_samples, high = split[:, 0:6], split[:, 6:18]
        ts = (stamps - stamps[0]) * 1e-9
        period = self.mpc.control_period_s
        n = max(1, int(math.ceil(ts[-1] / period - 1e-9)))
        edges = np.arange(n + 1) * period
        ref = _Held(ts, ref_samples).means(edges)
        d, to_centre = _pivot(self.params, self._probe.washout_position,
                              self._probe.platform_centre)
        self._model.set_lever(self.mpc.head_position_m - d)
        th = self.params.tilt_max_rate_rad_s
        qp = _CueingQP(self._model, np.diff(edges), self.mpc.replace(max_iter=self.MAX_ITER),
                       self.geometry, (th[1], th[0]), eps=self.EPS)
        x0 = np.zeros(self._model.nx)
        lin = np.zeros(6)
        # the classical part's pose at the end of every step, inside the actuator limits;
        # its rates not in the tilt-rate bounds, as live (MpcCueing._sample): the bound has
        # the live MPC's constraints (with them, it was worse than the live MPC on
        # motorway_rough, SPAAG: 0.47 of standing still against 0.23)
        added = None if high is None else np.stack(
            [np.interp(edges[1:], ts, high[:, i]) for i in range(6)], axis=1)
        for _ in range(1 + self.relinearisations):
            qp.fill(x0, ref, lin, d, to_centre, np.zeros(6), ref[:, 3:5], added)
            status, result = qp.solve()
            self.iterations.append(int(result.info.iter))
            if status is not None:
                self.fallbacks[status] = self.fallbacks.get(status, 0) + 1
                if _ == 0:
                    raise InputError(f'the optimal cueing QP was not solved '
                                     f'({result.info.status}); the motion may be too long or '
                                     'too wild for one QP')
                break
            states = qp.states(result)
            inputs = qp.inputs(result)
            lin = states[:, 0:6]
        # the platform between grid points, exactly along the piecewise-constant input
        start = np.vstack([x0[None, :_N_PLATFORM], states[:-1, :_N_PLATFORM]])
        k = np.minimum(np.searchsorted(edges, ts, side='right') - 1, n - 1)
        tau = (ts - edges[k])[:, None]
        u = inputs[k]
        out = np.empty((stamps.size, N_OUT))
        out[:, 0:6] = start[k, 0:6] + start[k, 6:12] * tau + 0.5 * u * tau * tau
        out[:, 6:12] = start[k, 6:12] + u * tau
        for row in out:
            centre_from_washout_point(row, d)
        # its own roll and pitch, and their rates beyond the vehicle rotation they render,
        # before the classical part is added (as MpcCueing)
        out[:, 21:23] = out[:, 3:5]
        out[:, 23:25] = tilt_beyond(out[:, 9:11], ref_samples[:, 3:5])
        if high is not None:
            out[:, 0:12] += high
        out[:, 12:15] = u[:, 0:3]
        out[:, 15:18] = probe.specific_force_at_washout
        out[:, 18:21] = probe.angular_acceleration
        return WashoutOutput.from_block(out)
