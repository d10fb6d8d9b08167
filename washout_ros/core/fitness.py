"""Fitness of a washout position: single occupant (eq. 9) and task-led multi-occupant (eqs. 10-13).

:class:`WashoutFitness` turns a candidate washout position ``r_w`` (vehicle frame, metres from
the CG) into one number, lower is better, for a whole swarm at once: ``F(X)`` with ``X`` (n, 3)
returns (n,). It runs the same chain as :func:`washout_ros.core.chain.simulate` (section 3.2,
steps 3-6) and is checked against it in ``test/test_fitness.py``.

Terms (each normalised to 1 at the common washout position, the platform centre)
-------------------------------------------------------------------------------
``U``  actuator usage: the time mean (sample mean) of ``sum_i |l_i - l_i,neutral|`` of the
    *limited* lengths (what the platform does; Fig. 8), divided by its value at the common
    position (by the stroke if that is zero). The paper's ``sum |l_i|`` has no time aggregate
    and would be dominated by the neutral length (see ``fidelity.actuator_usage``).
``R``  correlation: ``2 - r`` of the combined (three-axis) correlation ``r`` of perceived
    specific force (Fig. 7 compares specific force), divided by the same at the common
    position. The paper's term is ``1 / r``, and ``2 - r`` is its tangent at ``r = 1``
    (``1 / r = 1 - (r - 1) + O((r - 1)^2)``): the same value and slope where the correlation is
    good, so the weights keep the paper's balance there, but no pole and no sign change at
    ``r = 0`` (which the bundled lane change has at the common position); it lies in [1, 3]
    and falls evenly with ``r``. The guarded ``1 / max(r, 0.05)`` this package used before was
    flat for every ``r <= 0.05`` and fell off a cliff above: the swarm followed the cliff out
    of the search box (issue 12). (``1 - r`` alone, normalised, would weigh a correlation of
    0.96 -> 0.97 as a 25 % gain.)
``M``  MSE (eq. 6 per unit time, :mod:`~washout_ros.core.fidelity`) of perceived specific force,
    summed over the axes, plus ``angular_weight`` times the MSE of perceived angular velocity
    (default 0: the paper's Fig. 7 is specific force), divided by the same at the common position
    (``optimizer.mse_reference: still``: by the same for the platform standing still, so that M
    is the ratio to standing still; ``config/cotune.yaml`` tunes the filter for that).
``B``  actuator-limit barrier (eqs. 7-8) on the *commanded* (pre-limit) lengths, because the
    :class:`~washout_ros.core.platform.PoseLimiter` keeps the limited ones inside by
    construction. Per leg and side the worst margin over time, normalised by the half stroke
    (1 at neutral, 0 at the limit): ``s_k = (min_t l_i - l_min) / (stroke / 2)`` and
    ``(l_max - max_t l_i) / (stroke / 2)``: the twelve ``-g_k`` of eq. 8. The printed
    ``m sum g_k^-1`` is negative inside (``g_k <= 0``) and rewards approaching the limit; we use
    the SUMT inverse barrier ``m sum_k (1 / s_k - 1)``: 0 for a platform that does not move,
    growing without bound toward the limit. Outside (any ``s_k <= 0``) the value is
    ``penalty_infeasible * (1 + sum_k max(-s_k, 0))``: very large (1e6 by default) but finite
    and graded, so that a swarm started outside can still find its way in.

Single occupant (eq. 9): ``F = w_u U + w_r R + w_m M + B``; at the common position ``F`` is
``w_u + w_r + w_m + B(common)``, so values below that are better than the common position.

Multi-occupant (eqs. 10-13), master crew member from the task (``config.master(task)``):
``F = w_u U + w_r mean_j R_j + w_m M_master + B + n sum_p H_p``. Eq. 12 says ``max`` of
``sum 1/r_j`` but a fitness that is minimised needs ``min`` (larger correlation is better): we
minimise; we take the mean over occupants instead of the sum so that the weight does not scale
with the crew. The sensation constraints (eqs. 10-11) ``f_p <= f_p,common / q_p`` with
``q = q_master`` (0.85) for the master and ``q_other`` (0.75) for the others use the MSE ``f`` of
the ``M`` term; their barrier is ``H_p = 1 / s_p - 1 / (1 - q_p)`` with
``s_p = 1 - q_p f_p / f_p,common`` (1 when the MSE is zero, ``1 - q_p`` at the common position,
0 at the constraint) and the same large finite penalty outside.

Several trajectories (bags, scenarios): each is normalised by its own common-position values and
``F`` is their sum (``aggregate='sum'``) or worst case (``'worst'``).

Cueing methods
--------------
With ``config.method`` ``'classical'`` the fitness runs the swarm kernel below. With ``'mpc'``
it runs the whole chain (:func:`~washout_ros.core.chain.simulate`, the model predictive
cueing) once per position: the same terms, about a thousand times slower (seconds per position
on a 20 s bag), so an optimiser run over it takes minutes to hours.

Speed
-----
The vehicle side (each occupant's perception in the vehicle) and the common-position reference
do not depend on ``r_w``: one :func:`~washout_ros.core.chain.simulate` per trajectory at set-up.

The rest runs compiled in one pass over the samples that stores nothing per sample, in lockstep
over one chunk of particles per core (numba ``prange``). The washout is the filter's own kernel:
:func:`~washout_ros.core.washout.washout_step`, which steps P copies of the washout at once,
each with its own washout position and, when the filter is co-tuned
(:mod:`~washout_ros.core.tuning`), its own per-axis parameters (banks of single-input blocks,
``lti.bank``, designed for every particle by one stacked discretisation,
``washout.washout_banks``; the copies innermost, so the banks vectorise). The filter itself is
the case P = 1, so nothing here re-codes it. Then, per particle, the steps of
``platform.limit_run`` (the commanded attitude's sines and cosines, which the washout step
leaves behind, serve the kinematics and, when the limits did not cut, the head motion), and
for the whole chunk at once the simulator head motion through ``perception``'s own helpers
(``head_motion_inputs``, ``head_body_rates``, ``head_specific_force``, which
``perception.head_motion_kernel`` runs for one copy) and the vestibular model, as banks of
single-input blocks with shared coefficients (the recursion is ``lti.foh_sample``'s term for
term and the zero entries of the full matrices contribute exact zeros, so the result is that
of ``ss_run`` on them, checked bit for bit in the tests), and the metrics. With
``angular_weight`` 0 (the default) the simulator's body rates and semicircular canals feed
nothing and are left out.

Measured alternating in one process (``bench/fitness_alternating.py``) against the landed code
of the previous version, which precomputed the washout's linear responses in ``r_w`` and
re-coded its non-linear steps here: the position-only fitness runs 3-6 % slower at 100 Hz
and as fast at 1 kHz (each particle costs the same; a call costs more: the washout's fixed
cost per sample, where the mirror read its linear part off a table), and the co-tuning of
the filter 30 times faster than one ``simulate()`` per candidate, which it needed before
(README, *Speed*).
"""

from dataclasses import dataclass, field, fields, replace
import math

import numba
import numpy as np

from washout_ros.core import config as cfg
from washout_ros.core.chain import simulate
from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.fidelity import false_cue_compiled, PERCEPTION_THRESHOLDS
from washout_ros.core.lti import bank_step, DiscretizationCache
from washout_ros.core.perception import (
    head_body_rates,
    head_motion_inputs,
    head_specific_force,
    simulator_head_motion_system,
)
from washout_ros.core.platform import (
    _fill_rotation,
    _legs_rotated,
    leg_lengths,
    limit_accept,
    limit_cut,
    limit_passes,
)
from washout_ros.core.vestibular import VestibularModel
from washout_ros.core.washout import (
    block_intervals,
    check_signals,
    N_OUT,
    parameter_table,
    washout_banks,
    washout_copies,
    washout_initial_state,
    washout_scratch,
    washout_steady,
    washout_step,
)

__all__ = ['FitnessSettings', 'fitness_settings', 'load_fitness_settings', 'WashoutFitness',
           'MODES', 'AGGREGATES', 'reference_metrics', 'combine']

MODES = ('single', 'multi')
AGGREGATES = ('sum', 'worst')

# Metrics the kernel returns per particle: usage, 12 margins, tilt rate, limited share; then per
# head mse_f, mse_w, corr_f, false_f.
_N_FIXED = 15
_N_HEAD = 4


@dataclass(frozen=True)
class FitnessSettings:
    """The ``optimizer.*`` parameter group; defaults in brackets.

    Attributes
    ----------
    search_lower_m, search_upper_m : (3,) search box for ``r_w``, vehicle frame, m from the CG
        [the cabin: :meth:`box`]
    weight_usage, weight_correlation, weight_mse : weights of U, R, M [1.0, 1.0, 1.0]
    angular_weight : (m/s^2)^2 per (rad/s)^2 of angular-velocity MSE added to M [0.0]
    flat_tolerance : a coordinate whose probes change ``F`` by less than this share of ``F``
        at the common position is held there (:func:`~washout_ros.core.optimize.settle`) [1e-3]
    sensitivity_step : probe step, share of the search box's width per coordinate [0.05]
    penalty_actuator : ``m`` of the actuator barrier [0.01]
    penalty_sensation : ``n`` of the sensation barrier (multi) [0.01]
    penalty_infeasible : value scale outside any constraint [1e6]
    q_master, q_other : eq. 10's q [0.85, 0.75]
    mode, task : 'single'/'multi', 'drive'/'command'/'fire' ['single', 'drive']
    method, max_evals, max_iter, swarm_size, seed : optimiser run ['acpso', 1500, 50, 30, 0]
    tune : ROS names of what the optimizer tunes (:mod:`washout_ros.core.tuning`)
        [('washout_position',)]
    lower, upper : ``{name: bounds}`` of tuned parameters (``optimizer.lower.<name>``) [{}]
    max_tilt_rate_rad_s : co-tuning constraint on the tilt felt as rotation [4 deg/s]
    max_limited_share : co-tuning constraint on the samples the limits cut [0.05]
    max_false_cue_share : co-tuning constraint per occupant [1.0: off]
    mse_reference : what the MSE term M is divided by: ``'common'`` (its value at the common
        position, the paper's normalisation) or ``'still'`` (the platform standing still: M is
        then the ratio to standing still, what fidelity reports) ['common']
    """

    search_lower_m: np.ndarray = None
    search_upper_m: np.ndarray = None
    weight_usage: float = 1.0
    weight_correlation: float = 1.0
    weight_mse: float = 1.0
    angular_weight: float = 0.0
    flat_tolerance: float = 1e-3
    sensitivity_step: float = 0.05
    penalty_actuator: float = 0.01
    penalty_sensation: float = 0.01
    penalty_infeasible: float = 1e6
    q_master: float = 0.85
    q_other: float = 0.75
    mode: str = 'single'
    task: str = 'drive'
    method: str = 'acpso'
    max_evals: int = 1500
    max_iter: int = 50
    swarm_size: int = 30
    seed: int = 0
    tune: tuple = ('washout_position',)
    lower: dict = field(default_factory=dict)
    upper: dict = field(default_factory=dict)
    max_tilt_rate_rad_s: float = 4.0 * math.pi / 180.0
    max_limited_share: float = 0.05
    max_false_cue_share: float = 1.0
    mse_reference: str = 'common'

    _FLOATS = ('weight_usage', 'weight_correlation', 'weight_mse', 'angular_weight',
               'flat_tolerance', 'sensitivity_step', 'penalty_actuator',
               'penalty_sensation', 'penalty_infeasible',
               'q_master', 'q_other', 'max_tilt_rate_rad_s', 'max_limited_share',
               'max_false_cue_share')
    _INTS = ('max_evals', 'max_iter', 'swarm_size', 'seed')

    def __post_init__(self):
        for name in self._FLOATS:
            try:
                v = float(getattr(self, name))
            except (TypeError, ValueError):
                raise ConfigError(f'optimizer.{name} must be a number, got '
                                  f'{getattr(self, name)!r}') from None
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f'optimizer.{name} must be finite and >= 0, got {v}')
            object.__setattr__(self, name, v)
        for name in ('q_master', 'q_other'):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ConfigError(f'optimizer.{name} must be strictly between 0 and 1 (the '
                                  f'paper: 0.85 master, 0.75 others), got {getattr(self, name)}')
        if not 0.0 < self.sensitivity_step <= 0.5:
            raise ConfigError('optimizer.sensitivity_step must be in (0, 0.5] (a share of the '
                              f'search box width), e.g. 0.05, got {self.sensitivity_step}')
        tune = (self.tune,) if isinstance(self.tune, str) else self.tune
        if not tune or not all(isinstance(n, str) and n for n in tune):
            raise ConfigError(f'optimizer.tune must be a list of parameter names (e.g. '
                              f'[washout_position, tilt.scale]), got {self.tune!r}')
        object.__setattr__(self, 'tune', tuple(tune))
        for name in ('lower', 'upper'):
            if not isinstance(getattr(self, name), dict):
                raise ConfigError(f'optimizer.{name} must map parameter names to bounds')
        if self.penalty_infeasible <= 0.0:
            raise ConfigError('optimizer.penalty_infeasible must be > 0 (1e6 is a good default)')
        for name in self._INTS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) and not (
                    isinstance(v, float) and v.is_integer()):
                raise ConfigError(f'optimizer.{name} must be an integer, got {v!r}')
            object.__setattr__(self, name, int(v))
        for name in ('max_evals', 'max_iter'):
            if getattr(self, name) < 1:
                raise ConfigError(f'optimizer.{name} must be at least 1, got '
                                  f'{getattr(self, name)}: give the optimiser a budget')
        if self.swarm_size < 2:
            raise ConfigError(f'optimizer.swarm_size must be >= 2, got {self.swarm_size}')
        if self.seed < 0:
            raise ConfigError(f'optimizer.seed must be >= 0, got {self.seed}')
        if self.mse_reference not in ('common', 'still'):
            raise ConfigError(f'optimizer.mse_reference {self.mse_reference!r}: choose common '
                              '(the paper) or still (the platform standing still)')
        if self.mode not in MODES:
            raise ConfigError(f'optimizer.mode {self.mode!r}: choose one of {", ".join(MODES)}')
        if self.method not in ('acpso', 'acpso-paper', 'pso'):
            raise ConfigError(f'optimizer.method {self.method!r}: choose acpso, acpso-paper '
                              'or pso')
        for name in ('search_lower_m', 'search_upper_m'):
            v = getattr(self, name)
            if v is None:
                continue
            a = np.array(v, dtype=float).reshape(-1) if np.size(v) else np.zeros(0)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ConfigError(f'optimizer.{name} must be three finite numbers [x, y, z] in '
                                  f'metres from the vehicle CG, got {v!r}')
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def box(self, config):
        """``(lower, upper)`` (3,) each, m from the CG; raises on an empty box.

        Where ``search_lower_m`` / ``search_upper_m`` are not given: the cabin. That is the
        bounding box of the platform centre (the common position) and every occupant's head
        in the vehicle frame, grown on every side by the moving platform's radius (the largest
        horizontal distance of its joints from its centre; 0.7 m for the bundled geometry): the
        cabin stands on the platform, so its footprint reaches about that far from the centre,
        and a washout position further from the crew than that is a point where no one sits,
        whose lever arm turns the vehicle's rotations into translations no occupant feels
        (the paper's premise is that the washout position is where the occupants are). The
        bundled cabins: ``[-0.5, -0.7, -1.0] .. [0.9, 0.7, 1.25]`` (washout.yaml) and
        ``[-0.9, -1.15, -0.7] .. [2.9, 1.2, 2.05]`` (spaag.yaml).
        """
        c = np.asarray(config.common_washout_position_m, dtype=float)
        points = np.vstack([c] + [c + o.head_position_m for o in config.occupants])
        margin = float(np.linalg.norm(config.platform.platform_joints_m[:, :2], axis=1).max())
        lo = points.min(0) - margin if self.search_lower_m is None else self.search_lower_m
        hi = points.max(0) + margin if self.search_upper_m is None else self.search_upper_m
        if not np.all(lo < hi):
            bad = [a for a, ok in zip('xyz', lo < hi) if not ok]
            raise ConfigError(f'search box is empty or inverted on {", ".join(bad)}: '
                              f'optimizer.search_lower_m {np.asarray(lo).tolist()} must be below '
                              f'optimizer.search_upper_m {np.asarray(hi).tolist()} on every axis')
        return np.array(lo, dtype=float), np.array(hi, dtype=float)

    def replace(self, **changes):
        return replace(self, **changes)


def fitness_settings(params):
    """:class:`FitnessSettings` from flattened parameters (``optimizer.<field>``)."""
    names = {f.name for f in fields(FitnessSettings) if not f.name.startswith('_')}
    given = {k.split('.', 1)[1]: v for k, v in params.items() if k.startswith('optimizer.')}
    for side in ('lower', 'upper'):
        bounds = {k.split('.', 1)[1]: given.pop(k) for k in list(given)
                  if k.startswith(side + '.')}
        if bounds:
            given[side] = bounds
    unknown = sorted(set(given) - names)
    if unknown:
        raise ConfigError(f'unknown optimizer parameter(s) {", ".join(unknown)}; known: '
                          f'{", ".join(sorted(names))}')
    return FitnessSettings(**given)


def load_fitness_settings(path=None):
    """:class:`FitnessSettings` of a parameter file (default: the bundled washout.yaml)."""
    return fitness_settings(cfg.load_parameters(path or cfg.default_config_path()))


# ---------------------------------------------------------------------------------------------
# Compiled per-particle chain
# ---------------------------------------------------------------------------------------------

@numba.njit(cache=True, inline='always')
def _bank_state(b, x, xs, k):
    """Scatter a full state ``x`` (n,) into particle ``k`` of the block states ``xs`` of the
    bank ``b`` of :func:`_block_stacks`."""
    states = b[7]
    for g in range(states.shape[0]):
        for i in range(3):
            xs[g, i, k] = x[states[g, i]] if i < states.shape[1] and states[g, i] >= 0 else 0.0


@numba.njit(cache=True)
def _block_ss(b, u, x, copies):
    """``lti.bank_step`` over a block of samples for ``copies`` particles fed alike, from the
    full state ``x`` (n,), with a bank of :func:`_block_stacks` (its coefficients shared, as in
    the swarm); the first sample is not propagated. Returns ``y`` (N, p, copies) (the tests
    compare each copy with ``ss_run``)."""
    outputs, index = b[6], b[8]
    n_out = 0
    for g in range(outputs.shape[0]):
        n_out = max(n_out, outputs[g, 0] + 1)
    y = np.empty((u.shape[0], n_out, copies))
    xs = np.empty((outputs.shape[0], 3, copies))
    ups = np.zeros((outputs.shape[0], copies))
    uk = np.empty((u.shape[1], copies))
    yk = np.empty((n_out, copies))
    for c in range(copies):
        _bank_state(b, x, xs, c)
    for k in range(u.shape[0]):
        for i in range(u.shape[1]):
            for c in range(copies):
                uk[i, c] = u[k, i]
        bank_step(b[:7], index[k], uk, xs, ups, k > 0, yk)
        for i in range(n_out):
            for c in range(copies):
                y[k, i, c] = yk[i, c]
    return y


# error_model='numpy': no zero-division checks in the hot loop (every interval is > 0 here).
@numba.njit(cache=True, error_model='numpy')
def _particles(wb, f, w, index, dt_s, t_s, joints, limits, neutral, hb, heads, h_ss, vb,
               oto0, veh_f, veh_w, veh_stats, still_f, thresholds, weights_dt, angular, out):
    """Metrics of P copies of the chain on one trajectory, in lockstep; ``out``
    (P, 15 + 4 H) receives them.

    One pass over the samples, nothing stored per sample. ``wb`` = ``(banks, copies,
    inertial, state)``: the washout of every copy, its own washout position and parameters
    (:func:`~washout_ros.core.washout.washout_step`, the filter's own kernel, from the state
    :func:`~washout_ros.core.washout.washout_initial_state` gives). Per sample: the washout
    step of all copies; per copy the steps of ``platform.limit_run`` (with the rotation of the
    commanded angles, whose sines and cosines also serve the head motion when the limits did
    not cut); then for all copies at once the simulator head motion of
    ``perception.head_motion_kernel`` (``hb``: its block system), each head's vestibular model
    (``vb``) and the metrics.

    ``out``: usage (mean sum |l - l_neutral| of the limited lengths), 12 worst normalised length
    margins of the commanded poses (min side legs 1-6, max side legs 1-6), the largest rate of
    the tilt coordination (``tuning.tilt_rate``: its change between samples over ``t_s``'s
    intervals), the share of samples the limits cut, then per head mse_f, mse_w, corr_f and
    false_f, the share of time with a false cue of specific force on any axis
    (``fidelity.false_cue``, the accumulator's test: against what a platform standing still gives
    at each sample, ``still_f`` (H, N, 3), with the perception ``thresholds`` (3,)). Without
    ``angular``, ``hb`` and ``vb`` hold only the specific-force blocks and mse_w is NaN.
    """
    banks, copies, inertial, wstate = wb
    gravity = copies[2][0, 0]
    n_p = copies[0].shape[0]
    n = f.shape[0]
    n_heads = heads.shape[0]
    h0, lmin, lmax, rmax = limits[0], limits[1], limits[2], limits[3]
    half = 0.5 * (lmax - lmin)
    wscratch = washout_scratch(wstate)
    cs = wscratch[-1]
    o = np.empty((n_p, N_OUT))
    # per particle, across samples
    states = np.empty((n_p, 12))
    for k in range(n_p):
        for j in range(6):
            states[k, j] = 0.0
            states[k, 6 + j] = neutral[j]
    lo = np.full((n_p, 6), np.inf)
    hi = np.full((n_p, 6), -np.inf)
    usage = np.zeros(n_p)
    tilt_prev = np.zeros((n_p, 2))
    tilt_peak = np.zeros(n_p)
    cut = np.zeros(n_p)
    # scratch of the scalar part
    state = np.empty(12)
    cmd = np.empty(6)
    rot = np.empty((3, 3))
    arm = np.empty((6, 3))
    vec = np.empty((6, 3))
    lengths = np.empty(6)
    work = np.empty((7, 6))
    row = np.empty(22)
    # per sample, particles last: head-motion inputs and outputs, rotations, roll/pitch trig
    m_h = 3 * n_heads + 6
    u_h = np.empty((m_h, n_p))
    y_h = np.empty((m_h, n_p))
    rots = np.empty((9, n_p))
    trig = np.empty((4, n_p))
    xs_h = np.empty((hb[7].shape[0], 3, n_p))
    ups_h = np.zeros((hb[7].shape[0], n_p))
    x_h = np.empty(h_ss.shape[0])
    # vestibular model per head
    n_v = 0
    for g in range(vb[7].shape[0]):
        for i in range(vb[7].shape[1]):
            n_v = max(n_v, vb[7][g, i] + 1)
    x_v = np.zeros(max(n_v, oto0.shape[1]))
    u_v = np.empty((6, n_p))
    y_v = np.empty((6, n_p))
    xs_v = np.empty((n_heads, vb[7].shape[0], 3, n_p))
    ups_v = np.zeros((n_heads, vb[7].shape[0], n_p))
    # metrics per head and particle: squared errors, covariance, shifted simulator sums
    sq_f = np.zeros((n_heads, n_p))
    sq_w = np.zeros((n_heads, n_p))
    cov = np.zeros((n_heads, n_p))
    sum_b = np.zeros((n_heads, 3, n_p))
    sum_bb = np.zeros((n_heads, n_p))
    false_f = np.zeros((n_heads, n_p))
    hit = np.empty(n_p)
    for k in range(n):
        dtk = dt_s[k]
        washout_step(banks, index[k], dtk, f, w, k, copies, inertial, wstate, wscratch, k > 0,
                     o)
        inv_span = 1.0 / (t_s[k] - t_s[k - 1]) if k > 0 else 0.0
        for q in range(n_p):
            for i in range(6):
                cmd[i] = o[q, i]
            # the tilt coordination's rate, as tuning.tilt_rate reads it off the output
            for i in range(2):
                tilt_peak[q] = max(tilt_peak[q], abs(o[q, 21 + i] - tilt_prev[q, i]) * inv_span)
            tilt_prev[q, 0], tilt_prev[q, 1] = o[q, 21], o[q, 22]
            # the commanded attitude's cosines and sines, from the washout step
            cr, sr, cp, sp, cy, sy = (cs[q, 0], cs[q, 1], cs[q, 2], cs[q, 3], cs[q, 4],
                                      cs[q, 5])
            _fill_rotation(cr, sr, cp, sp, cy, sy, rot)
            trig[0, q], trig[1, q], trig[2, q], trig[3, q] = cr, sr, cp, sp
            # platform.limit_run's steps, with the rotation already at hand (inputs are
            # finite and intervals positive by construction)
            for j in range(12):
                state[j] = states[q, j]
            _legs_rotated(joints, h0, cmd, rot, arm, vec, lengths, False)
            if limit_passes(lengths, state, dtk, lmin, lmax, rmax, row):
                limit_accept(cmd, lengths, state, row)
            else:
                limit_cut(joints, limits, cmd, dtk, state, rot, arm, vec, lengths, work, row)
                if row[18] < 1.0 or row[19] < 1.0 or row[20] < 1.0:
                    cut[q] += 1.0
                # the head moves with the limited pose, not the commanded one
                cr, sr = math.cos(row[3]), math.sin(row[3])
                cp, sp = math.cos(row[4]), math.sin(row[4])
                cy, sy = math.cos(row[5]), math.sin(row[5])
                _fill_rotation(cr, sr, cp, sp, cy, sy, rot)
                trig[0, q], trig[1, q], trig[2, q], trig[3, q] = cr, sr, cp, sp
            for i in range(3):
                for j in range(3):
                    rots[3 * i + j, q] = rot[i, j]
            for j in range(12):
                states[q, j] = state[j]
            for j in range(6):
                usage[q] += abs(row[6 + j] - neutral[j])
                lo[q, j] = min(lo[q, j], lengths[j])
                hi[q, j] = max(hi[q, j], lengths[j])
            # inputs of the simulator head motion (as perception.head_motion_kernel makes them)
            head_motion_inputs(row, rot, heads, gravity, u_h, q)
            if k == 0:
                # derivative states at the steady state of the first pose
                for i in range(h_ss.shape[0]):
                    acc = 0.0
                    for j in range(m_h):
                        acc += h_ss[i, j] * u_h[j, q]
                    x_h[i] = acc
                _bank_state(hb, x_h, xs_h, q)
        bank_step(hb[:7], hb[8][k], u_h, xs_h, ups_h, k > 0, y_h)
        if angular:
            for q in range(n_p):
                u_v[3, q], u_v[4, q], u_v[5, q] = head_body_rates(
                    trig[0, q], trig[1, q], trig[2, q], trig[3, q], y_h, n_heads, q)
        wk = weights_dt[k]
        for h in range(n_heads):
            for q in range(n_p):
                for i in range(3):
                    u_v[i, q] = head_specific_force(rots[i, q], rots[3 + i, q], rots[6 + i, q],
                                                    y_h, h, n_heads, q, i)
            if k == 0:
                # otoliths where the vehicle occupant's start (perception, *One initial state*)
                for q in range(n_p):
                    for i in range(x_v.shape[0]):
                        x_v[i] = 0.0
                    for i in range(oto0.shape[1]):
                        x_v[i] = oto0[h, i]
                    _bank_state(vb, x_v, xs_v[h], q)
            bank_step(vb[:7], vb[8][k], u_v, xs_v[h], ups_v[h], k > 0, y_v)
            for q in range(n_p):
                hit[q] = 0.0
            for i in range(3):
                va = veh_f[h, k, i]
                ma = veh_stats[h, i]
                # deviations from standing still, for the false-cue test
                dev_a = va - still_f[h, k, i]
                thr = thresholds[i]
                for q in range(n_p):
                    e = va - y_v[i, q]
                    sq_f[h, q] += wk * e * e
                    db = y_v[i, q] - ma
                    cov[h, q] += (va - ma) * db
                    sum_b[h, i, q] += db
                    sum_bb[h, q] += db * db
                    if false_cue_compiled(dev_a, y_v[i, q] - still_f[h, k, i], thr):
                        hit[q] = 1.0
                if angular:
                    vw = veh_w[h, k, i]
                    for q in range(n_p):
                        e = vw - y_v[3 + i, q]
                        sq_w[h, q] += wk * e * e
            for q in range(n_p):
                false_f[h, q] += wk * hit[q]
    for q in range(n_p):
        out[q, 0] = usage[q] / n
        for j in range(6):
            out[q, 1 + j] = (lo[q, j] - lmin) / half
            out[q, 7 + j] = (lmax - hi[q, j]) / half
        out[q, 13] = tilt_peak[q]
        out[q, 14] = cut[q] / n
        for h in range(n_heads):
            var_b = sum_bb[h, q]
            for i in range(3):
                var_b -= sum_b[h, i, q] * sum_b[h, i, q] / n
            den = math.sqrt(veh_stats[h, 3] * max(var_b, 0.0))
            o_h = _N_FIXED + _N_HEAD * h
            out[q, o_h] = sq_f[h, q]
            out[q, o_h + 1] = sq_w[h, q] if angular else np.nan
            out[q, o_h + 2] = cov[h, q] / den if den > 1e-300 else 0.0
            out[q, o_h + 3] = false_f[h, q]


@numba.njit(cache=True, inline='always')
def _chunk(a, lo, hi):
    # rows lo:hi of an array whose last axis is the rows, copied; whole where the rows share
    # one (last axis 1)
    return a.copy() if a.shape[-1] == 1 else a[..., lo:hi].copy()


@numba.njit(cache=True, inline='always')
def _chunk_bank(b, lo, hi):
    return (_chunk(b[0], lo, hi), _chunk(b[1], lo, hi), _chunk(b[2], lo, hi),
            _chunk(b[3], lo, hi), _chunk(b[4], lo, hi), b[5].copy(), b[6].copy())


@numba.njit(cache=True, parallel=True)
def _swarm(deriv, low, rot, trans, copies, inertial, wstate, f, w, index, dt_s, t_s, joints,
           limits, neutral, hb, heads, h_ss, vb, oto0, veh_f, veh_w, veh_stats, still_f,
           thresholds, weights_dt, angular, chunks, out):
    # ``chunks`` lockstep chunks of rows, one per thread (rows lo:hi of ``out``, the washout's
    # banks, copies and state as WashoutFitness.raw_metrics gives them for all rows). Each
    # thread copies its chunk: views of the shared arrays would make the threads contend for
    # their reference counts.
    n = out.shape[0]
    for c in numba.prange(chunks):
        lo, hi = c * n // chunks, (c + 1) * n // chunks
        wb = ((_chunk_bank(deriv, lo, hi), _chunk_bank(low, lo, hi), _chunk_bank(rot, lo, hi),
               _chunk_bank(trans, lo, hi)),
              (copies[0][lo:hi].copy(), copies[1][lo:hi].copy(), copies[2][lo:hi].copy(),
               copies[3][lo:hi].copy()), inertial,
              (_chunk(wstate[0], lo, hi), _chunk(wstate[1], lo, hi), _chunk(wstate[2], lo, hi),
               _chunk(wstate[3], lo, hi), _chunk(wstate[4], lo, hi), _chunk(wstate[5], lo, hi),
               _chunk(wstate[6], lo, hi), _chunk(wstate[7], lo, hi), wstate[8][lo:hi].copy(),
               wstate[9][lo:hi].copy()))
        o = np.empty((hi - lo, out.shape[1]))
        _particles(wb, f, w, index, dt_s, t_s, joints, limits, neutral, hb, heads, h_ss, vb,
                   oto0, veh_f, veh_w, veh_stats, still_f, thresholds, weights_dt, angular, o)
        out[lo:hi] = o


# ---------------------------------------------------------------------------------------------
# Set-up helpers
# ---------------------------------------------------------------------------------------------

def _blocks(system):
    """Connected blocks (states, inputs, outputs) of a system's sparsity pattern."""
    n, m, p = system.n_states, system.n_inputs, system.n_outputs
    parent = list(range(n + m + p))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    def join(a, b):
        parent[find(a)] = find(b)

    for i, j in zip(*np.nonzero(system.A)):
        join(i, j)
    for i, j in zip(*np.nonzero(system.B)):
        join(i, n + j)
    for i, j in zip(*np.nonzero(system.C)):
        join(n + m + i, j)
    for i, j in zip(*np.nonzero(system.D)):
        join(n + m + i, n + j)
    groups = {}
    for a in range(n + m + p):
        groups.setdefault(find(a), []).append(a)
    out = []
    for members in groups.values():
        s = [a for a in members if a < n]
        u = [a - n for a in members if n <= a < n + m]
        y = [a - n - m for a in members if a >= n + m]
        out.append((s, u, y))
    return out


def _block_stacks(system, cache, dt_ns, outputs=None):
    """A system's single-input, single-output blocks as one bank every particle shares:
    ``lti.bank``'s seven entries (the copies' axis 1, for ``lti.bank_step`` on ``b[:7]``),
    then each block's indices into the full state and the sample index (one flat tuple: the
    parallel loop of :func:`_swarm` takes no nested one).

    ``outputs``: keep only the blocks that drive these outputs (default: all). The blocks are
    zero-padded to the largest, so the recursion is that of ``ss_run`` on the full matrices.
    """
    phi, p, q, index = cache.stacks(dt_ns)
    blocks = _blocks(system)
    if outputs is not None:
        blocks = [b for b in blocks if set(b[2]) & set(outputs)]
    if any(len(s) > 3 or len(u) != 1 or len(y) != 1 for s, u, y in blocks):
        raise ConfigError('the fitness kernel needs single-input, single-output blocks of at '
                          'most three states (vestibular model, head motion derivatives)')
    nb = max(len(b[0]) for b in blocks)
    g_count, k_count = len(blocks), phi.shape[0]
    bphi = np.zeros((g_count, k_count, nb, nb, 1))
    bp = np.zeros((g_count, k_count, nb, 1))
    bq = np.zeros((g_count, k_count, nb, 1))
    bc = np.zeros((g_count, 1, nb, 1))
    bd = np.zeros((g_count, 1, 1))
    si = -np.ones((g_count, nb), dtype=np.int64)
    ui = np.empty(g_count, dtype=np.int64)
    yi = np.empty((g_count, 1), dtype=np.int64)
    for g, (s, (u,), (y,)) in enumerate(blocks):
        s_ = np.array(s, int)
        si[g, :len(s)] = s_
        ui[g], yi[g, 0] = u, y
        bphi[g, :, :len(s), :len(s), 0] = phi[:, s_][:, :, s_]
        bp[g, :, :len(s), 0] = p[:, s_, u]
        bq[g, :, :len(s), 0] = q[:, s_, u]
        bc[g, 0, :len(s), 0] = system.C[y, s_]
        bd[g, 0, 0] = system.D[y, u]
    return bphi, bp, bq, bc, bd, ui, yi, si, index


def _steady_map(system):
    """Matrix ``S`` with ``steady_state(u) = S u`` (``-A^-1 B``)."""
    return np.linalg.solve(system.A, -system.B)


@dataclass
class _Trajectory:
    stamps: np.ndarray
    f: np.ndarray
    w: np.ndarray
    reference: object                 # SimulationResult at the common washout position
    arrays: tuple = field(default=())
    common: dict = field(default_factory=dict)
    keys: np.ndarray = None           # the distinct sample intervals, ns
    banks: tuple = None               # the washout's banks at the configured parameters


def reference_metrics(result, names, geometry):
    """Raw metrics from a :class:`~washout_ros.core.chain.SimulationResult` (the slow path).

    Returns a dict: ``usage`` (m), ``margins`` (12,) normalised worst length margins of the
    commanded poses, and per name ``mse_f``, ``mse_w``, ``corr_f`` (the fitness's raw figures)
    and ``false_f`` (the share of time with a false cue of specific force).
    """
    lengths = leg_lengths(geometry, result.commanded_pose)
    half = 0.5 * geometry.stroke_m
    margins = np.concatenate([(lengths.min(0) - geometry.min_length_m) / half,
                              (geometry.max_length_m - lengths.max(0)) / half])
    out = {'usage': result.mean_actuator_usage_m, 'margins': margins}
    for name in names:
        fid = result.fidelity[name]
        out[name] = {'mse_f': fid.mse_specific_force, 'mse_w': fid.mse_angular_velocity,
                     'corr_f': fid.correlation_specific_force,
                     'false_f': fid.false_cue_share_specific_force,
                     'still_f': fid.still_mse_specific_force,
                     'still_w': fid.still_mse_angular_velocity}
    return out


def _stacked(metrics, names):
    """Raw metrics of several positions (a list of :func:`reference_metrics` dicts) as the
    arrays over particles that :func:`combine` takes."""
    raw = {'usage': np.array([m['usage'] for m in metrics]),
           'margins': np.array([m['margins'] for m in metrics])}
    for nm in names:
        raw[nm] = {k: np.array([m[nm][k] for m in metrics])
                   for k in ('mse_f', 'mse_w', 'corr_f', 'false_f')}
    return raw


def combine(raw, common, settings, mode, names, master, stroke_m):
    """Fitness of one trajectory from raw metrics (arrays over particles) and common values.

    ``raw`` and ``common`` hold ``usage`` (n,), ``margins`` (n, 12), and per name ``mse_f``,
    ``mse_w``, ``corr_f`` (n,); ``common`` the same at the common position (scalars).
    Returns ``(F (n,), terms dict)``.
    """
    s = settings
    usage_ref = common['usage'] if common['usage'] > 0.0 else stroke_m
    u_term = np.asarray(raw['usage']) / usage_ref

    def mse(d):
        # mse_w is not computed (NaN) by the swarm kernel when its weight is 0
        if s.angular_weight == 0.0:
            return np.asarray(d['mse_f'])
        return np.asarray(d['mse_f']) + s.angular_weight * np.asarray(d['mse_w'])

    def m_ref(c):
        # what the MSE term is relative to: the common position (the paper's normalisation),
        # or the platform standing still (mse_reference 'still': the ratio users feel)
        if s.mse_reference == 'common':
            return mse(c)
        return mse({'mse_f': c['still_f'], 'mse_w': c['still_w']})

    def r_ratio(d, c):
        # the tangent of the paper's 1/r at r = 1, in [1, 3] (module docstring)
        return (2.0 - np.asarray(d['corr_f'])) / (2.0 - float(c['corr_f']))

    def ratio(a, b):
        return a / b if b > 0.0 else np.where(a > 0.0, a / 1e-300, 1.0)

    margins = np.atleast_2d(raw['margins'])
    inside = np.all(margins > 0.0, axis=1)
    safe = np.where(margins > 0.0, margins, 1.0)
    barrier = np.where(inside, s.penalty_actuator * np.sum(1.0 / safe - 1.0, axis=1),
                       s.penalty_infeasible * (1.0 + np.sum(np.maximum(-margins, 0.0),
                                                            axis=1)))
    if mode == 'single':
        r_term = r_ratio(raw[master], common[master])
        m_term = ratio(mse(raw[master]), m_ref(common[master]))
        total = (s.weight_usage * u_term + s.weight_correlation * r_term
                 + s.weight_mse * m_term + barrier)
        return total, {'usage': u_term, 'correlation': r_term, 'mse': m_term,
                       'barrier': barrier}
    r_term = np.mean([r_ratio(raw[nm], common[nm]) for nm in names], axis=0)
    m_term = ratio(mse(raw[master]), m_ref(common[master]))
    sens = np.zeros_like(u_term)
    feasible = np.ones_like(u_term, dtype=bool)
    violation = np.zeros_like(u_term)
    for nm in names:
        q = s.q_master if nm == master else s.q_other
        ref = mse(common[nm])
        sp = 1.0 - q * ratio(mse(raw[nm]), ref)
        ok = sp > 0.0
        feasible &= ok
        violation += np.maximum(-sp, 0.0)
        sens += np.where(ok, 1.0 / np.where(ok, sp, 1.0) - 1.0 / (1.0 - q), 0.0)
    sens_barrier = np.where(feasible, s.penalty_sensation * sens,
                            s.penalty_infeasible * (1.0 + violation))
    total = (s.weight_usage * u_term + s.weight_correlation * r_term + s.weight_mse * m_term
             + barrier + sens_barrier)
    return total, {'usage': u_term, 'correlation': r_term, 'mse': m_term, 'barrier': barrier,
                   'sensation_barrier': sens_barrier}


# ---------------------------------------------------------------------------------------------
# The fitness
# ---------------------------------------------------------------------------------------------

class WashoutFitness:
    """Vectorised fitness of washout positions (module docstring: terms, weights, decisions).

    Parameters
    ----------
    config : SimulatorConfig
    trajectories : sequence of (t, specific_force, angular_velocity)
        One or more vehicle motions at the CG: t (N,) s or int64 ns, (N, 3) m/s^2, (N, 3) rad/s.
        A single tuple is accepted too.
    mode : {'single', 'multi'}
    task : {'drive', 'command', 'fire'}
        Names the master crew member (``config.master(task)``).
    occupant : str or sequence of str, optional
        Single mode: whose perception counts (default the task's master). Multi mode: the crew
        that counts (default all occupants); it must include the task's master.
    aggregate : {'sum', 'worst'}
        Over trajectories.
    settings : FitnessSettings, optional
        Weights and penalties (default: :class:`FitnessSettings` defaults).
    **weights
        Overrides of ``settings`` fields (``weight_usage=2.0``, ``q_master=0.9``, ...).

    Attributes
    ----------
    master : str
    names : tuple of str
        Occupants whose perception is evaluated (master first).
    lower, upper : (3,) search box, m
    common_position_m : (3,) the platform centre in vehicle coordinates
    evaluations : int
        Rows evaluated so far.
    """

    def __init__(self, config, trajectories, mode='single', task='drive', occupant=None,
                 aggregate='sum', settings=None, **weights):
        if mode not in MODES:
            raise ConfigError(f'mode {mode!r}: choose one of {", ".join(MODES)}')
        if aggregate not in AGGREGATES:
            raise ConfigError(f'aggregate {aggregate!r}: choose one of {", ".join(AGGREGATES)}')
        s = settings if settings is not None else FitnessSettings()
        if weights:
            unknown = sorted(set(weights) - {f.name for f in fields(FitnessSettings)})
            if unknown:
                raise ConfigError(f'unknown fitness setting(s) {", ".join(unknown)}')
            s = s.replace(**weights)
        self.settings = s
        self.config = config
        self.mode = mode
        self.task = task
        self.aggregate = aggregate
        self.master = config.master(task)
        all_names = [o.name for o in config.occupants]
        if mode == 'single':
            name = self.master if occupant is None else occupant
            if not isinstance(name, str):
                raise ConfigError('single mode takes one occupant name, e.g. occupant="driver"')
            config.occupant(name)
            self.master = name
            self.names = (name,)
        else:
            crew = all_names if occupant is None else (
                [occupant] if isinstance(occupant, str) else list(occupant))
            for nm in crew:
                config.occupant(nm)
            if self.master not in crew:
                raise ConfigError(f'the occupant list {crew} lacks the master crew member '
                                  f'{self.master!r} of task {task!r}: add it, or choose the '
                                  'task whose master is in the list')
            self.names = (self.master,) + tuple(nm for nm in crew if nm != self.master)
        self.common_position_m = config.common_washout_position_m
        self.lower, self.upper = s.box(config)
        if isinstance(trajectories, tuple) and len(trajectories) == 3 and \
                np.ndim(trajectories[0]) == 1:
            trajectories = [trajectories]
        trajectories = list(trajectories)
        if not trajectories:
            raise InputError('give at least one trajectory (t, specific_force, '
                             'angular_velocity)')
        self._prepare_constants()
        self.trajectories = [self._prepare(i, *tr) for i, tr in enumerate(trajectories)]
        self.evaluations = 0

    # -- set-up --------------------------------------------------------------------------

    def _min_duration_s(self):
        p = self.config.washout
        rates = np.concatenate([p.translation_break_rad_s, p.translation_cutoff_rad_s,
                                p.tilt_cutoff_rad_s, p.rotation_cutoff_rad_s])
        return 1.0 / float(np.min(rates))

    def _prepare_constants(self):
        c = self.config
        p = c.washout
        self._angular = self.settings.angular_weight > 0.0
        # the washout's own design at the configured parameters (WashoutFilter._build's)
        self._base_table = parameter_table(p)
        self._base_steady = washout_steady(p, self._base_table)
        self._rows = {}
        self._heads = np.ascontiguousarray([c.occupant(nm).head_position_m
                                            for nm in self.names])
        self._head_system = simulator_head_motion_system(len(self.names),
                                                         p.angular_acceleration_cutoff_hz)
        self._head_cache = DiscretizationCache(self._head_system)
        self._head_ss = np.ascontiguousarray(_steady_map(self._head_system))
        vest = VestibularModel()
        self._vest_system = vest.system
        self._vest_cache = vest._filter.cache
        self._otolith = vest.otolith
        g = c.platform
        self._joints = g._joints
        self._limits = g._limits
        self._neutral = np.ascontiguousarray(g.neutral_lengths_m, dtype=float)

    def _prepare(self, i, t, f, w):
        p = self.config.washout
        stamps, f, w = check_signals(t, f, w, min_samples=2)
        duration = (stamps[-1] - stamps[0]) * 1e-9
        need = self._min_duration_s()
        if stamps.size < 10 or duration < need:
            raise InputError(f'trajectory {i} is too short for the filters: {stamps.size} '
                             f'samples over {duration:.3g} s; give at least 10 samples and '
                             f'{need:.3g} s (the slowest washout time constant)')
        ref = simulate(self.config, stamps, f, w, self.common_position_m)
        if self.config.method != 'classical':
            # the swarm kernel mirrors the classical filter; other methods run the chain
            return _Trajectory(stamps, f, w, ref, None,
                               reference_metrics(ref, self.names, self.config.platform))
        dt_ns = block_intervals(stamps, None)
        dt_s = dt_ns * 1e-9
        # the washout's banks for this trajectory's intervals (WashoutFilter.run's)
        keys, index = np.unique(dt_ns, return_inverse=True)
        banks = washout_banks(p, self._base_table, keys, pose_only=True)
        # Without an angular term (angular_weight 0, the default) the simulator's body rates and
        # semicircular canals feed nothing: their blocks are left out (a third of the work).
        n_h = len(self.names)
        # the head accelerations and the lagged gravity feed the otoliths; the angle rates only
        # the canals
        hb = _block_stacks(self._head_system, self._head_cache, dt_ns,
                           None if self._angular else
                           list(range(3 * n_h)) + list(range(3 * n_h + 3, 3 * n_h + 6)))
        dv = dt_ns.copy()
        dv[0] = dv[1]
        vest = _block_stacks(self._vest_system, self._vest_cache, dv,
                             None if self._angular else range(3))
        veh_f = np.ascontiguousarray([ref.perceived[nm][0] for nm in self.names])
        # the simulator's otoliths start where the vehicle's do (Perception.run, through
        # VestibularModel.reset's steady state)
        oto0 = np.ascontiguousarray([self._otolith.steady_state(ref.head[nm][0][0])
                                     for nm in self.names])
        veh_w = np.ascontiguousarray([ref.perceived[nm][1] for nm in self.names])
        mean_f = veh_f.mean(axis=1)
        var_f = ((veh_f - mean_f[:, None, :]) ** 2).sum(axis=(1, 2))
        veh_stats = np.ascontiguousarray(np.column_stack([mean_f, var_f]))
        still_f = np.ascontiguousarray([ref.still[nm][0] for nm in self.names])
        weights_dt = dt_s.copy()
        weights_dt[0] = 0.0
        weights_dt /= weights_dt.sum()
        arrays = (f, w, index.astype(np.int64).reshape(-1), np.ascontiguousarray(dt_s),
                  np.ascontiguousarray((stamps - stamps[0]) * 1e-9), self._joints, self._limits,
                  self._neutral, hb, self._heads, self._head_ss, vest, oto0, veh_f,
                  veh_w, veh_stats, still_f,
                  np.ascontiguousarray(PERCEPTION_THRESHOLDS[:3], dtype=float), weights_dt,
                  self._angular)
        common = reference_metrics(ref, self.names, self.config.platform)
        return _Trajectory(stamps, f, w, ref, arrays, common, keys, banks)

    # -- evaluation ----------------------------------------------------------------------

    def _check_positions(self, X):
        try:
            X = np.array(X, dtype=float)
        except (TypeError, ValueError):
            raise InputError('washout positions must be numbers, shape (n, 3) metres') from None
        single = X.ndim == 1
        X = np.atleast_2d(X)
        if X.ndim != 2 or X.shape[1] != 3:
            raise InputError(f'washout positions must have shape (n, 3), got {X.shape}')
        if not np.all(np.isfinite(X)):
            raise InputError('washout positions must be finite')
        return np.ascontiguousarray(X), single

    def _configured(self, n):
        """``(table, steady)`` of ``n`` rows of the configured filter (kept per ``n``: the
        swarm's size changes seldom)."""
        got = self._rows.get(n)
        if got is None:
            if len(self._rows) > 16:
                self._rows.clear()
            s_d, s_l, s_r, s_t = self._base_steady
            got = ({k: np.repeat(v, n, axis=0) for k, v in self._base_table.items()},
                   (s_d, np.repeat(s_l, n, axis=-1), s_r, np.repeat(s_t, n, axis=-1)))
            self._rows[n] = got
        return got

    def raw_metrics(self, X, trajectory=0, table=None):
        """Raw metrics of positions ``X`` (n, 3) on one trajectory (see :func:`combine`), and
        each row's ``tilt_rate`` (rad/s, :func:`~washout_ros.core.tuning.tilt_rate`) and
        ``limited_share``.

        ``table``: each row's own washout parameters (``{field: (n, axes)}`` of
        :data:`~washout_ros.core.washout.TABLE_FIELDS`,
        :func:`~washout_ros.core.washout.parameter_table`); default the configured ones.
        ``mse_w`` is NaN unless ``settings.angular_weight`` > 0 (it is not computed then).
        """
        X, _ = self._check_positions(X)
        tr = self.trajectories[trajectory]
        if tr.arrays is None:
            if table is not None:
                raise ConfigError('per-row washout parameters need the classical method')
            return self._chain_metrics(X, tr)
        n = X.shape[0]
        p = self.config.washout
        if table is None:
            # the configured filter: its banks are every row's (lti.bank's shared copies); the
            # derivative and the rotational channel, one for all rows, keep their one state
            table, steady = self._configured(n)
            banks = tr.banks
        else:
            banks = washout_banks(p, table, tr.keys, pose_only=True)
            steady = washout_steady(p, table)
        copies = washout_copies(p, table, X, self.common_position_m)
        wstate = washout_initial_state(steady, copies, tr.f[0], tr.w[0])
        out = np.empty((n, _N_FIXED + _N_HEAD * len(self.names)))
        # one chunk of rows per thread (numba.get_num_threads in the kernel would keep it from
        # numba's cache)
        _swarm(*banks, copies, p.gravity_mode == 'reid_nahon', wstate, *tr.arrays,
               max(1, min(n, numba.get_num_threads())), out)
        raw = {'usage': out[:, 0], 'margins': out[:, 1:13], 'tilt_rate': out[:, 13],
               'limited_share': out[:, 14]}
        for h, nm in enumerate(self.names):
            o = _N_FIXED + _N_HEAD * h
            raw[nm] = {'mse_f': out[:, o], 'mse_w': out[:, o + 1], 'corr_f': out[:, o + 2],
                       'false_f': out[:, o + 3]}
        return raw

    def _chain_metrics(self, X, tr):
        """Raw metrics by one :func:`~washout_ros.core.chain.simulate` per position: the path
        of the cueing methods the swarm kernel does not mirror (``method: mpc``; slow)."""
        return _stacked([reference_metrics(simulate(self.config, tr.stamps, tr.f, tr.w, x),
                                           self.names, self.config.platform) for x in X],
                        self.names)

    def terms(self, X, trajectory=0):
        """``(F, terms)`` of one trajectory: the normalised terms, arrays (n,)."""
        raw = self.raw_metrics(X, trajectory)
        return combine(raw, self.trajectories[trajectory].common, self.settings, self.mode,
                       self.names, self.master, self.config.platform.stroke_m)

    def __call__(self, X):
        """Fitness (n,) of washout positions ``X`` (n, 3), m, vehicle frame from the CG."""
        X, single = self._check_positions(X)
        values = np.stack([self.terms(X, i)[0] for i in range(len(self.trajectories))])
        self.evaluations += X.shape[0]
        f = values.sum(axis=0) if self.aggregate == 'sum' else values.max(axis=0)
        return f[0] if single else f

    def reference(self, x):
        """Fitness of one position by :func:`~washout_ros.core.chain.simulate` (slow path)."""
        x = np.asarray(x, dtype=float).reshape(3)
        return self.fitness_of_results([simulate(self.config, tr.stamps, tr.f, tr.w, x)
                                        for tr in self.trajectories])

    def fitness_of_results(self, results):
        """Fitness from one chain result per trajectory, computed elsewhere.

        Each result needs ``commanded_pose`` (N, 6), ``mean_actuator_usage_m`` and
        ``fidelity`` (name -> :class:`~washout_ros.core.fidelity.Fidelity`), as a
        :class:`~washout_ros.core.chain.SimulationResult` has (:func:`reference_metrics`).
        """
        values = []
        for tr, res in zip(self.trajectories, results, strict=True):
            raw = _stacked([reference_metrics(res, self.names, self.config.platform)],
                           self.names)
            values.append(combine(raw, tr.common, self.settings, self.mode, self.names,
                                  self.master, self.config.platform.stroke_m)[0][0])
        return float(np.sum(values) if self.aggregate == 'sum' else np.max(values))

    def common_fitness(self):
        """Fitness at the common washout position (the platform centre)."""
        return float(self(self.common_position_m[None])[0])
