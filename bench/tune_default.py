"""Tune the default classical washout across the bundled manoeuvres (how config/ was tuned).

The package's own tools: :func:`~washout_ros.core.chain.simulate` for every candidate and the
default ACPSO (:func:`~washout_ros.core.optimize.minimize`) over a box of the classical
filter's parameters. Training set: ``fig6`` and the bundled realistic manoeuvres
(``launch_brake``, ``lane_change``, ``slalom_rough``) at 100 Hz, each with the one-occupant
cabin (``config/washout.yaml``) and the SPAAG cabin (``config/spaag.yaml``, the driver as the
drive task's master). The held-out manoeuvres (``scenarios.HELD_OUT``) are never seen here.

Objective, lower is better (every term relative to the platform standing still):
``worst + 0.5 mean`` of the master's specific-force MSE ratio to standing still over the
training cases, plus ``0.5 max(excess_w, 0)``, the worst angular-velocity MSE in excess of the
standing platform's in units of ``(3 deg/s)^2`` (tilt coordination is felt as rotation; a ratio
would blow up on a manoeuvre with almost no rotation of its own)
and ``20 max(limited - 0.02, 0)`` per case for the share of samples the limits cut (the cueing,
not the limiter, must manage the workspace), the same for the *design envelope*
(:func:`envelope`: hard braking, then steady cornering with its yaw rate, the sustained
manoeuvres a washout must ride out inside the workspace; without it the tuning lets a sustained
curve run the platform into its limits, as a first run showed on the held-out
``brake_in_curve``: the tuning set has no sustained lateral force or yaw rate). The tilt
rate is bounded by the box at ``--max-tilt-rate-deg-s`` (default 4: Groen & Bles 2004 found
tilts up to about 3 deg/s go unnoticed; the paper's ref. 16, Dagdelen et al. 2009, uses 5).

Prints the best parameters as a ``ros__parameters`` fragment and the per-case ratios. Run:
``python bench/tune_default.py [--evals 1500] [--seed 0]`` (several minutes on 2 cores).
"""

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from washout_ros.core.chain import load_config, simulate  # noqa: E402
from washout_ros.core.optimize import minimize  # noqa: E402
from washout_ros.core.scenarios import make_scenario  # noqa: E402

TRAIN = ('fig6', 'launch_brake', 'lane_change', 'slalom_rough')
DEG = np.pi / 180.0
# (3 deg/s)^2: an angular-velocity MSE of one squared perception threshold
ANGULAR_UNIT = (3.0 * DEG) ** 2

# (field, index or None for all axes, low, high)
SPACE = [
    ('translation_scale', 0, 0.1, 1.0), ('translation_scale', 1, 0.1, 1.0),
    ('translation_scale', 2, 0.0, 1.0),
    ('translation_cutoff_rad_s', 0, 0.3, 6.0), ('translation_cutoff_rad_s', 1, 0.3, 6.0),
    ('translation_cutoff_rad_s', 2, 0.5, 10.0),
    ('translation_break_rad_s', None, 0.05, 1.5),
    ('translation_limit', 0, 0.3, 6.0), ('translation_limit', 1, 0.3, 6.0),
    ('translation_limit', 2, 0.3, 6.0),
    ('tilt_scale', 0, 0.0, 1.0), ('tilt_scale', 1, 0.0, 1.0),
    ('tilt_cutoff_rad_s', 0, 0.3, 8.0), ('tilt_cutoff_rad_s', 1, 0.3, 8.0),
    ('tilt_max_rate_rad_s', 0, 1.0 * DEG, None), ('tilt_max_rate_rad_s', 1, 1.0 * DEG, None),
    ('tilt_max_angle_rad', 0, 5.0 * DEG, 20.0 * DEG),
    ('tilt_max_angle_rad', 1, 5.0 * DEG, 20.0 * DEG),
    ('tilt_max_acceleration_rad_s2', 0, 2.0 * DEG, 40.0 * DEG),
    ('tilt_max_acceleration_rad_s2', 1, 2.0 * DEG, 40.0 * DEG),
    ('rotation_scale', 0, 0.0, 1.0), ('rotation_scale', 1, 0.0, 1.0),
    ('rotation_scale', 2, 0.0, 1.0),
    ('rotation_cutoff_rad_s', 0, 0.1, 4.0), ('rotation_cutoff_rad_s', 1, 0.1, 4.0),
    ('rotation_cutoff_rad_s', 2, 0.1, 4.0),
    ('rotation_limit', 0, 0.02, 1.0), ('rotation_limit', 1, 0.02, 1.0),
    ('rotation_limit', 2, 0.02, 1.0),
]


def params_from(base, x):
    changes = {}
    for (name, axis, _, _), value in zip(SPACE, x):
        arr = np.array(changes.get(name, getattr(base, name)), dtype=float)
        if axis is None:
            arr[:] = value
        else:
            arr[axis] = value
        changes[name] = arr
    return base.replace(**changes)


def envelope(rate_hz=100.0):
    """The design envelope, the sustained manoeuvres a classical washout must ride out inside
    the workspace: braking at 5 m/s^2 for 6 s, then steady cornering (ISO 4138: 20 m/s on a
    100 m radius, 4 m/s^2 lateral and a 0.2 rad/s yaw rate) for 8 s, each eased in and out over
    1 s. A design check, not a manoeuvre to reproduce."""
    t = np.arange(int(30.0 * rate_hz) + 1) / rate_hz

    def hold(start, end):
        ramp = np.clip(np.minimum(t - start, end - t), 0.0, 1.0)
        return 0.5 * (1.0 - np.cos(np.pi * ramp))
    f = np.zeros((t.size, 3))
    w = np.zeros((t.size, 3))
    f[:, 2] = 9.80665
    f[:, 0] = -5.0 * hold(1.0, 8.0)
    corner = hold(11.0, 20.0)
    f[:, 1] = 4.0 * corner
    w[:, 2] = 0.2 * corner
    return t, f, w


def cases(names, rate_hz=100.0):
    out = []
    for path, master in (('config/washout.yaml', 'driver'), ('config/spaag.yaml', 'driver')):
        config = load_config(os.path.join(ROOT, path))
        for name in names:
            s = make_scenario(name, rate_hz)
            out.append((f'{os.path.basename(path)}:{name}', config, master, s))
    return out


def evaluate(params, the_cases):
    """Per case: (ratio_f, ratio_w, limited share, correlation_f, max tilt rate, excess
    angular-velocity MSE over standing still in units of the squared 3 deg/s threshold)."""
    rows = []
    for _, config, master, s in the_cases:
        c = dataclasses.replace(config, washout=params)
        res = simulate(c, s.t, s.specific_force, s.angular_velocity)
        fid = res.fidelity[master]
        tilt_rate = np.abs(np.diff(res.washout.tilt, axis=0)).max(axis=0) / np.diff(s.t).min()
        excess_w = (fid.mse_angular_velocity - fid.still_mse_angular_velocity) / ANGULAR_UNIT
        rows.append((fid.ratio_specific_force, fid.ratio_angular_velocity,
                     res.limited_fraction, fid.correlation_specific_force,
                     float(tilt_rate.max()), excess_w))
    return np.array(rows)


def envelope_limited(params, config):
    t, f, w = envelope()
    res = simulate(dataclasses.replace(config, washout=params), t, f, w)
    return res.limited_share


def objective(rows, limited_envelope=0.0):
    rf, lim, excess_w = rows[:, 0], rows[:, 2], rows[:, 5]
    return (rf.max() + 0.5 * rf.mean() + 0.5 * max(excess_w.max(), 0.0)
            + 20.0 * np.maximum(lim - 0.02, 0.0).sum()
            + 20.0 * max(limited_envelope - 0.02, 0.0))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--evals', type=int, default=1500)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--max-tilt-rate-deg-s', type=float, default=4.0)
    args = ap.parse_args(argv)
    base = load_config(os.path.join(ROOT, 'config/washout.yaml')).washout
    lower = np.array([lo for _, _, lo, _ in SPACE])
    upper = np.array([args.max_tilt_rate_deg_s * DEG if hi is None else hi
                      for _, _, _, hi in SPACE])
    the_cases = cases(TRAIN)
    t0 = time.perf_counter()

    config = the_cases[0][1]

    def fitness(X):
        out = []
        for x in X:
            p = params_from(base, x)
            out.append(objective(evaluate(p, the_cases), envelope_limited(p, config)))
        return np.array(out)

    def progress(it, x, f):
        print(f'  iteration {it}: best {f:.4f} ({time.perf_counter() - t0:.0f} s)', flush=True)

    res = minimize(fitness, lower, upper, method='acpso', swarm_size=20, max_iter=10 ** 6,
                   max_evals=args.evals, seed=args.seed, callback=progress)
    best = params_from(base, res.x)
    rows = evaluate(best, the_cases)
    print(f'best objective {res.fun:.4f} after {res.nfev} evaluations')
    for (label, *_), row in zip(the_cases, rows):
        print(f'  {label:32s} ratio_f {row[0]:.3f} ratio_w {row[1]:.3f} limited {row[2]:.3f} '
              f'corr_f {row[3]:.3f} tilt {row[4] / DEG:.2f} deg/s excess_w {row[5]:.3f}')
    on_box = [f'{name}[{axis}]' for (name, axis, _, _), v, lo, hi in
              zip(SPACE, res.x, lower, upper) if min(v - lo, hi - v) < 1e-3 * (hi - lo)]
    print('on the box:', ', '.join(on_box) or 'none')
    print(f'design envelope: limits cut {100 * envelope_limited(best, config):.1f} % of samples')
    for f in dataclasses.fields(best):
        v = getattr(best, f.name)
        if isinstance(v, np.ndarray):
            print(f'{f.name}: [{", ".join(f"{x:.4g}" for x in v)}]')
    return 0


if __name__ == '__main__':
    sys.exit(main())
