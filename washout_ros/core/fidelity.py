"""Fidelity of perception, always beside a platform standing still.

Measures, per occupant, between the perception in the vehicle and in the simulator, over the six
columns ``[f_x, f_y, f_z, w_x, w_y, w_z]`` (perceived specific force, m/s^2, and angular
velocity, rad/s):

MSE
    The paper's eq. 6 is the integral of the squared difference; we report it divided by the
    duration, a *mean* square error (units of the signal squared), so that a 20 s and a 60 s run
    of the same quality give the same figure; the integral is ``mse * duration``. Samples are
    weighted by their interval (rectangles, exact for irregular stamps). Combined figures sum
    the three axes (the squared norm of the error vector).
Correlation
    Pearson's, per axis, samples equally weighted; combined over the three axes stacked, each
    about its own mean, ``sum cov / sqrt(sum var_v * sum var_s)``. A constant signal has no
    correlation; it is reported as 0 (not NaN), so a fitness can use it.
The platform standing still
    Every MSE comes with the MSE of a platform that stays at neutral, whose occupant perceives
    ``still``: given per sample (:class:`~washout_ros.core.perception.Perception` gives what
    that occupant perceives from the vehicle occupant's initial state), else the constant
    ``[0, 0, g, 0, 0, 0]``, the steady state of the vestibular model at 1 g; and the ratio of
    the two. A ratio above 1 means the cueing is worse than not moving at all.
Delay
    The lag (s) of the best cross-covariance of vehicle and simulator perception, within
    ``+/- max_lag_s`` (default 1 s); positive when the simulator is late, negative when it leads
    (a high-pass leads a slow manoeuvre). Lags count samples, turned into seconds with the mean
    interval. Per axis and for the three axes combined.
False cues
    The share of time where the simulator's perceived deviation from ``still`` on an axis is
    above the perception threshold and either has the wrong sign or exceeds the vehicle's by
    more than the threshold; combined: any of the three axes. Default thresholds (Reid & Nahon
    1985, UTIAS Report 296, as tabulated by Telban & Cardullo 2005, NASA CR-2005-213747):
    specific force 0.17, 0.17, 0.28 m/s^2, angular velocity 3.0, 3.6, 2.6 deg/s.

Accumulation is incremental (:class:`FidelityAccumulator`): the live evaluator adds samples as
they come, the offline tools add whole arrays; the sums are the same, and memory is bounded (the
delay keeps ``max_lag`` samples of history).
"""

from dataclasses import dataclass

import numba
import numpy as np
import scipy.signal

__all__ = ['FidelityAccumulator', 'Fidelity', 'actuator_usage', 'PERCEPTION_THRESHOLDS',
           'still_perception', 'describe', 'warnings_for', 'LIMITED_SHARE_WARNING',
           'false_cue', 'false_cue_compiled']

#: A summary warns when the limits cut more than this share of the samples: the cueing, not the
#: limiter, should manage the workspace.
LIMITED_SHARE_WARNING = 0.05

#: Default perception thresholds of the six columns (module doc): m/s^2, then rad/s.
PERCEPTION_THRESHOLDS = np.array([0.17, 0.17, 0.28, np.radians(3.0), np.radians(3.6),
                                  np.radians(2.6)])


def false_cue(dev_vehicle, dev_simulator, threshold):
    """The false-cue test of the module doc, elementwise: the simulator's perceived deviation
    from standing still is above ``threshold`` and has the wrong sign or exceeds the vehicle's
    by more than ``threshold``. Arrays here (:class:`FidelityAccumulator`), scalars in the
    swarm kernel (:data:`false_cue_compiled`, this function compiled): one test for both."""
    mag = np.abs(dev_simulator)
    return (mag > threshold) & ((dev_vehicle * dev_simulator < 0.0)
                                | (mag > np.abs(dev_vehicle) + threshold))


#: :func:`false_cue` compiled, for the scalars of compiled code.
false_cue_compiled = numba.njit(cache=True, inline='always')(false_cue)


def still_perception(gravity_m_s2):
    """What an occupant of a platform standing still at neutral perceives, (6,)."""
    return np.array([0.0, 0.0, float(gravity_m_s2), 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class Fidelity:
    """Fidelity figures over the samples seen (module doc for the definitions).

    Attributes
    ----------
    mse : (6,) mean square error per column
    correlation : (6,) Pearson correlation per column (0 where undefined)
    mse_specific_force : sum of mse[0:3], (m/s^2)^2
    mse_angular_velocity : sum of mse[3:6], (rad/s)^2
    correlation_specific_force : combined correlation of columns 0-2
    correlation_angular_velocity : combined correlation of columns 3-5
    duration_s : float
    samples : int
    still_mse : (6,) the MSE of a platform standing still
    still_mse_specific_force, still_mse_angular_velocity : their sums
    delay_s : (6,) lag of the best cross-covariance per column, s (positive: simulator late)
    delay_specific_force_s, delay_angular_velocity_s : the same, three axes combined
    false_cue_share : (6,) share of time with a false cue per column
    false_cue_share_specific_force, false_cue_share_angular_velocity : any of the three axes
    max_lag_s : the delay search's range; a delay at it means "at least that"
    """

    mse: np.ndarray
    correlation: np.ndarray
    mse_specific_force: float
    mse_angular_velocity: float
    correlation_specific_force: float
    correlation_angular_velocity: float
    duration_s: float
    samples: int
    still_mse: np.ndarray = None
    still_mse_specific_force: float = float('nan')
    still_mse_angular_velocity: float = float('nan')
    delay_s: np.ndarray = None
    delay_specific_force_s: float = float('nan')
    delay_angular_velocity_s: float = float('nan')
    false_cue_share: np.ndarray = None
    false_cue_share_specific_force: float = float('nan')
    false_cue_share_angular_velocity: float = float('nan')
    max_lag_s: float = float('inf')

    @property
    def ratio_specific_force(self):
        """Specific-force MSE over a still platform's (below 1: better than standing still)."""
        return _ratio(self.mse_specific_force, self.still_mse_specific_force)

    @property
    def ratio_angular_velocity(self):
        """Angular-velocity MSE over a still platform's."""
        return _ratio(self.mse_angular_velocity, self.still_mse_angular_velocity)

    def as_dict(self):
        def plain(v):
            return v.tolist() if isinstance(v, np.ndarray) else v
        return {
            'mse': plain(self.mse), 'correlation': plain(self.correlation),
            'mse_specific_force': self.mse_specific_force,
            'mse_angular_velocity': self.mse_angular_velocity,
            'correlation_specific_force': self.correlation_specific_force,
            'correlation_angular_velocity': self.correlation_angular_velocity,
            'still': {'mse': plain(self.still_mse),
                      'mse_specific_force': self.still_mse_specific_force,
                      'mse_angular_velocity': self.still_mse_angular_velocity,
                      'correlation_specific_force': 0.0,
                      'correlation_angular_velocity': 0.0},
            'ratio_to_still_specific_force': self.ratio_specific_force,
            'ratio_to_still_angular_velocity': self.ratio_angular_velocity,
            'delay_s': plain(self.delay_s),
            'delay_specific_force_s': self.delay_specific_force_s,
            'delay_angular_velocity_s': self.delay_angular_velocity_s,
            'false_cue_share': plain(self.false_cue_share),
            'false_cue_share_specific_force': self.false_cue_share_specific_force,
            'false_cue_share_angular_velocity': self.false_cue_share_angular_velocity,
            'delay_search_s': self.max_lag_s,
            'duration_s': self.duration_s, 'samples': self.samples,
        }


def describe(name, fid):
    """One line of a fidelity report: the measures beside the platform standing still."""
    return (f'{name}: specific force MSE {fid.mse_specific_force:.4g} (m/s^2)^2 vs '
            f'{fid.still_mse_specific_force:.4g} standing still (ratio '
            f'{fid.ratio_specific_force:.3f}), corr {fid.correlation_specific_force:+.3f}, '
            f'delay {_delay_text(fid.delay_specific_force_s, fid.max_lag_s)}, false cues '
            f'{100 * fid.false_cue_share_specific_force:.1f} %; angular velocity MSE '
            f'{fid.mse_angular_velocity:.3g} (rad/s)^2 vs {fid.still_mse_angular_velocity:.3g} '
            f'(ratio {fid.ratio_angular_velocity:.3g}), corr '
            f'{fid.correlation_angular_velocity:+.3f}')


def _delay_text(delay_s, bound_s):
    at_bound = abs(delay_s) >= bound_s * (1 - 1e-9)
    return f'{"at least " if at_bound else ""}{delay_s * 1e3:+.0f} ms'


def warnings_for(fidelity, limited_share=None):
    """Warnings of a report: an occupant who feels the vehicle worse than with the platform
    standing still, and limits that cut more than :data:`LIMITED_SHARE_WARNING` of samples."""
    out = []
    for name, fid in fidelity.items():
        if fid.ratio_specific_force > 1.0:
            out.append(f'WORSE THAN STANDING STILL: {name} feels the specific force worse with '
                       f'the platform moving (MSE ratio {fid.ratio_specific_force:.3f} > 1)')
    if limited_share is not None and limited_share > LIMITED_SHARE_WARNING:
        out.append(f'the actuator limits cut {100 * limited_share:.1f} % of the samples (more '
                   f'than {100 * LIMITED_SHARE_WARNING:.0f} %): the cueing leaves the workspace '
                   'to the limiter; scale the cues down')
    return out


def _ratio(a, b):
    if b > 0.0:
        return float(a / b)
    return 0.0 if a == 0.0 else float('inf')


def _corr(cov, var_a, var_b):
    den = np.sqrt(var_a * var_b)
    return np.where(den > 1e-300, cov / np.where(den > 1e-300, den, 1.0), 0.0)


class FidelityAccumulator:
    """Running sums for the measures of the module doc, for two signals of six columns.

    Parameters
    ----------
    still : (6,) array_like, optional
        The perception of a platform standing still (:func:`still_perception`); default
        ``[0, 0, 9.80665, 0, 0, 0]``.
    thresholds : (6,) array_like, optional
        Perception thresholds of the false-cue measure; default :data:`PERCEPTION_THRESHOLDS`.
    max_lag_s : float
        Range of the delay search, seconds either way; turned into samples with the first
        interval seen.
    """

    def __init__(self, still=None, thresholds=None, max_lag_s=1.0):
        n = 6
        self.still = np.array(still_perception(9.80665) if still is None else still,
                              dtype=float).reshape(n)
        self.thresholds = np.array(PERCEPTION_THRESHOLDS if thresholds is None else thresholds,
                                   dtype=float).reshape(n)
        self.max_lag_s = float(max_lag_s)
        self.max_lag = None     # samples, from the first interval
        self.n = 0
        self.duration_s = 0.0
        self._sq = np.zeros(n)
        self._sq_still = np.zeros(n)
        self._false = np.zeros(n)
        self._false_any = np.zeros(2)
        self._shift = None
        self._sums = np.zeros((5, n))   # a, b, aa, bb, ab about the shift
        self._hist_a = np.zeros((0, n))
        self._hist_b = np.zeros((0, n))

    def _allocate(self, interval_s):
        self.max_lag = int(round(self.max_lag_s / interval_s)) if interval_s > 0 else 0
        lags = 2 * self.max_lag + 1
        n = self.still.size
        self._lag_ab = np.zeros((lags, n))    # sum a[k] b[k + lag]
        self._lag_a = np.zeros((lags, n))     # the a and b of those pairs, and their count
        self._lag_b = np.zeros((lags, n))
        self._lag_n = np.zeros(lags)

    def update(self, dt_s, vehicle, simulator, still=None):
        """Add samples: ``dt_s`` (N,) intervals (s), ``vehicle`` and ``simulator`` (N, 6);
        ``still`` (N, 6), what the occupant of a platform standing still perceives at those
        samples (default: the constant ``still`` of the constructor)."""
        a = np.asarray(vehicle, dtype=float)
        b = np.asarray(simulator, dtype=float)
        still = self.still if still is None else np.asarray(still, dtype=float)
        if a.shape[0] == 0:
            return
        dt = np.asarray(dt_s, dtype=float).reshape(-1)
        if self.n == 0:
            dt = dt.copy()
            dt[0] = 0.0          # the first sample closes no interval
            # sums about the first sample keep the variance exact for signals with a large
            # mean (specific force z is ~ 9.81 with small variations)
            self._shift = (a[0].copy(), b[0].copy())
        dev_a = a - still
        dev_b = b - still
        self._sq += dt @ (a - b) ** 2
        self._sq_still += dt @ dev_a ** 2
        false = false_cue(dev_a, dev_b, self.thresholds)
        self._false += dt @ false
        self._false_any += [dt @ false[:, :3].any(axis=1), dt @ false[:, 3:].any(axis=1)]
        a = a - self._shift[0]
        b = b - self._shift[1]
        self.duration_s += float(dt.sum())
        self._sums += np.stack([a.sum(0), b.sum(0), (a * a).sum(0), (b * b).sum(0),
                                (a * b).sum(0)])
        if self.max_lag is None:
            if self.n + a.shape[0] < 2:
                self._hist_a = a.copy()     # wait for an interval to size the delay search
                self._hist_b = b.copy()
                self.n += a.shape[0]
                return
            self._allocate(float(dt[1] if self.n == 0 else dt[0]))
            # the waiting samples have had no pairs yet: count them as new
            pending = self._hist_a, self._hist_b
            self._hist_a, self._hist_b = pending[0][:0], pending[1][:0]
            self._lags(np.vstack([pending[0], a]), np.vstack([pending[1], b]))
        else:
            self._lags(a, b)
        self.n += len(dt)

    def _lags(self, a, b):
        # pairs (a[j], b[j + lag]) with at least one new member: those of history and block
        # together, less those of the history alone (counted before)
        hist = self._hist_a, self._hist_b
        full_a = np.vstack([hist[0], a])
        full_b = np.vstack([hist[1], b])
        sums = _pair_sums(full_a, full_b, self.max_lag)
        if hist[0].shape[0]:
            sums = [x - y for x, y in zip(sums, _pair_sums(*hist, self.max_lag))]
        self._lag_ab += sums[0]
        self._lag_a += sums[1]
        self._lag_b += sums[2]
        self._lag_n += sums[3]
        keep = min(self.max_lag, full_a.shape[0])
        self._hist_a = full_a[full_a.shape[0] - keep:].copy()
        self._hist_b = full_b[full_b.shape[0] - keep:].copy()

    def _delays(self):
        if self.max_lag is None:
            return np.zeros(self.still.size), [0.0, 0.0]
        nl = np.maximum(self._lag_n, 1.0)[:, None]
        cov = self._lag_ab / nl - (self._lag_a / nl) * (self._lag_b / nl)
        cov = np.where(self._lag_n[:, None] > 0, cov, -np.inf)
        interval = self.duration_s / max(self.n - 1, 1)
        lags = np.arange(-self.max_lag, self.max_lag + 1) * interval
        per_axis = lags[np.argmax(cov, axis=0)]
        combined = [float(lags[np.argmax(cov[:, s].sum(axis=1))])
                    for s in (slice(0, 3), slice(3, 6))]
        return per_axis, combined

    def result(self):
        """The :class:`Fidelity` of what has been added."""
        n = max(self.n, 1)
        sa, sb, saa, sbb, sab = self._sums
        var_a = saa - sa * sa / n
        var_b = sbb - sb * sb / n
        cov = sab - sa * sb / n
        dur = self.duration_s
        mse = self._sq / dur if dur > 0 else np.zeros_like(self._sq)
        still = self._sq_still / dur if dur > 0 else np.zeros_like(self._sq)
        false = self._false / dur if dur > 0 else np.zeros_like(self._false)
        false_any = self._false_any / dur if dur > 0 else np.zeros(2)
        corr = _corr(cov, var_a, var_b)
        combined = [float(_corr(cov[s].sum(), var_a[s].sum(), var_b[s].sum()))
                    for s in (slice(0, 3), slice(3, 6))]
        delay, delay_combined = self._delays()
        delay_bound = (self.max_lag * self.duration_s / max(self.n - 1, 1)
                       if self.max_lag else self.max_lag_s)
        return Fidelity(mse, corr, float(mse[:3].sum()), float(mse[3:].sum()), combined[0],
                        combined[1], dur, self.n, still, float(still[:3].sum()),
                        float(still[3:].sum()), delay, delay_combined[0], delay_combined[1],
                        false, float(false_any[0]), float(false_any[1]),
                        float(delay_bound))


def _pair_sums(a, b, max_lag):
    """Over the pairs ``(a[j], b[j + lag])`` of one block, for lag in ``-max_lag..max_lag``:
    the sums of ``a b``, of ``a``, of ``b`` per column, and the pair count (FFT correlation)."""
    m, n = a.shape
    lags = np.arange(-max_lag, max_lag + 1)
    corr = scipy.signal.fftconvolve(b, a[::-1], mode='full', axes=0) if m else None
    ab = np.zeros((lags.size, n))
    if m:
        # (b * reversed a)[m - 1 + lag] = sum_j a[j] b[j + lag]
        idx = m - 1 + lags
        ok = (idx >= 0) & (idx < 2 * m - 1)
        ab[ok] = corr[idx[ok]]
    ca = np.vstack([np.zeros((1, n)), np.cumsum(a, axis=0)])
    cb = np.vstack([np.zeros((1, n)), np.cumsum(b, axis=0)])
    count = np.clip(m - np.abs(lags), 0, None)
    pos = lags >= 0
    # lag >= 0: j in [0, m - lag); lag < 0: j in [-lag, m)
    lo_a = np.where(pos, 0, np.minimum(-lags, m))
    hi_a = np.where(pos, np.maximum(m - lags, 0), m)
    hi_a = np.maximum(hi_a, lo_a)
    sa = ca[hi_a] - ca[lo_a]
    lo_b = np.where(pos, np.minimum(lags, m), 0)
    hi_b = np.where(pos, m, np.maximum(m + lags, 0))
    hi_b = np.maximum(hi_b, lo_b)
    sb = cb[hi_b] - cb[lo_b]
    return ab, sa, sb, count.astype(float)


def actuator_usage(lengths_m, neutral_lengths_m):
    """``sum_i |l_i - l_i,neutral|`` per sample, metres, shape (N,) (the paper's Fig. 8).

    The paper's ``sum |l_i|`` is read as the actuators' excursion from neutral (their
    "elongation"): raw lengths would be dominated by the constant neutral length.
    """
    return np.abs(np.asarray(lengths_m) - np.asarray(neutral_lengths_m)).sum(axis=-1)
