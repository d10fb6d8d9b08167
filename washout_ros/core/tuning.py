"""Co-tuning: the washout position and the cueing method's parameters, optimised together.

The washout position alone decides little of what the occupants feel; the filter's tuning
decides most of it. :class:`TuningFitness` is the fitness of one vector ``x`` holding any
chosen parameters (``optimizer.tune``: ROS parameter names, each array parameter tuned per
axis, or one axis with ``name[i]``): ``washout_position`` and any of the classical washout's
(:data:`~washout_ros.core.config.WASHOUT_PARAMETER_NAMES`) or the MPC's
(:data:`~washout_ros.core.config.MPC_PARAMETER_NAMES`) parameters. A candidate is the
configuration's parameters with these values put in, evaluated by the filter's own kernel (one
chain: no copy of the filter here). The classical washout's per-axis parameters go, a row per
particle, to the swarm kernel of :class:`~washout_ros.core.fitness.WashoutFitness`
(``washout.washout_step`` for P copies, of which the live filter is P = 1); the rest is built
by the same :func:`~washout_ros.core.chain.config_from_parameters` the nodes' parameter files
go through and run by the same :func:`~washout_ros.core.chain.simulate` the replay runs (see
*Speed*). Either is scored by the same terms as the washout position alone
(:func:`~washout_ros.core.fitness.combine`, each normalised at the common position with the
configured parameters), plus constraints.

Constraints (hard: outside, ``penalty_infeasible * (1 + the summed relative excess)``, so that
a swarm started outside still finds its way in):

- the tilt the occupants would feel as rotation (:func:`tilt_rate`: the rate of the tilt
  coordination, the classical filter's channel or the MPC's own rotation beyond the vehicle's
  it renders; the measure ``bench/cueing_quality.py`` reports) at most
  ``optimizer.max_tilt_rate_rad_s`` (default
  4 deg/s: Groen & Bles 2004 found tilts up to about 3 deg/s unnoticed; Dagdelen et al. 2009,
  the paper's ref. 16, use 5);
- the share of samples the actuator limits cut at most ``optimizer.max_limited_share``
  (default 0.05: the cueing, not the limiter, must manage the workspace);
- each evaluated occupant's false-cue share of perceived specific force at most
  ``optimizer.max_false_cue_share`` (default 1: off).

Bounds: ``optimizer.lower.<name>`` / ``optimizer.upper.<name>`` (an array per axis, or a
number), else :data:`DEFAULT_BOUNDS` (the box ``bench/tune_default.py`` tuned the shipped
default in) for the classical parameters and the cabin
(:meth:`~washout_ros.core.fitness.FitnessSettings.box`) for the washout position. MPC
parameters have no default bounds: give them.

Speed: the classical filter's per-axis parameters (any of
:data:`~washout_ros.core.washout.TABLE_FIELDS`, with or without the washout position) go to
the compiled swarm kernel of :class:`~washout_ros.core.fitness.WashoutFitness`, each row with its
own filter (:attr:`TuningFitness.swarm`; about 3,000 evaluations/s on fig6, 20 s at 100 Hz, on
this 2-core machine, 30 times one ``simulate()`` per candidate: ``bench/fitness_throughput.py``),
which also reports every constrained figure (the false-cue share too). Everything else (the
MPC's parameters, the shared scalars) runs one :func:`~washout_ros.core.chain.simulate` per
candidate and trajectory (about 10 ms for 20 s at 100 Hz here). An evaluator spreads either
over a Dask cluster (:mod:`washout_ros.cluster`; ``optimizer --workers N`` or ``--scheduler
ADDRESS``): a task per bag for a batch on the kernel, a task per candidate and bag on the
chain.
"""

from dataclasses import dataclass
import difflib
import math
import re

import numpy as np

from washout_ros.core import config as cfg
from washout_ros.core.chain import config_from_parameters, simulate
from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.fitness import _stacked, combine, reference_metrics, WashoutFitness
from washout_ros.core.mpc import tilt_rate_excess
from washout_ros.core.washout import parameter_table, TABLE_FIELDS

__all__ = ['Variable', 'DEFAULT_BOUNDS', 'TUNABLE', 'variables', 'TuningFitness',
           'constraint_values', 'evaluate_candidate', 'InProcess', 'tilt_rate',
           'rotation_excess', 'swarm_metrics']

DEG = math.pi / 180.0

#: ROS names of the cueing parameters that can be tuned (not the MPC's head: the cabin's
#: geometry, not a tuning).
TUNABLE = tuple(cfg.WASHOUT_PARAMETER_NAMES) + tuple(
    n for n in cfg.MPC_PARAMETER_NAMES if n != 'mpc.head_position_m')

#: Default bounds per axis of the classical washout's parameters (the box the shipped default
#: was tuned in, ``bench/tune_default.py``); the tilt rate's upper bound is
#: ``optimizer.max_tilt_rate_rad_s``.
DEFAULT_BOUNDS = {
    'translation.scale': ([0.1, 0.1, 0.0], [1.0, 1.0, 1.0]),
    'translation.cutoff_rad_s': ([0.3, 0.3, 0.5], [6.0, 6.0, 10.0]),
    'translation.damping_ratio': ([0.5, 0.5, 0.5], [2.0, 2.0, 2.0]),
    'translation.break_rad_s': ([0.05, 0.05, 0.05], [1.5, 1.5, 1.5]),
    'translation.limit_m_s2': ([0.3, 0.3, 0.3], [6.0, 6.0, 6.0]),
    'tilt.scale': ([0.0, 0.0], [1.0, 1.0]),
    'tilt.cutoff_rad_s': ([0.3, 0.3], [8.0, 8.0]),
    'tilt.damping_ratio': ([0.5, 0.5], [2.0, 2.0]),
    'tilt.max_angle_rad': ([5.0 * DEG, 5.0 * DEG], [20.0 * DEG, 20.0 * DEG]),
    'tilt.max_rate_rad_s': ([1.0 * DEG, 1.0 * DEG], None),
    'tilt.max_acceleration_rad_s2': ([2.0 * DEG, 2.0 * DEG], [40.0 * DEG, 40.0 * DEG]),
    'rotation.scale': ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]),
    'rotation.cutoff_rad_s': ([0.1, 0.1, 0.1], [4.0, 4.0, 4.0]),
    'rotation.damping_ratio': ([0.5, 0.5, 0.5], [2.0, 2.0, 2.0]),
    'rotation.limit_rad_s': ([0.02, 0.02, 0.02], [1.0, 1.0, 1.0]),
}

_INDEXED = re.compile(r'^(?P<name>[a-z_.]+)\[(?P<index>\d+)\]$')


@dataclass(frozen=True)
class Variable:
    """One tuned coordinate: ROS parameter ``name``, its axis ``index`` (None: a scalar), the
    configured ``value`` and the bounds."""

    name: str
    index: int | None
    value: float
    lower: float
    upper: float

    @property
    def label(self):
        return self.name if self.index is None else f'{self.name}[{self.index}]'


def _bound(settings, side, name, default, size):
    given = getattr(settings, side).get(name)
    value = default if given is None else given
    if value is None:
        raise ConfigError(f'no {side} bound for {name}: set optimizer.{side}.{name} '
                          f'({"a number" if size is None else f"{size} numbers, one per axis"})')
    a = np.array(value, dtype=float).reshape(-1)
    want = 1 if size is None else size
    if a.size == 1 and want > 1:
        a = np.full(want, a[0])
    if a.size != want or not np.all(np.isfinite(a)):
        raise ConfigError(f'optimizer.{side}.{name} must be {want} finite number(s), got '
                          f'{value!r}')
    return a


def variables(params, settings, position_box):
    """The tuned coordinates of ``settings.tune`` (list of :class:`Variable`).

    ``params``: the flattened configuration (for the configured values); ``position_box``:
    ``(lower, upper)`` of the washout position. Raises :class:`ConfigError` on an unknown
    name (with close matches), a missing or empty bound, or a value outside its bounds.
    """
    out = []
    for entry in settings.tune:
        m = _INDEXED.match(entry)
        name, only = (m['name'], int(m['index'])) if m else (entry, None)
        if name == 'washout_position':
            value = cfg.washout_position(params, default=cfg.platform_centre(params))
            lo, hi = (np.asarray(b, dtype=float) for b in position_box)
            if settings.lower.get(name) is not None:
                lo = _bound(settings, 'lower', name, None, 3)
            if settings.upper.get(name) is not None:
                hi = _bound(settings, 'upper', name, None, 3)
        elif name in TUNABLE:
            if name not in params:
                raise ConfigError(f'optimizer.tune: {name} has no value in the configuration; '
                                  'give it in the parameter file')
            raw = params[name]
            value = np.array(raw, dtype=float).reshape(-1)
            size = None if np.ndim(raw) == 0 else value.size
            lo_d, hi_d = DEFAULT_BOUNDS.get(name, (None, None))
            if name == 'tilt.max_rate_rad_s':
                hi_d = [settings.max_tilt_rate_rad_s] * value.size
            lo = _bound(settings, 'lower', name, lo_d, size)
            hi = _bound(settings, 'upper', name, hi_d, size)
        else:
            close = difflib.get_close_matches(name, ('washout_position',) + TUNABLE, n=3)
            raise ConfigError(f'optimizer.tune: {entry!r} is not a tunable parameter'
                              + (f'; close: {", ".join(close)}' if close else '')
                              + "; tunable: washout_position and the washout filter's "
                              'translation.*, tilt.*, rotation.* and mpc.* parameters')
        axes = range(value.size) if only is None else [only]
        if only is not None and only >= value.size:
            raise ConfigError(f'optimizer.tune: {entry!r}: {name} has {value.size} axes')
        scalar = value.size == 1 and name != 'washout_position' and np.ndim(
            params.get(name, 0.0)) == 0
        for i in axes:
            if not lo[i] < hi[i]:
                raise ConfigError(f'optimizer bounds of {name}[{i}] are empty: lower {lo[i]} '
                                  f'must be below upper {hi[i]}')
            if not lo[i] <= value[i] <= hi[i]:
                raise ConfigError(f'the configured {name}[{i}] = {value[i]:g} lies outside its '
                                  f'tuning bounds [{lo[i]:g}, {hi[i]:g}]: widen '
                                  f'optimizer.lower/upper.{name} or change the configuration')
            out.append(Variable(name, None if scalar else i, float(value[i]), float(lo[i]),
                                float(hi[i])))
    labels = [v.label for v in out]
    if len(set(labels)) != len(labels):
        raise ConfigError(f'optimizer.tune names a coordinate twice: {labels}')
    if not out:
        raise ConfigError('optimizer.tune is empty: name at least washout_position')
    return out


def tilt_rate(result, method='classical'):
    """The largest rate of the tilt an occupant may feel as rotation, rad/s.

    The tilt coordination, whatever the method: for the classical filter the rate of its
    tilt-coordination channel (its rotational channel follows the vehicle's own rotation,
    late, which is a rotation cue, not a tilt); for the MPC and the optimal cueing, which have
    no separate channel, the rate of their own roll and pitch beyond the vehicle rotation they
    render (their output's ``tilt_rate``, :func:`~washout_ros.core.mpc.tilt_beyond`; the
    classical part above the frequency split is a rotation cue, as the classical filter's
    rotational channel is). :func:`rotation_excess` is the whole platform's, for any method.
    ``bench/cueing_quality.py`` reports both.
    """
    if method == 'classical':
        tilt = result.washout.tilt
        if tilt.shape[0] < 2:
            return 0.0
        return float(np.max(np.abs(np.diff(tilt, axis=0)) / np.diff(result.t)[:, None]))
    return float(np.abs(result.washout.tilt_rate).max())


def rotation_excess(result, angular_velocity):
    """The largest rate by which the whole platform's roll or pitch leaves the vehicle's,
    rad/s (:func:`~washout_ros.core.mpc.tilt_rate_excess`): the tilt plus whatever else the
    cueing rotates that the vehicle does not (a rotational washout's return), any method."""
    return float(tilt_rate_excess(result.washout.pose_rate, angular_velocity).max())


def constraint_values(result, names, method='classical'):
    """The constrained figures of one chain result: ``tilt_rate_rad_s``
    (:func:`tilt_rate`), ``limited_share``, and the largest ``false_cue_share`` of perceived
    specific force over ``names``."""
    return {'tilt_rate_rad_s': tilt_rate(result, method),
            'limited_share': float(result.limited_share),
            'false_cue_share': float(max(result.fidelity[n].false_cue_share_specific_force
                                         for n in names))}


def _violation(values, settings):
    """Summed relative excess of the figures ``values`` has over their limits."""
    limits = {'tilt_rate_rad_s': settings.max_tilt_rate_rad_s,
              'limited_share': settings.max_limited_share,
              'false_cue_share': settings.max_false_cue_share}
    return sum(max(values[k] / limits[k] - 1.0, 0.0) if limits[k] > 0.0 else
               float(values[k] > 0.0) for k in limits if k in values)


def evaluate_candidate(params, r, trajectory, names):
    """One candidate (flattened parameters and washout position) on one trajectory
    ``(stamps, f, w)``: its raw metrics (:func:`~washout_ros.core.fitness.reference_metrics`)
    and constrained figures (:func:`constraint_values`). A module-level function, so that an
    evaluator can run it in another process."""
    stamps, f, w = trajectory
    config = config_from_parameters(params)
    res = simulate(config, stamps, f, w, r)
    return (reference_metrics(res, names, config.platform),
            constraint_values(res, names, config.method))


def swarm_metrics(fitness, trajectory, positions, table):
    """Raw metrics and figures of a batch of rows on one trajectory by the compiled kernel
    (:meth:`~washout_ros.core.fitness.WashoutFitness.raw_metrics`). A module-level function,
    so that an evaluator can run it in another process."""
    return fitness.raw_metrics(positions, trajectory, table)


class InProcess:
    """The default evaluator: every candidate on every trajectory, here, in order.

    An evaluator is called with ``(candidates, trajectories, names)`` (candidates a list of
    ``(params, r)``) and returns ``results[candidate][trajectory]`` of
    :func:`evaluate_candidate`; its :meth:`swarm` takes a whole batch to the compiled kernel
    and returns :func:`swarm_metrics` per trajectory. :class:`washout_ros.cluster.DaskEvaluator`
    runs the same functions on a Dask cluster.
    """

    workers = 1

    def __call__(self, candidates, trajectories, names):
        return [[evaluate_candidate(p, r, tr, names) for tr in trajectories]
                for p, r in candidates]

    def swarm(self, fitness, positions, table):
        return [swarm_metrics(fitness, j, positions, table)
                for j in range(len(fitness.trajectories))]


class TuningFitness:
    """Fitness of tuned coordinates ``X`` (n, D) (module docstring).

    Parameters
    ----------
    params : dict
        The flattened configuration (``config.load_parameters``), whose values are the
        reference of every term and the starting values.
    trajectories, mode, task, aggregate, settings :
        As :class:`~washout_ros.core.fitness.WashoutFitness`; ``settings.tune`` names the
        coordinates.
    evaluator : callable, optional
        Runs the chain for a batch of candidates (:class:`InProcess`, the default, or
        :class:`washout_ros.cluster.DaskEvaluator`); the results do not depend on it.

    Attributes
    ----------
    variables : list of Variable
    lower, upper, reference_point : (D,) the bounds and the configured values (where a flat
        coordinate is held)
    labels : list of str
    position : WashoutFitness (common values, names, master)
    evaluations : int
    """

    def __init__(self, params, trajectories, mode='single', task='drive', aggregate='sum',
                 settings=None, evaluator=None):
        self.params = dict(params)
        config = config_from_parameters(self.params)
        self.position = WashoutFitness(config, trajectories, mode, task, aggregate=aggregate,
                                       settings=settings)
        self.settings = self.position.settings
        self.config = config
        self.variables = variables(self.params, self.settings,
                                   (self.position.lower, self.position.upper))
        self.labels = [v.label for v in self.variables]
        self.lower = np.array([v.lower for v in self.variables])
        self.upper = np.array([v.upper for v in self.variables])
        # where a flat coordinate is held: the common position (the platform centre) for the
        # washout position, the configured value for the others
        self.reference_point = np.array([
            self.position.common_position_m[v.index] if v.name == 'washout_position'
            else v.value for v in self.variables])
        # washout position alone: the compiled kernel
        self.position_only = sum(v.name == 'washout_position' for v in self.variables) == \
            len(self.variables) == 3
        # the classical washout's per-axis parameters: the same kernel, each row with its own
        # (washout.parameter_table), which also reports the constrained figures
        self.swarm = (config.method == 'classical'
                      and all(v.name == 'washout_position'
                              or cfg.WASHOUT_PARAMETER_NAMES.get(v.name) in TABLE_FIELDS
                              for v in self.variables))
        if self.swarm:
            self._check_corners()
        self.evaluator = evaluator or InProcess()
        self._trajectories = None          # (stamps, f, w) per trajectory, one list object
        self.evaluations = 0

    @property
    def common_position_m(self):
        return self.position.common_position_m

    def candidate(self, x):
        """``(overrides, washout position)`` of one row: the tuned parameters as ROS values
        (arrays whole, with the tuned axes replaced) and ``r_w``."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != len(self.variables):
            raise InputError(f'a candidate has {len(self.variables)} coordinates '
                             f'({", ".join(self.labels)}), got {x.size}')
        out = {}
        for v, value in zip(self.variables, x):
            if v.index is None:
                out[v.name] = float(value)
                continue
            base = out.get(v.name)
            if base is None:
                base = [float(b) for b in np.array(
                    self.params.get(v.name, self.config.washout_position_m), dtype=float
                ).reshape(-1)]
            base[v.index] = float(value)
            out[v.name] = base
        r = np.array(out.get('washout_position', self.config.washout_position_m), dtype=float)
        return out, r

    def _check_corners(self):
        # Every row of the swarm is a valid filter if the corners of the bounds are (the
        # checks of WashoutParameters are per value: ranges and signs).
        base = self.config.washout
        for side, values in (('lower', self.lower), ('upper', self.upper)):
            table = self._table(values[None])
            try:
                base.replace(**{k: v[0] for k, v in table.items()})
            except ConfigError as exc:
                raise ConfigError(f'the {side} tuning bounds make an invalid filter: {exc}; '
                                  f'change optimizer.{side}.<name>') from None

    def _table(self, X):
        """The rows' washout parameters (``washout.parameter_table``, a row per row of ``X``)."""
        table = parameter_table(self.config.washout, X.shape[0])
        for col, v in enumerate(self.variables):
            if v.name == 'washout_position':
                continue
            column = table[cfg.WASHOUT_PARAMETER_NAMES[v.name]]
            if v.index is None:
                column[:] = X[:, col:col + 1]
            else:
                column[:, v.index] = X[:, col]
        return table

    def _positions(self, X):
        r = np.repeat(self.config.washout_position_m[None], X.shape[0], axis=0)
        for col, v in enumerate(self.variables):
            if v.name == 'washout_position':
                r[:, v.index] = X[:, col]
        return r

    def _evaluate_swarm(self, X):
        # the compiled kernel, each row with its own position and filter parameters
        fit = self.position
        table = self._table(X)
        r = self._positions(X)
        raws = self.evaluator.swarm(fit, r, table)
        figures = [[{'tilt_rate_rad_s': float(raw['tilt_rate'][i]),
                     'limited_share': float(raw['limited_share'][i]),
                     'false_cue_share': float(max(raw[n]['false_f'][i] for n in fit.names))}
                    for raw in raws] for i in range(X.shape[0])]
        return self._combine(raws, figures), figures

    def _combine(self, raws, figures):
        """``F`` of a batch: each trajectory's terms from its raw metrics (``raws``, arrays
        over rows), a row's value the graded penalty where its ``figures[row][trajectory]``
        break a constraint, summed or worst over the trajectories."""
        fit = self.position
        values = np.empty((len(fit.trajectories), len(figures)))
        for j, (tr, raw) in enumerate(zip(fit.trajectories, raws, strict=True)):
            total, _ = combine(raw, tr.common, self.settings, fit.mode, fit.names, fit.master,
                               self.config.platform.stroke_m)
            for i, row in enumerate(figures):
                excess = _violation(row[j], self.settings)
                if excess > 0.0:
                    total[i] = self.settings.penalty_infeasible * (1.0 + excess)
            values[j] = total
        return values.sum(axis=0) if fit.aggregate == 'sum' else values.max(axis=0)

    def figures(self, x):
        """The constrained figures of one row per trajectory, by the whole chain
        (:func:`constraint_values`: tilt rate, limited share, false-cue share)."""
        overrides, r = self.candidate(x)
        params = {**self.params, **overrides}
        return [evaluate_candidate(params, r, (tr.stamps, tr.f, tr.w), self.position.names)[1]
                for tr in self.position.trajectories]

    def evaluate(self, X):
        """``(F (n,), constraint figures: list per row of dicts per trajectory)``."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[1] != len(self.variables) or not np.all(np.isfinite(X)):
            raise InputError(f'candidates must be finite, shape (n, {len(self.variables)})')
        self.evaluations += X.shape[0]
        if self.position_only:
            order = [self.labels.index(f'washout_position[{i}]') for i in range(3)]
            return self.position(X[:, order]), [None] * X.shape[0]
        if self.swarm:
            return self._evaluate_swarm(X)
        fit = self.position
        candidates = []
        for x in X:
            overrides, r = self.candidate(x)
            candidates.append(({**self.params, **overrides}, r))
        if self._trajectories is None:
            self._trajectories = [(tr.stamps, tr.f, tr.w) for tr in fit.trajectories]
        results = self.evaluator(candidates, self._trajectories, fit.names)
        raws = [_stacked([row[j][0] for row in results], fit.names)
                for j in range(len(fit.trajectories))]
        figures = [[cell[1] for cell in row] for row in results]
        return self._combine(raws, figures), figures

    def __call__(self, X):
        return self.evaluate(X)[0]

    def tuned_parameters(self, x):
        """The tuned parameters of ``x`` as ROS values (what the YAML holds and the push
        sets)."""
        return self.candidate(x)[0]
