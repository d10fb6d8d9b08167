"""Particle swarm minimisers over a box: basic PSO (eq. 14) and adaptive chaos PSO (section 5).

Generic: :func:`minimize` searches ``D`` box-bounded variables for the minimum of a vectorised
fitness ``fitness(X) -> f`` with ``X`` of shape (n, D) and ``f`` of shape (n,); lower is better,
``+inf`` marks an infeasible point and NaN is read as ``+inf``. The module knows nothing of
washout; the washout position models (eqs. 9-13) hand it a 3-D box in metres.

Methods
-------
``'pso'``
    Eq. 14, global-best topology, inertia decreasing linearly from 0.9 to 0.4 over the run
    (Shi & Eberhart 1999, "Empirical study of particle swarm optimization", CEC; the inertia
    weight itself is Shi & Eberhart 1998, "A modified particle swarm optimizer", ICEC) and
    ``c1 = c2 = 2.0``.
``'acpso-paper'``
    The paper's ACPSO as printed (steps 1-6 of section 5.2), with only the repairs it cannot
    run without; see :class:`_PaperACPSO`.
``'acpso'`` (default)
    For what it is: PSO with the paper's fitness-adaptive inertia (eq. 15) plus an
    evolution-strategy local search around the best point, a (1+1)-ES with Rechenberg's 1/5
    success rule, a rank-one covariance update and mirrored sampling, and coordinate moves to
    leave a basin; the paper's logistic map (eq. 17) is only its source of random numbers.
    The name stays for the configurations that use it; the paper's ACPSO as printed is
    ``'acpso-paper'``. See :class:`_ACPSO`. The
    choices are measured in ``bench/optimisers_synthetic.py`` (3-D, 1,500 evaluations). On
    its seeds 0-29, not used to choose them, it ended in the best basin (within 1e-3) in 29/30
    Rastrigin runs, 29/30 Rosenbrock runs and 30/30 on each of two rippled bowls (the previous
    default: 22/30, 27/30, 30/30, 30/30); differential evolution (scipy, 30 members) in 16/30,
    28/30, 30/30 and 9/30 (optimum on a face). The one Rastrigin and one Rosenbrock failure
    fall on seeds 0-9, so the benchmark's 10-seed target is not met (9/10, 9/10).

Common to all methods
---------------------
* Swarm size ``10 + floor(2 sqrt(D))`` unless given (Standard PSO 2007, Clerc et al.).
* Velocity clamp ``|v_d| <= v_max_frac * (upper_d - lower_d)`` with ``v_max_frac = 0.2``
  (Eberhart & Shi 2000, "Comparing inertia weights and constriction factors", CEC: clamp to a
  fraction of the dynamic range).
* Box confinement by "absorbing walls" (Robinson & Rahmat-Samii 2004, IEEE Trans. Antennas
  Propag. 52(2), 397-407): a coordinate that leaves the box is clipped to the wall and its
  velocity component set to zero, so the fitness is only ever called inside the box. Chaos
  search points are clipped to the box as well.
* Initial positions uniform in the box, initial velocities uniform in ``[-v_max, v_max]``.
* Personal bests are replaced only by strictly better values (``<``, minimisation).
* The evaluation budget is exact: the fitness never sees more rows than remain; a batch is
  evaluated in part when the budget ends inside it (the rest count as unevaluated, ``+inf``).
* The result is the best point ever evaluated.
* Randomness comes from one ``numpy.random.Generator``; a seed reproduces a run exactly.
"""

from dataclasses import dataclass, field, replace
import math
import numbers

import numpy as np

from washout_ros.core.errors import ConfigError, InputError

__all__ = [
    'METHODS', 'OptimizeResult', 'minimize', 'adaptive_inertia', 'logistic_map',
    'linear_inertia', 'default_swarm_size', 'Settled', 'settle', 'keep_if_not_better',
]

METHODS = ('acpso', 'acpso-paper', 'pso')

# Keep logistic-map states away from 0 and 1: in floating point the orbit through 0.5 -> 1 -> 0
# (or an exact 0/1) stops forever, and the chaos search would then sample one point.
_Z_EPS = 1e-9

# Chaotic local search step-size rule: target share of successful rounds (1/5 rule) and the
# smoothing of the observed share.
_TARGET_SUCCESS = 0.2
_SUCCESS_SMOOTHING = 0.3
# Budget allocation of the default ACPSO: local search rounds kept per iteration once it has
# converged, the step it restarts from when the coordinate search finds a better basin, and
# the run fraction after which all rounds refine again (a basin found later could not be
# refined in time anyway).
_STALL_ROUNDS = 2
_RESTART_SIGMA = 0.01
_POLISH_FROM = 0.9

_COMMON_OPTIONS = {'c1': 2.0, 'c2': 2.0, 'v_max_frac': 0.2}
_DEFAULT_OPTIONS = {
    'pso': {**_COMMON_OPTIONS, 'w_start': 0.9, 'w_end': 0.4},
    'acpso-paper': {**_COMMON_OPTIONS, 'w_min': 0.4, 'w_max': 0.9, 'chaos_fraction': 0.3,
                    'chaos_steps': 5, 'chaos_radius': 0.1},
    'acpso': {**_COMMON_OPTIONS, 'c2': 1.0, 'w_min': 0.4, 'w_max': 0.9, 'coord_steps': 5,
              'coord_radius': 0.3, 'coord_radius_min': 0.05, 'chaos_steps': 2,
              'chaos_rounds': 25, 'sigma_start': 0.1, 'cov_rate': 0.2, 'stall_sigma': 1e-4},
}


@dataclass
class OptimizeResult:
    """Outcome of :func:`minimize`.

    Attributes
    ----------
    x : ndarray, shape (D,)
        Best position ever evaluated (units of the bounds).
    fun : float
        Fitness at ``x``.
    nfev : int
        Rows passed to the fitness (never more than ``max_evals``).
    nit : int
        Completed iterations after the initial swarm.
    history_best : ndarray, shape (nit + 1,)
        Best fitness so far after the initial swarm (index 0) and after each iteration;
        non-increasing.
    history_mean : ndarray, shape (nit + 1,)
        Mean fitness of the swarm's current positions, over the finite values (NaN if none).
    message : str
        Why the run stopped.
    method : str
    seed : int or None
        Seed that reproduces the run (drawn from OS entropy when none was given; ``None`` when
        a ``numpy.random.Generator`` was passed).
    options : dict
        Method parameters in effect (defaults merged with the caller's).
    """

    x: np.ndarray
    fun: float
    nfev: int
    nit: int
    history_best: np.ndarray
    history_mean: np.ndarray
    message: str
    method: str
    seed: int | None
    options: dict = field(default_factory=dict)


def logistic_map(z0, steps=1):
    """Iterate the logistic map at full chaos, eq. 17: ``z <- 4 z (1 - z)``.

    Parameters
    ----------
    z0 : array_like, any shape
        Start values in [0, 1].
    steps : int
        Number of iterates.

    Returns
    -------
    ndarray, shape (steps,) + z0.shape
        ``z_1 ... z_steps`` (``z0`` itself is not included).
    """
    z = np.asarray(z0, dtype=float)
    out = np.empty((int(steps),) + z.shape)
    for k in range(int(steps)):
        z = 4.0 * z * (1.0 - z)
        out[k] = z
    return out


def linear_inertia(progress, w_start=0.9, w_end=0.4):
    """Linearly decreasing inertia weight (Shi & Eberhart 1999) at run fraction ``progress``."""
    p = min(max(float(progress), 0.0), 1.0)
    return w_start - (w_start - w_end) * p


def adaptive_inertia(f, w_min=0.4, w_max=0.9, w_prev=None, literal=False):
    """Per-particle inertia weight from the swarm's fitness values, eqs. 15-16.

    With ``f_avg`` the mean and ``f_min`` the minimum of ``f`` and
    ``rho_i = |(f_i - f_min) / (f_avg - f_min)|``:

    .. math::

        \\omega_i = \\omega_{min} + (\\omega_{max} - \\omega_{min})\\,\\rho_i
        \\quad (f_i \\le f_{avg},\\ \\text{eq. 15})

    and for :math:`f_i > f_{avg}` either eq. 16 as printed (``literal=True``),
    :math:`\\omega_i = \\omega_i^{prev} + (\\omega_{max} - \\omega_{min})\\rho_i`, which
    accumulates and can exceed ``w_max`` (``rho_i > 1`` there), or (``literal=False``) eq. 15
    continued and clamped, :math:`\\omega_i = \\omega_{max}`: eq. 15 already reaches
    ``w_max`` at ``f_i = f_avg``, and worse particles get the largest inertia. That is the
    adaptive inertia weight factor of Liu et al. (2005, "Improved particle swarm optimization
    combined with chaos", Chaos Solitons Fractals 25, 1261-1271), from which eqs. 15-16 appear
    to derive.

    Repairs (both rules): ``+inf`` (infeasible) values are replaced by the largest finite value,
    so they count as the worst particles; when ``f_avg == f_min`` (all values equal, a plateau
    or an all-infeasible swarm) ``rho`` is taken as 1, i.e. ``w_max``: the swarm cannot tell
    its particles apart and should keep exploring.

    Parameters
    ----------
    f : array_like, shape (n,)
        Current fitness of each particle (``+inf`` allowed).
    w_min, w_max : float
    w_prev : array_like, shape (n,), optional
        Previous inertia of each particle; required when ``literal=True``.
    literal : bool

    Returns
    -------
    ndarray, shape (n,)
    """
    f = np.array(f, dtype=float, ndmin=1)
    finite = np.isfinite(f)
    if finite.any():
        f[~finite] = f[finite].max()
    else:
        f[:] = 0.0
    f_min = f.min()
    f_avg = f.mean()
    spread = f_avg - f_min
    if spread > 0.0:
        rho = np.abs((f - f_min) / spread)
    else:
        rho = np.ones_like(f)
    better = f <= f_avg
    w = w_min + (w_max - w_min) * rho
    if literal:
        if w_prev is None:
            raise ConfigError('adaptive_inertia(literal=True) needs w_prev, the previous inertia '
                              'of each particle')
        w_prev = np.broadcast_to(np.asarray(w_prev, dtype=float), f.shape)
        return np.where(better, w, w_prev + (w_max - w_min) * rho)
    return np.where(better, np.minimum(w, w_max), w_max)


class _Budget:
    """Counting, validating front of the user's fitness; tracks the best point ever seen."""

    def __init__(self, fitness, max_evals):
        self.fitness = fitness
        self.max_evals = max_evals
        self.nfev = 0
        self.best_x = None
        self.best_f = math.inf

    @property
    def remaining(self):
        return math.inf if self.max_evals is None else self.max_evals - self.nfev

    @property
    def exhausted(self):
        return self.remaining <= 0

    def __call__(self, positions):
        """Fitness of each row; rows beyond the budget are not evaluated and read ``+inf``."""
        n = positions.shape[0]
        k = int(min(n, self.remaining))
        f = np.full(n, math.inf)
        if k <= 0:
            return f
        rows = positions[:k]
        # A copy, so a fitness that writes into its argument cannot move the swarm.
        raw = self.fitness(np.array(rows, dtype=float))
        try:
            out = np.asarray(raw, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f'fitness must return numbers, one per row; converting its output '
                             f'failed: {exc}') from exc
        if out.shape != (k,):
            raise InputError(f'fitness(X) with X of shape {rows.shape} must return shape ({k},), '
                             f'got {out.shape}: return one value per row (ravel a column)')
        self.nfev += k
        out = np.where(np.isnan(out), math.inf, out)
        if np.any(out == -math.inf):
            raise InputError('fitness returned -inf: return finite values, or +inf for '
                             'infeasible points')
        f[:k] = out
        i = int(np.argmin(out))
        if out[i] < self.best_f or self.best_x is None:
            self.best_f = float(out[i])
            self.best_x = rows[i].copy()
        return f


class _Swarm:
    """State and moves shared by all methods: eq. 14, velocity clamp, absorbing walls."""

    def __init__(self, budget, lower, upper, n, rng, opts, max_iter):
        self.budget = budget
        self.lower = lower
        self.upper = upper
        self.width = upper - lower
        self.n = n
        self.dim = lower.size
        self.rng = rng
        self.opts = opts
        self.max_iter = max_iter
        self.v_max = opts['v_max_frac'] * self.width

    def progress(self, k):
        """Fraction of the run done at the start of iteration ``k`` (iterations or budget)."""
        p = (k - 1) / self.max_iter
        if self.budget.max_evals is not None:
            p = max(p, self.budget.nfev / self.budget.max_evals)
        return min(max(p, 0.0), 1.0)

    def random_positions(self, m):
        return self.lower + self.rng.random((m, self.dim)) * self.width

    def random_velocities(self, m):
        return (2.0 * self.rng.random((m, self.dim)) - 1.0) * self.v_max

    def initialise(self):
        self.x = self.random_positions(self.n)
        self.v = self.random_velocities(self.n)
        self.f = self.budget(self.x)
        self.pbest_x = self.x.copy()
        self.pbest_f = self.f.copy()
        self.update_gbest()

    def update_gbest(self):
        i = int(np.argmin(self.pbest_f))
        self.g = i
        self.gbest_x = self.pbest_x[i].copy()
        self.gbest_f = float(self.pbest_f[i])

    def move(self, w):
        """Eq. 14 with inertia ``w`` (scalar or (n,)), clamp, then confine to the box."""
        w = np.broadcast_to(np.asarray(w, dtype=float), (self.n,))[:, None]
        r1 = self.rng.random((self.n, self.dim))
        r2 = self.rng.random((self.n, self.dim))
        v = (w * self.v + self.opts['c1'] * r1 * (self.pbest_x - self.x)
             + self.opts['c2'] * r2 * (self.gbest_x - self.x))
        v = np.clip(v, -self.v_max, self.v_max)
        x = self.x + v
        outside = (x < self.lower) | (x > self.upper)
        self.x = np.clip(x, self.lower, self.upper)
        self.v = np.where(outside, 0.0, v)

    def update_pbest(self, idx=None):
        """Strictly better current values replace personal bests (step 5, repaired to ``<``)."""
        idx = np.arange(self.n) if idx is None else idx
        better = self.f[idx] < self.pbest_f[idx]
        sel = idx[better]
        self.pbest_x[sel] = self.x[sel]
        self.pbest_f[sel] = self.f[sel]
        return sel

    def chaos_seed(self, m):
        """Random start values of ``m`` chaotic orbits, one per dimension, inside (0, 1)."""
        return self.rng.uniform(0.05, 0.95, (m, self.dim))

    def orbit(self, z, steps):
        """``steps`` logistic-map iterates of the orbits ``z`` and their continuation.

        Orbits that floating point has pinned to (or next to) 0 or 1 are re-seeded at random.
        Returns ``(zs, z_last)`` of shapes ``(steps,) + z.shape`` and ``z.shape``.
        """
        zs = logistic_map(z, steps)
        stuck = (zs[-1] < _Z_EPS) | (zs[-1] > 1.0 - _Z_EPS)
        return zs, np.where(stuck, self.rng.uniform(0.05, 0.95, z.shape), zs[-1])

    def chaos_points(self, centres, z, radius, steps):
        """Chaos search candidates around ``centres`` and the orbits' new states.

        Each centre ``c`` (shape (D,)) gets ``steps`` points ``c + radius * (2 z_k - 1) * width``
        from successive logistic-map iterates ``z_k`` (eq. 17) of its own orbit, clipped to the
        box. ``radius`` is a fraction of the box width (scalar or (m,)).

        Returns ``(candidates, z_last)``, shapes (m, steps, D) and (m, D).
        """
        zs, z_last = self.orbit(z, steps)  # (steps, m, D), (m, D)
        radius = np.asarray(radius, dtype=float).reshape(-1, 1, 1)
        offsets = radius * (2.0 * np.transpose(zs, (1, 0, 2)) - 1.0) * self.width
        cand = np.clip(centres[:, None, :] + offsets, self.lower, self.upper)
        return cand, z_last

    def current_mean(self):
        finite = np.isfinite(self.f)
        return float(self.f[finite].mean()) if finite.any() else math.nan


class _PSO(_Swarm):
    """Eq. 14, global-best topology, inertia 0.9 -> 0.4 linearly over the run."""

    def iterate(self, k):
        self.move(linear_inertia(self.progress(k), self.opts['w_start'], self.opts['w_end']))
        self.f = self.budget(self.x)
        self.update_pbest()
        self.update_gbest()


class _PaperACPSO(_Swarm):
    """ACPSO as printed in section 5.2, with the unavoidable repairs.

    One iteration:

    1. (step 2) each particle's inertia from its current fitness by eq. 15 (``f_i <= f_avg``) or
       eq. 16 as printed (``f_i > f_avg``: added to the particle's previous inertia, so it can
       climb above ``w_max``; kept literally, only the velocity clamp bounds the damage). Inertia
       starts at ``w_max``. Repair: ``f_avg == f_min`` and ``+inf`` are guarded as in
       :func:`adaptive_inertia`. Then eq. 14.
    2. (step 3) evaluate every particle.
    3. (step 4) rank by that fitness. The best ``ceil(0.3 n)`` particles each run a chaos search:
       ``chaos_steps`` successive points of their own logistic-map orbit (eq. 17, one orbit per
       particle and dimension, continued across iterations), mapped to
       ``x_i + chaos_radius * (2 z - 1) * width`` (a box of +-``chaos_radius`` = +-10 % of the
       width around the particle; the paper gives no mapping) and clipped; the best point
       replaces the particle if it is strictly better. The other particles are regenerated
       uniformly in the box (new random velocity, inertia index kept) and evaluated, so that
       step 5 and the next inertia see their fitness.
    4. (step 5) personal bests: the paper's ``if F_i > pbest then pbest = F_i`` keeps the worse
       value for a minimisation; repaired to ``<``. Global best = best personal best.

    Cost per iteration: ``n + ceil(0.3 n) * chaos_steps + (n - ceil(0.3 n))`` evaluations.
    """

    def initialise(self):
        super().initialise()
        self.w = np.full(self.n, self.opts['w_max'])
        self.z = self.chaos_seed(self.n)

    def iterate(self, k):
        o = self.opts
        self.w = adaptive_inertia(self.f, o['w_min'], o['w_max'], self.w, literal=True)
        self.move(self.w)
        self.f = self.budget(self.x)
        if not self.budget.exhausted:
            m = max(1, math.ceil(o['chaos_fraction'] * self.n))
            order = np.argsort(self.f, kind='stable')
            top, rest = order[:m], order[m:]
            cand, self.z[top] = self.chaos_points(self.x[top], self.z[top], o['chaos_radius'],
                                                  o['chaos_steps'])
            steps = cand.shape[1]
            fc = self.budget(cand.reshape(-1, self.dim)).reshape(m, steps)
            j = np.argmin(fc, axis=1)
            fbest = fc[np.arange(m), j]
            improved = fbest < self.f[top]
            self.x[top[improved]] = cand[np.arange(m), j][improved]
            self.f[top[improved]] = fbest[improved]
            if rest.size and not self.budget.exhausted:
                self.x[rest] = self.random_positions(rest.size)
                self.v[rest] = self.random_velocities(rest.size)
                self.f[rest] = self.budget(self.x[rest])
        self.update_pbest()
        self.update_gbest()


class _ACPSO(_Swarm):
    """The default: PSO with eq. 15's inertia plus an evolution-strategy local search.

    Not the paper's ACPSO (that is :class:`_PaperACPSO`): the chaos of eq. 17 only supplies the
    random numbers of a (1+1)-ES local search and of coordinate moves.

    One iteration:

    1. each particle's inertia from its current fitness by eq. 15, and ``w_max`` above the swarm
       average (eq. 16 read as eq. 15 continued and clamped to ``[w_min, w_max]``, the adaptive
       inertia weight of Liu et al. 2005); eq. 14 with ``c1 = 2.0`` and a weaker social pull
       ``c2 = 1.0`` (the swarm collapses onto one basin more slowly: plain PSO reached the best
       Rastrigin basin in 21/30 runs instead of 15/30 with ``c2 = 2``); evaluate; personal
       bests.
    2. the chaos search works on the best point known, ``m``, which follows the swarm's global
       best whenever the swarm beats it. Both forms are driven by logistic-map orbits (eq. 17)
       that continue across iterations:

       a. coordinate chaos search: ``coord_steps`` points, each ``m`` with one random coordinate
          ``d`` moved by ``rho * (2 z - 1) * width_d``, ``rho`` log-uniform in
          ``[coord_radius_min, coord_radius]`` = [5 %, 30 %] of the width (no ripple period is
          preferred; shorter moves cannot leave a basin and are the local search's job). A move
          along one variable crosses a ripple that a move of all coordinates cannot (it would
          spoil the others).
       b. chaotic local search: rounds of ``chaos_steps`` points
          ``m +- sigma * A (2 z - 1) sqrt(2) * width``, half from the orbit and half their
          mirror images through ``m`` (mirrored sampling, Brockhoff et al. 2010, PPSN: a step
          that climbs one side of a valley descends the other). The factor ``sqrt(2)`` makes
          the arcsine-distributed ``2 z - 1`` unit-variance. The step ``sigma`` (fraction of
          the width, from ``sigma_start``) follows a smoothed success rule (grow when more than
          1/5 of rounds succeed, shrink otherwise: Rechenberg's 1/5 rule, as in the
          (1+1)-CMA-ES of Igel, Suttorp & Hansen 2006, GECCO), and the shape ``A`` (Cholesky
          factor of a trace-normalised covariance) learns successful steps by a rank-one update
          at ``cov_rate``, so that the search turns into curved valleys (Rosenbrock). The
          number of rounds grows linearly over the run, ``1 + floor(chaos_rounds *
          progress)``.
    3. an improved ``m`` becomes the personal best of the particle holding the global best, so
       the swarm is drawn to the refined point.
    4. a converged local search hands its budget to the coordinate search: while
       ``sigma < stall_sigma`` (the basin is pinned to a 1e-4 fraction of the box) it keeps 2
       rounds per iteration and the evaluations of the others become coordinate moves, the only
       part that can still leave the basin. A coordinate move that wins then restarts the
       local search (``sigma`` back to at least 0.01) to descend into the new basin. In the
       last 10 % of the budget every round refines again.

    Changed (the previous default, ``p**2`` schedule with 15 rounds, moves of 2-20 % of the
    width, no mirroring and no stall rule, reached the best basin on 8/10 Rastrigin and 9/10
    Rosenbrock seeds of the benchmark). Chosen on seeds 1000-1099 (3-D, 1,500 evaluations,
    share of runs in the best basin): the old default 71 % Rastrigin, 87 % Rosenbrock; a
    linear schedule with more rounds 93-97 % Rosenbrock but 52-61 % Rastrigin, since the
    swarm and the coordinate search lose the budget that finds basins; adding the stall rule
    and moves of 5-30 % (a move shorter than a ripple period cannot change basin) 97-99 %
    Rastrigin, 96-98 % Rosenbrock; polishing the last 10 % brought the bowls' median back
    from 3e-9 to 8e-12. On seeds 1000-1199: 98.0 % Rastrigin, 97.5 % Rosenbrock, 100 % on
    both bowls. A variant that rested an idle swarm (its evaluations to the chaos search)
    reached 98.5 % / 98.5 %, within noise, and was not kept: the swarm moves every iteration.
    On the benchmark's own seeds (0-29, not used to choose) see the module docstring.

    Not kept from the paper: regenerating 70 % of the swarm at random every iteration, and (a
    milder variant) re-drawing particles whose personal best stalled; both spend evaluations on
    uniform samples and measured worse on every rippled landscape of
    ``bench/optimisers_synthetic.py``.

    Cost per iteration: ``n + coord_steps + chaos_steps * rounds`` evaluations (with a stalled
    local search, all but ``2 chaos_steps`` of the last term are coordinate moves).
    """

    def initialise(self):
        super().initialise()
        self.m = self.gbest_x.copy()
        self.fm = self.gbest_f
        self.sigma = self.opts['sigma_start']
        self.shape = np.eye(self.dim)
        self.success = _TARGET_SUCCESS
        self.z_local = self.chaos_seed(1)[0]
        self.z_coord = self.chaos_seed(1)[0, :1]

    def _coordinate_search(self, steps):
        """``steps`` one-coordinate chaotic moves of ``m``; True if one of them improved it."""
        o = self.opts
        zs, self.z_coord = self.orbit(self.z_coord, steps)
        d = self.rng.integers(0, self.dim, steps)
        cand = np.repeat(self.m[None, :], steps, axis=0)
        # Log-uniform radius: no ripple period is preferred.
        radius = np.exp(self.rng.uniform(math.log(o['coord_radius_min']),
                                         math.log(o['coord_radius']), steps))
        cand[np.arange(steps), d] += (2.0 * zs[:, 0] - 1.0) * radius * self.width[d]
        cand = np.clip(cand, self.lower, self.upper)
        fc = self.budget(cand)
        j = int(np.argmin(fc))
        if fc[j] < self.fm:
            self.m, self.fm = cand[j].copy(), float(fc[j])
            return True
        return False

    def _local_round(self):
        o = self.opts
        steps = o['chaos_steps']
        zs, self.z_local = self.orbit(self.z_local, (steps + 1) // 2)
        u = (2.0 * zs - 1.0) * math.sqrt(2.0)
        # Mirrored pairs: the second half are the first half's steps reversed.
        u = np.concatenate([u, -u])[:steps]
        cand = np.clip(self.m + self.sigma * (u @ self.shape.T) * self.width, self.lower,
                       self.upper)
        fc = self.budget(cand)
        j = int(np.argmin(fc))
        won = bool(fc[j] < self.fm)
        self.success += _SUCCESS_SMOOTHING * (won - self.success)
        if won:
            step = (cand[j] - self.m) / (self.width * self.sigma)
            cov = self.shape @ self.shape.T
            cov = (1.0 - o['cov_rate']) * cov + o['cov_rate'] * np.outer(step, step)
            cov *= self.dim / np.trace(cov)
            try:
                self.shape = np.linalg.cholesky(cov + 1e-12 * np.eye(self.dim))
            except np.linalg.LinAlgError:
                self.shape = np.eye(self.dim)
            self.m, self.fm = cand[j].copy(), float(fc[j])
        self.sigma = min(max(self.sigma * math.exp(self.success - _TARGET_SUCCESS), 1e-12),
                         0.5)

    def iterate(self, k):
        o = self.opts
        p = self.progress(k)
        self.move(adaptive_inertia(self.f, o['w_min'], o['w_max']))
        self.f = self.budget(self.x)
        self.update_pbest()
        self.update_gbest()
        if self.gbest_f < self.fm:
            self.m, self.fm = self.gbest_x.copy(), self.gbest_f
        rounds = 1 + int(o['chaos_rounds'] * p)
        coord_steps = o['coord_steps']
        stalled = self.sigma < o['stall_sigma'] and p < _POLISH_FROM
        if stalled and rounds > _STALL_ROUNDS:
            coord_steps += (rounds - _STALL_ROUNDS) * o['chaos_steps']
            rounds = _STALL_ROUNDS
        if not self.budget.exhausted and self._coordinate_search(coord_steps) and stalled:
            # A new basin: let the local search descend into it.
            self.sigma = max(self.sigma, _RESTART_SIGMA)
        for _ in range(rounds):
            if self.budget.exhausted:
                break
            self._local_round()
        if self.fm < self.pbest_f[self.g]:
            self.pbest_x[self.g] = self.m
            self.pbest_f[self.g] = self.fm
            self.update_gbest()


_CLASSES = {'pso': _PSO, 'acpso-paper': _PaperACPSO, 'acpso': _ACPSO}


@dataclass
class Settled:
    """What a box-bounded optimum means (:func:`settle`).

    Attributes
    ----------
    x : ndarray, shape (D,)
        The optimum with every flat coordinate at the reference.
    fun : float
        Fitness at ``x``.
    sensitivity : ndarray, shape (D,)
        Per coordinate, the largest change of the fitness over its probes, as a share of
        ``scale`` (``inf`` when a probe is infeasible).
    held : ndarray of bool, shape (D,)
        Coordinates held at the reference (sensitivity below the tolerance).
    on_bound : list of str, length D
        ``'lower'``, ``'upper'`` or ``''`` per coordinate of ``x``.
    fun_before : float
        Fitness at the optimum as found.
    nfev : int
        Evaluations spent here.
    """

    x: np.ndarray
    fun: float
    sensitivity: np.ndarray
    held: np.ndarray
    on_bound: list
    fun_before: float
    nfev: int

    def as_dict(self, names=None):
        names = names or [str(i) for i in range(self.x.size)]
        return {'sensitivity': {n: float(v) for n, v in zip(names, self.sensitivity)},
                'held_at_reference': [n for n, h in zip(names, self.held) if h],
                'on_bound': {n: b for n, b in zip(names, self.on_bound) if b},
                'fitness_as_found': float(self.fun_before), 'fitness': float(self.fun)}


def settle(fitness, x, lower, upper, reference, tolerance, step=0.05, bound_tolerance=1e-3):
    """Per-coordinate sensitivity of an optimum; flat coordinates held at ``reference``.

    An optimiser always returns a value for every coordinate, also for one the fitness cannot
    determine (a lateral coordinate on a manoeuvre with no lateral motion): the swarm ends
    wherever its last random moves left it, differently on another CPU, and that value would be
    applied as if it were optimal. So, per coordinate ``i``, three probes: ``x`` with ``x_i``
    moved by ``-/+ step (upper_i - lower_i)`` (clipped to the box) and ``x`` with ``x_i`` at
    ``reference_i``. The sensitivity is the largest ``|F(probe) - F(x)|`` over them, divided by
    ``|F(reference)|`` (1 if that is 0). A coordinate whose sensitivity is below ``tolerance``
    is held at ``reference_i``, and ``F`` is evaluated at the result (``3 D + 2`` evaluations in
    one batch, plus one). If holding them together moves ``F`` by more than the tolerance (two
    coordinates that each leave a constraint slack can break it together), they are held one at
    a time instead, least sensitive first, each only if ``F`` stays within the tolerance (one
    evaluation each). Every coordinate of the result within ``bound_tolerance`` of the box
    width from a wall is reported on that bound: the fitness would have gone further, so the
    result is where the box, not the fitness, stopped it.

    Returns :class:`Settled`.
    """
    lo, hi = _bounds(lower, upper)
    x = np.asarray(x, dtype=float)
    ref = np.asarray(reference, dtype=float)
    d = lo.size
    if x.shape != (d,) or ref.shape != (d,):
        raise InputError(f'x and reference must have shape ({d},), got {x.shape} and '
                         f'{ref.shape}')
    width = hi - lo
    rows = [x, ref]
    for i in range(d):
        for value in (x[i] - step * width[i], x[i] + step * width[i], ref[i]):
            row = x.copy()
            row[i] = min(max(value, lo[i]), hi[i])
            rows.append(row)
    f = np.asarray(fitness(np.array(rows)), dtype=float).reshape(-1)
    f = np.where(np.isnan(f), np.inf, f)
    f_x, f_ref = f[0], f[1]
    scale = abs(f_ref) if np.isfinite(f_ref) and f_ref != 0.0 else 1.0
    with np.errstate(invalid='ignore'):
        change = np.abs(f[2:].reshape(d, 3) - f_x)
    change = np.where(np.isfinite(change), change, np.inf)
    sensitivity = change.max(axis=1) / scale
    held = sensitivity < tolerance
    out = np.where(held, ref, x)
    nfev = len(rows)
    fun = f_x

    def at(row):
        return float(np.asarray(fitness(row[None, :]), dtype=float).reshape(-1)[0])

    if held.any():
        fun = at(out)
        nfev += 1
        if not fun - f_x <= tolerance * scale:
            # flat one at a time, not together (two coordinates that each leave a constraint
            # slack can break it together): hold them one by one, least sensitive first,
            # each only if the fitness stays within the tolerance of the optimum's
            out, fun = x.copy(), f_x
            for i in np.argsort(sensitivity, kind='stable'):
                if not held[i]:
                    continue
                row = out.copy()
                row[i] = ref[i]
                f_row = at(row)
                nfev += 1
                if f_row - f_x <= tolerance * scale:
                    out, fun = row, f_row
                else:
                    held[i] = False
    near = bound_tolerance * width
    # a held coordinate is where the reference is, not where the fitness took it
    on_bound = ['' if held[i] else 'lower' if out[i] - lo[i] <= near[i] else
                'upper' if hi[i] - out[i] <= near[i] else '' for i in range(d)]
    return Settled(out, float(fun), sensitivity, held, on_bound, float(f_x), nfev)


def keep_if_not_better(settled, reference, f_reference):
    """``settled`` if it is better than the configured values (``reference``, fitness
    ``f_reference``), else the reference itself as a :class:`Settled` (nothing on a bound),
    and whether it was kept: a short search over many coordinates can end worse than where it
    started, and its result must not replace a better configuration."""
    if settled.fun < f_reference:
        return settled, False
    return replace(settled, x=np.array(reference, dtype=float), fun=float(f_reference),
                   on_bound=[''] * len(settled.on_bound)), True


def default_swarm_size(dim):
    """Standard PSO 2007 swarm size ``10 + floor(2 sqrt(D))`` for ``D`` variables."""
    return 10 + int(math.floor(2.0 * math.sqrt(dim)))


def _positive_int(name, value, minimum=1):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ConfigError(f'{name} must be an integer >= {minimum}, got {value!r}')
    return int(value)


def _bounds(lower, upper):
    try:
        lo = np.asarray(lower, dtype=float)
        hi = np.asarray(upper, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'lower and upper must be arrays of numbers: {exc}') from exc
    if lo.ndim != 1 or lo.size == 0 or lo.shape != hi.shape:
        raise ConfigError(f'lower and upper must be 1-D arrays of the same length D >= 1 (one '
                          f'bound per variable), got shapes {lo.shape} and {hi.shape}')
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ConfigError(f'bounds must be finite numbers, got lower={lo} upper={hi}: give a '
                          f'finite search box')
    bad = np.flatnonzero(~(lo < hi))
    if bad.size:
        raise ConfigError(f'empty or inverted box: need lower < upper in every dimension, but '
                          f'dimension(s) {bad.tolist()} have lower={lo[bad]} upper={hi[bad]}')
    return lo, hi


def _options(method, options):
    defaults = _DEFAULT_OPTIONS[method]
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise ConfigError(f'unknown option(s) {unknown} for method {method!r}; valid options: '
                          f'{sorted(defaults)}')
    opts = {**defaults, **options}
    int_keys = ('chaos_steps', 'chaos_rounds', 'coord_steps')
    for key in int_keys:
        if key in opts:
            opts[key] = _positive_int(key, opts[key], 0 if key == 'chaos_rounds' else 1)
    for key, value in opts.items():
        if key in int_keys:
            continue
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or \
                not math.isfinite(value):
            raise ConfigError(f'option {key} must be a finite number, got {value!r}')
        opts[key] = float(value)
    for key in ('c1', 'c2'):
        if opts[key] < 0.0:
            raise ConfigError(f'{key} must be >= 0, got {opts[key]}')
    for key in ('v_max_frac', 'chaos_fraction', 'chaos_radius', 'coord_radius',
                'coord_radius_min', 'sigma_start', 'cov_rate', 'stall_sigma'):
        if key in opts and not 0.0 < opts[key] <= 1.0:
            raise ConfigError(f'{key} is a fraction and must lie in (0, 1], got {opts[key]}')
    lo_key, hi_key = ('w_end', 'w_start') if method == 'pso' else ('w_min', 'w_max')
    if not 0.0 <= opts[lo_key] <= opts[hi_key]:
        raise ConfigError(f'need 0 <= {lo_key} <= {hi_key}, got {lo_key}={opts[lo_key]} '
                          f'{hi_key}={opts[hi_key]}')
    if method == 'acpso' and opts['coord_radius_min'] > opts['coord_radius']:
        raise ConfigError(f'need coord_radius_min <= coord_radius, got '
                          f'{opts["coord_radius_min"]} > {opts["coord_radius"]}')
    return opts


def _wants_stop(callback, k, budget):
    if callback is None:
        return False
    ret = callback(k, budget.best_x.copy(), budget.best_f)
    return ret is not None and bool(ret)


def minimize(fitness, lower, upper, method='acpso', swarm_size=None, max_iter=50, max_evals=None,
             seed=None, callback=None, **options):
    """Minimise a vectorised fitness over a box with PSO or adaptive chaos PSO.

    Parameters
    ----------
    fitness : callable
        ``fitness(X)`` with ``X`` of shape (n, D) (a copy; positions inside the box) returns
        shape (n,): lower is better, ``+inf`` infeasible, NaN read as ``+inf``; ``-inf`` and
        any other shape are errors.
    lower, upper : array_like, shape (D,)
        Finite box bounds with ``lower < upper`` (units of the variables, e.g. metres).
    method : {'acpso', 'acpso-paper', 'pso'}
        See the module docstring.
    swarm_size : int, optional
        Particles, >= 2. Default ``10 + floor(2 sqrt(D))`` (13 for D = 3), the swarm size of
        Standard PSO 2007 (Clerc et al., "Standard PSO 2007", Particle Swarm Central);
        ``bench/optimisers_synthetic.py`` measured it better than 30 at a fixed budget.
    max_iter : int
        Iterations after the initial swarm, >= 1.
    max_evals : int, optional
        Exact cap on fitness rows, >= ``swarm_size`` (the initial swarm is evaluated whole).
    seed : int, numpy.random.Generator or None
        Randomness; ``None`` draws a seed from OS entropy and reports it in the result.
    callback : callable, optional
        ``callback(iteration, best_x, best_f)`` after the initial swarm (iteration 0) and after
        each iteration; returning ``True`` stops the run.
    **options
        Method parameters (defaults in ``_DEFAULT_OPTIONS``): ``c1``, ``c2``, ``v_max_frac``
        (all); ``w_start``, ``w_end`` (pso); ``w_min``, ``w_max``, ``chaos_steps`` (acpso,
        acpso-paper); ``chaos_fraction``, ``chaos_radius`` (acpso-paper); ``coord_steps``,
        ``coord_radius``, ``coord_radius_min``, ``chaos_rounds``, ``sigma_start``, ``cov_rate``,
        ``stall_sigma`` (fraction of the width; ``1e-12``, the step's floor, turns the stall
        rule off) (acpso).

    Returns
    -------
    OptimizeResult

    Raises
    ------
    ConfigError
        Bad box, counts, method or options.
    InputError
        The fitness returned the wrong shape, ``-inf`` or something that is not numbers.

    Notes
    -----
    A ``KeyboardInterrupt`` during the run returns the best point so far (message says so);
    one during the very first fitness call, before anything was evaluated, propagates.
    """
    if method not in _CLASSES:
        raise ConfigError(f'unknown method {method!r}; choose one of {list(METHODS)}')
    lo, hi = _bounds(lower, upper)
    if swarm_size is None:
        swarm_size = default_swarm_size(lo.size)
    n = _positive_int('swarm_size', swarm_size, 2)
    max_iter = _positive_int('max_iter', max_iter)
    if max_evals is not None:
        max_evals = _positive_int('max_evals', max_evals)
        if max_evals < n:
            raise ConfigError(f'max_evals={max_evals} cannot evaluate the initial swarm of '
                              f'{n}: raise max_evals or lower swarm_size')
    if callback is not None and not callable(callback):
        raise ConfigError('callback must be callable as callback(iteration, best_x, best_f)')
    if not callable(fitness):
        raise ConfigError('fitness must be callable as fitness(X) -> shape (n,)')
    opts = _options(method, options)
    if isinstance(seed, np.random.Generator):
        rng, seed_out = seed, None
    elif seed is None or (isinstance(seed, numbers.Integral) and not isinstance(seed, bool)
                          and seed >= 0):
        seed_out = int(np.random.SeedSequence().entropy) if seed is None else int(seed)
        rng = np.random.default_rng(seed_out)
    else:
        raise ConfigError(f'seed must be a non-negative integer, a numpy Generator or None, '
                          f'got {seed!r}')

    budget = _Budget(fitness, max_evals)
    swarm = _CLASSES[method](budget, lo, hi, n, rng, opts, max_iter)
    hist_best, hist_mean = [], []
    nit = 0
    message = f'maximum number of iterations ({max_iter}) reached'
    try:
        swarm.initialise()
        hist_best.append(budget.best_f)
        hist_mean.append(swarm.current_mean())
        stop = _wants_stop(callback, 0, budget)
        if stop:
            message = 'stopped by callback'
        for k in range(1, max_iter + 1):
            if stop:
                break
            if budget.exhausted:
                message = f'evaluation budget ({max_evals}) exhausted'
                break
            swarm.iterate(k)
            nit = k
            hist_best.append(budget.best_f)
            hist_mean.append(swarm.current_mean())
            if _wants_stop(callback, k, budget):
                message = 'stopped by callback'
                break
        else:
            if budget.exhausted:
                message = f'evaluation budget ({max_evals}) exhausted'
    except KeyboardInterrupt:
        if budget.best_x is None:
            raise
        message = (f'interrupted (KeyboardInterrupt) during iteration {nit + 1}; best point so '
                   f'far returned')
        if not hist_best:
            hist_best.append(budget.best_f)
            hist_mean.append(math.nan)
    return OptimizeResult(
        x=budget.best_x.copy(), fun=float(budget.best_f), nfev=budget.nfev, nit=nit,
        history_best=np.asarray(hist_best), history_mean=np.asarray(hist_mean),
        message=message, method=method, seed=seed_out, options=opts)
