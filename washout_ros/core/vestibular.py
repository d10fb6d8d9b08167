"""Human vestibular model: what an occupant feels, in the vehicle and in the simulator.

The paper (section 3.2, steps 2 and 5) passes the specific force and the angular velocity at an
occupant's head through a "vestibular model" and compares the two perceptions by MSE (eq. 6)
and correlation. It gives no model; this module supplies the linear otolith and
semicircular-canal models of the classical motion-cueing literature, three axes each, built on
:mod:`washout_ros.core.lti` (one FOH kernel for streaming and batch).

Models
------
Otolith (specific force ``f`` -> perceived specific force ``f_hat``, per axis):

.. math::

    \\frac{\\hat f}{f}(s) = K\\,\\frac{\\tau_a s + 1}{(\\tau_L s + 1)(\\tau_S s + 1)}

Semicircular canals (angular velocity ``w`` -> perceived angular velocity ``w_hat``, per axis,
the torsion pendulum with neural adaptation):

.. math::

    \\frac{\\hat\\omega}{\\omega}(s) =
    \\frac{\\tau_a \\tau_L s^2}{(\\tau_a s + 1)(\\tau_L s + 1)(\\tau_S s + 1)}

Constants (defaults)
--------------------
One set throughout: the vestibular models of Reid & Nahon's motion-drive work (L. D. Reid and
M. A. Nahon, "Flight simulation motion-base drive algorithms: Part 1 - Developing and testing
the equations", UTIAS Report 296, University of Toronto, 1985), usually traced to Zacharias
(G. L. Zacharias, "Motion cue models for pilot-vehicle analysis", AMRL-TR-78-2, 1978) and
Young & Meiry (1968):

=========  =========  =========  =========
canal      tau_L / s  tau_S / s  tau_a / s
=========  =========  =========  =========
roll (x)   6.1        0.1        30.0
pitch (y)  5.3        0.1        30.0
yaw (z)    10.2       0.1        30.0
=========  =========  =========  =========

=========  =========  =========  =========  ===
otolith    tau_a / s  tau_L / s  tau_S / s  K
=========  =========  =========  =========  ===
x, y, z    13.2       5.33       0.66       0.4
=========  =========  =========  =========  ===

The primary reports were not available here; the numbers were checked against a public
implementation that takes them from N. Murgovski, "Vehicle modelling and washout filter tuning
for the Chalmers Vehicle Simulator" (MSc thesis, Chalmers University of Technology):
github.com/ZiGaMi/StewardPlatformEvaluation, ``simulation/human_perception.py``. That source
gives per-axis canal constants and one otolith set for all three axes, so the otolith
defaults are the same on x, y and z. Every constant can be overridden per axis (a scalar or a
3-vector). An often-used alternative canal set, tau_L = 5.7 s and tau_a = 80 s without a short
time constant (Merfeld's observer constants, e.g. Vingerhoets et al. 2009, J. Neurophysiol.
102:2232, table 4; the form Telban & Cardullo use, NASA CR-2005-213747), is
``tau_long_s=5.7, tau_adapt_s=80.0, tau_short_s=0.0``.

Units and normalisation
-----------------------
Time constants in seconds; specific force in m/s^2 in and out; angular velocity in rad/s in
and out. The canal model already has unit gain in its passband (``1/tau_L << w << 1/tau_S``),
so its output is a perceived angular velocity in rad/s as it stands.

The otolith's DC gain is ``K = 0.4``. By default (``unit_dc_gain=True``) the otolith is divided
by ``K``, so that a sustained specific force is perceived at its own value in m/s^2: an
occupant at rest feels ``+g`` on z, and the steady state of tilt coordination reads as the
specific force it stands in for. The published perception topics are ``sensor_msgs/Imu``,
whose ``linear_acceleration`` is m/s^2 at +9.81 on z at rest (REP-145), and this keeps them
so. The choice does not change fidelity: vehicle and simulator go through the same model, so a
constant factor leaves the correlation unchanged and scales the MSE of eq. 6 by ``1/K^2``,
which leaves the constraints of eqs. 10-11 (an MSE against a rule MSE) unchanged and cancels
in eq. 9 once the MSE there is normalised by a reference MSE. The normalised model keeps the
literature model's relative weighting: between ``1/tau_L`` and ``1/tau_S`` (0.19-1.5 rad/s)
its gain is about ``tau_a/tau_L = 2.5``, so onsets weigh more than sustained force.
``unit_dc_gain=False`` gives the model with ``K`` as published.

Initial state
-------------
A person sitting still has long felt ``+g`` on z. Starting the otolith at zero state would make
every run begin with a spurious 1 g onset, so the otolith starts at the steady state of a
specific force: ``reset(specific_force0=...)``, or by default the first sample that arrives.
The canals start at rest (zero state: a rotation present in the first sample is felt as an
onset); ``reset(angular_velocity0=...)`` starts them adapted to a constant rotation instead.
"""

import functools
import math
import numbers

import numpy as np

from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.lti import ContinuousSystem, ss_run, StateSpaceFilter

__all__ = [
    'OTOLITH_GAIN', 'OTOLITH_TAU_LEAD_S', 'OTOLITH_TAU_LONG_S', 'OTOLITH_TAU_SHORT_S',
    'CANAL_TAU_LONG_S', 'CANAL_TAU_SHORT_S', 'CANAL_TAU_ADAPT_S',
    'otolith_system', 'canal_system', 'VestibularModel',
]

# Reid & Nahon (1985), see the module docstring. Axis order x, y, z (roll, pitch, yaw).
OTOLITH_GAIN = 0.4
OTOLITH_TAU_LEAD_S = 13.2
OTOLITH_TAU_LONG_S = 5.33
OTOLITH_TAU_SHORT_S = 0.66
CANAL_TAU_LONG_S = (6.1, 5.3, 10.2)
CANAL_TAU_SHORT_S = (0.1, 0.1, 0.1)
CANAL_TAU_ADAPT_S = (30.0, 30.0, 30.0)


def _per_axis(value, name, *, allow_zero=False):
    """A scalar or 3-vector parameter as a (3,) array, checked finite and positive."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f'{name} must be a number or three numbers, got {value!r}') from None
    if v.ndim == 0:
        v = np.full(3, float(v))
    if v.shape != (3,):
        raise ConfigError(
            f'{name} must be a number or three numbers [x, y, z], got shape {v.shape}')
    if not np.all(np.isfinite(v)):
        raise ConfigError(f'{name} must be finite, got {v.tolist()}')
    if np.any(v < 0.0) or (not allow_zero and np.any(v == 0.0)):
        bound = '>= 0' if allow_zero else '> 0'
        raise ConfigError(f'{name} must be {bound} on every axis, got {v.tolist()}')
    return v


def _lag(tau_s):
    """Polynomial of ``tau s + 1``; a zero time constant drops the factor."""
    return np.array([tau_s, 1.0]) if tau_s > 0.0 else np.array([1.0])


def otolith_system(*, gain=OTOLITH_GAIN, tau_lead_s=OTOLITH_TAU_LEAD_S,
                   tau_long_s=OTOLITH_TAU_LONG_S, tau_short_s=OTOLITH_TAU_SHORT_S,
                   unit_dc_gain=True):
    """Otolith model of three axes, ``K (tau_a s + 1) / ((tau_L s + 1)(tau_S s + 1))``.

    Parameters
    ----------
    gain : float or array_like, shape (3,)
        ``K``, dimensionless (> 0). Ignored when ``unit_dc_gain`` is true.
    tau_lead_s : float or array_like, shape (3,)
        Lead time constant ``tau_a``, s (>= 0).
    tau_long_s : float or array_like, shape (3,)
        Long lag ``tau_L``, s (> 0).
    tau_short_s : float or array_like, shape (3,)
        Short lag ``tau_S``, s (>= 0; 0 drops the factor).
    unit_dc_gain : bool
        Divide by ``K`` so that a constant specific force is perceived at its value in m/s^2
        (see the module docstring for why this is the default).

    Returns
    -------
    ContinuousSystem
        Inputs: specific force (3,), m/s^2. Outputs: perceived specific force (3,), m/s^2
        (times ``K`` when ``unit_dc_gain`` is false). Block diagonal, axes x, y, z.
    """
    k = _per_axis(gain, 'otolith gain')
    tau_a = _per_axis(tau_lead_s, 'otolith tau_lead_s', allow_zero=True)
    tau_l = _per_axis(tau_long_s, 'otolith tau_long_s')
    tau_s = _per_axis(tau_short_s, 'otolith tau_short_s', allow_zero=True)
    axes = []
    for i in range(3):
        num = (1.0 if unit_dc_gain else k[i]) * _lag(tau_a[i])
        den = np.polymul(_lag(tau_l[i]), _lag(tau_s[i]))
        axes.append(ContinuousSystem.from_tf(num, den))
    return ContinuousSystem.block_diag(axes)


def canal_system(*, tau_long_s=CANAL_TAU_LONG_S, tau_short_s=CANAL_TAU_SHORT_S,
                 tau_adapt_s=CANAL_TAU_ADAPT_S):
    """Semicircular canals, three axes: ``tau_a tau_L s^2 / ((tau_a s+1)(tau_L s+1)(tau_S s+1))``.

    Parameters
    ----------
    tau_long_s : float or array_like, shape (3,)
        Long (cupula) time constant ``tau_L`` per axis [roll, pitch, yaw], s (> 0).
    tau_short_s : float or array_like, shape (3,)
        Short time constant ``tau_S``, s (>= 0; 0 drops the factor).
    tau_adapt_s : float or array_like, shape (3,)
        Adaptation time constant ``tau_a``, s (> 0).

    Returns
    -------
    ContinuousSystem
        Inputs: angular velocity (3,), rad/s, body axes x, y, z. Outputs: perceived angular
        velocity (3,), rad/s (unit gain in the passband, zero at DC). Block diagonal.
    """
    tau_l = _per_axis(tau_long_s, 'canal tau_long_s')
    tau_s = _per_axis(tau_short_s, 'canal tau_short_s', allow_zero=True)
    tau_a = _per_axis(tau_adapt_s, 'canal tau_adapt_s')
    axes = []
    for i in range(3):
        num = np.array([tau_a[i] * tau_l[i], 0.0, 0.0])
        den = np.polymul(np.polymul(_lag(tau_a[i]), _lag(tau_l[i])), _lag(tau_s[i]))
        axes.append(ContinuousSystem.from_tf(num, den))
    return ContinuousSystem.block_diag(axes)


def _vector3(value, name):
    """One sample of a 3-vector signal as a (3,) float array, checked finite."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f'{name} must be three numbers, got {value!r}') from None
    if v.shape != (3,):
        raise InputError(f'{name} must have shape (3,), got {v.shape}')
    if not np.all(np.isfinite(v)):
        raise InputError(f'{name} has NaN or Inf entries: {v.tolist()}; drop or repair the '
                         'sample before the vestibular model')
    return v


def _sample(specific_force, angular_velocity):
    """One input sample ``[f, w]`` as a (6,) array; the fast path of :meth:`step`."""
    try:
        f = np.asarray(specific_force, dtype=float)
        w = np.asarray(angular_velocity, dtype=float)
    except (TypeError, ValueError):
        f = w = None
    # fsum over six numbers is the cheapest NaN/Inf test; the slow path names the culprit.
    if f is None or f.shape != (3,) or w.shape != (3,) or \
            not math.isfinite(math.fsum(u := np.concatenate((f, w)))):
        _vector3(specific_force, 'specific_force')
        _vector3(angular_velocity, 'angular_velocity')
        raise InputError('specific_force or angular_velocity too large to be finite in sum')
    return u


def _signal(value, name, shape):
    """A block of a signal as a C-contiguous float array of ``shape``, checked finite."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f'{name} must be an array of numbers') from None
    if v.shape != shape:
        raise InputError(f'{name} must have shape {shape}, got {v.shape}')
    if not np.all(np.isfinite(v)):
        bad = np.argwhere(~np.isfinite(v))[0].tolist()
        raise InputError(f'{name} has NaN or Inf entries (first at index {bad}); drop or '
                         'repair those samples before the vestibular model')
    return np.ascontiguousarray(v)


def _interval(dt_ns):
    """One sample interval as a positive int of nanoseconds (cheap: called at up to 1 kHz)."""
    if isinstance(dt_ns, numbers.Integral) and not isinstance(dt_ns, bool) and dt_ns > 0:
        return int(dt_ns)
    if isinstance(dt_ns, numbers.Real) and math.isfinite(dt_ns) and dt_ns > 0 and \
            dt_ns == int(dt_ns):
        return int(dt_ns)
    raise InputError(f'dt_ns must be a positive integer number of nanoseconds, got {dt_ns!r} '
                     '(stamps must increase; lti.dt_to_ns converts seconds)')


def _intervals(dt_ns, first_needed):
    """Sample intervals as int64 nanoseconds, shape (N,), checked positive.

    ``first_needed`` is false before the first sample ever: entry 0 is then ignored.
    """
    d = np.asarray(dt_ns)
    if d.ndim != 1:
        raise InputError(f'dt_ns must be one-dimensional, got shape {d.shape}')
    if not np.issubdtype(d.dtype, np.integer):
        if not np.issubdtype(d.dtype, np.floating) or not np.all(np.isfinite(d)) or \
                np.any(d != np.rint(d)):
            raise InputError('dt_ns must be integer nanoseconds (lti.dt_to_ns converts '
                             'seconds)')
    d = d.astype(np.int64)
    checked = d if first_needed else d[1:]
    if np.any(checked <= 0):
        k = int(np.argmax(checked <= 0)) + (0 if first_needed else 1)
        raise InputError(f'dt_ns[{k}] = {int(d[k])}: sample intervals must be positive '
                         '(stamps must increase; drop duplicated or reordered samples)')
    return d


def _key(value):
    """A hashable form of a scalar or per-axis model constant (for :func:`_organs`)."""
    a = np.asarray(value, dtype=float)
    return float(a) if a.ndim == 0 else tuple(float(v) for v in a.reshape(-1))


@functools.lru_cache(maxsize=32)
def _organs(gain, tau_lead, tau_long, tau_short, unit_dc_gain, c_long, c_short, c_adapt):
    """The otolith, canal and joint systems of one set of constants, built once per process:
    every chain run makes a model per occupant and side, and building the systems from their
    transfer functions cost about 40 % of a 20 s ``simulate()`` at 100 Hz. The matrices are
    shared, so they are made read-only."""
    otolith = otolith_system(gain=gain, tau_lead_s=tau_lead, tau_long_s=tau_long,
                             tau_short_s=tau_short, unit_dc_gain=unit_dc_gain)
    canal = canal_system(tau_long_s=c_long, tau_short_s=c_short, tau_adapt_s=c_adapt)
    joint = ContinuousSystem.block_diag([otolith, canal])
    for system in (otolith, canal, joint):
        for m in (system.A, system.B, system.C, system.D):
            m.setflags(write=False)
    return otolith, canal, joint


class VestibularModel:
    """Otoliths and semicircular canals of one occupant, streaming or in blocks.

    The two organs run as one block-diagonal :class:`~washout_ros.core.lti.ContinuousSystem`
    (inputs ``[f, w]``, outputs ``[f_hat, w_hat]``) through one
    :class:`~washout_ros.core.lti.StateSpaceFilter`, so :meth:`step` costs one compiled
    kernel call per sample and gives bit-identical results to :meth:`run`.

    Parameters
    ----------
    otolith_gain, otolith_tau_lead_s, otolith_tau_long_s, otolith_tau_short_s,
    otolith_unit_dc_gain :
        See :func:`otolith_system`; scalars or 3-vectors [x, y, z].
    canal_tau_long_s, canal_tau_short_s, canal_tau_adapt_s :
        See :func:`canal_system`; scalars or 3-vectors [roll, pitch, yaw].

    Attributes
    ----------
    otolith, canal, system : ContinuousSystem
        The two organs and their block-diagonal union (6 inputs, 6 outputs).

    Notes
    -----
    Inputs are in the head frame (REP-103 body axes: x forward, y left, z up): specific force
    in m/s^2 as an IMU reads it (+g on z at rest), angular velocity in rad/s. Each axis is
    filtered independently. The initial state is described in the module docstring.
    """

    def __init__(self, *, otolith_gain=OTOLITH_GAIN, otolith_tau_lead_s=OTOLITH_TAU_LEAD_S,
                 otolith_tau_long_s=OTOLITH_TAU_LONG_S, otolith_tau_short_s=OTOLITH_TAU_SHORT_S,
                 otolith_unit_dc_gain=True, canal_tau_long_s=CANAL_TAU_LONG_S,
                 canal_tau_short_s=CANAL_TAU_SHORT_S, canal_tau_adapt_s=CANAL_TAU_ADAPT_S):
        constants = (otolith_gain, otolith_tau_lead_s, otolith_tau_long_s, otolith_tau_short_s,
                     bool(otolith_unit_dc_gain), canal_tau_long_s, canal_tau_short_s,
                     canal_tau_adapt_s)
        try:
            key = tuple(c if isinstance(c, bool) else _key(c) for c in constants)
        except (TypeError, ValueError):
            key = None      # not numbers: the systems' own checks say what is wrong
        self.otolith, self.canal, self.system = (_organs.__wrapped__(*constants) if key is None
                                                 else _organs(*key))
        self._filter = StateSpaceFilter(self.system)
        self.reset()

    # -- initial state -------------------------------------------------------------------

    def _initial_state(self, specific_force0, angular_velocity0):
        """State (n,) with the otolith settled on ``specific_force0`` (None: zero state) and
        the canals at rest (``angular_velocity0`` None) or adapted to it."""
        x_oto = np.zeros(self.otolith.n_states) if specific_force0 is None else \
            self.otolith.steady_state(specific_force0)
        x_can = np.zeros(self.canal.n_states) if angular_velocity0 is None else \
            self.canal.steady_state(angular_velocity0)
        return np.concatenate((x_oto, x_can))

    def reset(self, specific_force0=None, angular_velocity0=None):
        """Back to the initial state.

        Parameters
        ----------
        specific_force0 : array_like, shape (3,), optional
            Specific force (m/s^2) the otolith has long been exposed to; its steady state is
            the initial state. None (default): the first sample that arrives is used, so a
            run never starts with a spurious onset. ``[0, 0, 0]`` gives the zero state.
        angular_velocity0 : array_like, shape (3,), optional
            Constant angular velocity (rad/s) the canals have adapted to. None (default): at
            rest (zero state).
        """
        # Validate both before touching any state, so a rejected reset changes nothing.
        w0 = None if angular_velocity0 is None else \
            _vector3(angular_velocity0, 'angular_velocity0')
        f0 = None if specific_force0 is None else _vector3(specific_force0, 'specific_force0')
        self._angular_velocity0 = w0
        self._pending_first_sample = f0 is None
        self._filter.reset(self._initial_state(f0, w0))

    def _settle_on(self, specific_force):
        """Deferred initialisation: otolith at the steady state of the first sample."""
        self._filter.reset(self._initial_state(specific_force, self._angular_velocity0))
        self._pending_first_sample = False

    # -- filtering -----------------------------------------------------------------------

    def step(self, dt_ns, specific_force, angular_velocity):
        """One sample.

        Parameters
        ----------
        dt_ns : int
            Interval since the previous sample, nanoseconds (> 0). Ignored for the first
            sample after :meth:`reset`.
        specific_force : array_like, shape (3,)
            Specific force at the head, m/s^2.
        angular_velocity : array_like, shape (3,)
            Angular velocity of the head, rad/s.

        Returns
        -------
        perceived_specific_force : ndarray, shape (3,)
            m/s^2 (see the module docstring for the normalisation).
        perceived_angular_velocity : ndarray, shape (3,)
            rad/s.
        """
        u = _sample(specific_force, angular_velocity)
        if self._filter.primed:
            dt_ns = _interval(dt_ns)
        else:
            dt_ns = 0  # ignored by the filter for its first sample
            if self._pending_first_sample:
                self._settle_on(u[:3])
        y = self._filter.step(dt_ns, u)
        return y[:3], y[3:]

    def run(self, dt_ns, specific_force, angular_velocity):
        """A block of samples, continuing from the current state.

        Parameters
        ----------
        dt_ns : array_like of int, shape (N,)
            Interval before each sample, nanoseconds (> 0; entry 0 ignored for the first
            block after :meth:`reset`).
        specific_force : array_like, shape (N, 3)
            m/s^2.
        angular_velocity : array_like, shape (N, 3)
            rad/s.

        Returns
        -------
        perceived_specific_force : ndarray, shape (N, 3)
            m/s^2.
        perceived_angular_velocity : ndarray, shape (N, 3)
            rad/s.
        """
        d = _intervals(dt_ns, first_needed=self._filter.primed)
        n = d.shape[0]
        f = _signal(specific_force, 'specific_force', (n, 3))
        w = _signal(angular_velocity, 'angular_velocity', (n, 3))
        if n and not self._filter.primed and self._pending_first_sample:
            self._settle_on(f[0])
        u = np.concatenate((f, w), axis=1)
        if n == 1:
            # Callers that stream through run() one sample at a time: the step path runs the
            # same kernel on the same cached matrices without run()'s block bookkeeping
            # (about 30 instead of 100 us per call).
            y = self._filter.step(int(d[0]) if self._filter.primed else 0, u[0])[np.newaxis]
        else:
            y = self._filter.run(d, u)
        return np.ascontiguousarray(y[:, :3]), np.ascontiguousarray(y[:, 3:])

    def run_many(self, dt_ns, specific_force, angular_velocity, specific_force0=None,
                 angular_velocity0=None):
        """S independent trajectories on a common time base, each from a fresh initial state.

        Leaves this model's streaming state untouched. Trajectory ``s`` gives exactly (bit
        for bit) what :meth:`run` gives after ``reset(specific_force0, angular_velocity0)``:
        the same FOH kernel, ``lti.ss_run``, on the same matrices, called once per trajectory.

        Parameters
        ----------
        dt_ns : array_like of int, shape (N,)
            Interval before each sample, nanoseconds; entry 0 is ignored.
        specific_force : array_like, shape (S, N, 3)
            m/s^2.
        angular_velocity : array_like, shape (S, N, 3)
            rad/s.
        specific_force0 : array_like, shape (3,) or (S, 3), optional
            Otolith initial condition per trajectory (see :meth:`reset`); None: each
            trajectory's first sample.
        angular_velocity0 : array_like, shape (3,) or (S, 3), optional
            Canal adaptation per trajectory; None: at rest.

        Returns
        -------
        perceived_specific_force : ndarray, shape (S, N, 3)
            m/s^2.
        perceived_angular_velocity : ndarray, shape (S, N, 3)
            rad/s.
        """
        d = _intervals(dt_ns, first_needed=False)
        n = d.shape[0]
        f_arr = np.asarray(specific_force)
        s_count = f_arr.shape[0] if f_arr.ndim == 3 else -1
        if s_count < 0:
            raise InputError(f'specific_force must have shape (S, N, 3), got {f_arr.shape}')
        f = _signal(f_arr, 'specific_force', (s_count, n, 3))
        w = _signal(angular_velocity, 'angular_velocity', (s_count, n, 3))
        f0 = self._initial_conditions(specific_force0, 'specific_force0', s_count)
        w0 = self._initial_conditions(angular_velocity0, 'angular_velocity0', s_count)
        u = np.concatenate((f, w), axis=2)
        y = np.empty((s_count, n, self.system.n_outputs))
        if n and s_count:
            d = d.copy()
            # The first interval is never used (each trajectory starts unprimed); fill it as
            # StateSpaceFilter.run does so that the stacked matrices are the same.
            d[0] = d[1] if n > 1 else 1
            phi, p, q, index = self._filter.cache.stacks(d)
            c, dd = self.system.C, self.system.D
            for s in range(s_count):
                x = self._initial_state(f[s, 0] if f0 is None else f0[s],
                                        None if w0 is None else w0[s])
                y[s] = ss_run(phi, p, q, c, dd, index, u[s], x, np.zeros(u.shape[2]), False)
        return np.ascontiguousarray(y[:, :, :3]), np.ascontiguousarray(y[:, :, 3:])

    @staticmethod
    def _initial_conditions(value, name, s_count):
        """None, or a (3,) / (S, 3) initial condition as an (S, 3) array."""
        if value is None:
            return None
        try:
            v = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f'{name} must be three numbers or S rows of three') from None
        if v.shape == (3,):
            v = np.broadcast_to(v, (s_count, 3))
        return _signal(v, name, (s_count, 3))
