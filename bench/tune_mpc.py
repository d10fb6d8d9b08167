"""Tune the model predictive cueing's defaults on the tuning set (how ``mpc.*`` was chosen).

Random search (a fixed seed; log-uniform draws) over a group of the MPC parameters that
decided its figures in ``bench/cueing_quality.py``: ``--group split`` (the default) the
frequency split per group of axes (``split_hz``: x and y; z; roll and pitch; yaw), the weight
on the perceived angular-velocity error, the prediction cutoff and the terminal weight;
``--group weights`` the weights on the specific-force error, the home pull and the input in
surge and sway, the horizon and the decay of the held prediction; ``--group persistence``
the persistence of the prediction; ``--group age`` its age (the surge and sway gains and the
sway onset; the shipped values came from ``--sweep``, README, *What is still building*: this
objective prices the age's rotation above its specific force). Every candidate runs the whole
chain (:func:`~washout_ros.core.chain.simulate`, ``method='mpc'``, the live prediction) on
the tuning set (``fig6``, ``scenarios.REALISTIC`` and, for the two kinds those lack, a curve
and a rough motorway from the corpus's training seeds, ``cornering_1`` and ``motorway_rough_1``,
:func:`~washout_ros.core.scenarios.corpus_scenario`; 100 Hz) in the one-occupant and the SPAAG
cabin; the held-out manoeuvres (``scenarios.HELD_OUT``) are never seen.

Objective, lower is better, relative to the shipped classical default in the same cabin: the
worst over the cases of the driver's specific-force MSE ratio to the default's plus half their
mean (the worst alone is pinned by the SPAAG's rough motorway, whose heave no MPC tuning
changes, and left every other case unpriced), plus
``0.2 max(0, w - 1)`` with ``w`` the worst angular-velocity MSE ratio to the default's (the
issue asks for no worse), plus ``20 max(0, limited - 0.01)`` (the limiter after the MPC may
cut at most 1 % of samples). Prints the best candidates and, for the best, the held-out
ratios (to look at, not to choose by). Run: ``python bench/tune_mpc.py [--candidates 48]
[--workers 2] [--group split|weights] [--around]`` (about a minute per 6 candidates on 2
cores); ``--around``
searches within a factor of 1.5 of the shipped values (the second, local stage).
``--sweep NAME V1 V2 ...`` instead runs the shipped values with one candidate name (a key of
``PARAMETERS``) set to each value, on both sets, and prints every case's ratios: how one
weight trades specific force against angular velocity.
"""

import argparse
import dataclasses
import multiprocessing
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from washout_ros.core.chain import load_config, simulate  # noqa: E402
from washout_ros.core.scenarios import (  # noqa: E402
    CORPUS_KINDS,
    corpus_scenario,
    HELD_OUT,
    make_scenario,
    REALISTIC,
)

#: the corpus's training seeds of the kinds the bundled tuning set lacks (until this release
#: it had no curve and no rough motorway, and the surge and sway split was tuned without one)
TUNING = ('fig6',) + REALISTIC + ('cornering_1', 'motorway_rough_1')
CABINS = ('config/washout.yaml', 'config/spaag.yaml')
#: the groups of parameters searched, name -> (low, high), drawn log-uniform; the first stage
#: searched ``split``, the second ``weights`` about its result
GROUPS = {
    'split': {'split_xy_hz': (0.5, 3.0), 'split_z_hz': (0.02, 3.0), 'split_rp_hz': (0.02, 3.0),
              'split_yaw_hz': (0.02, 3.0), 'weight_w': (1.0, 50.0), 'cutoff_hz': (0.15, 0.6),
              'terminal': (0.3, 3.0)},
    'weights': {'weight_f_xy': (0.3, 3.0), 'weight_pos_xy': (0.1, 10.0),
                'weight_vel_xy': (0.1, 10.0), 'weight_acc_xy': (0.005, 0.5),
                'horizon_s': (0.6, 3.0), 'decay_s': (0.1, 3.0)},
    'persistence': {'persistence_s': (1.0, 5.0), 'persistence_share': (0.2, 1.0)},
    'age': {'age_gain_x': (0.1, 2.0), 'age_gain_y': (0.1, 3.0), 'age_onset_y': (1.0, 4.0)},
}


#: candidate name -> (MpcParameters field, the indices it sets; None: a number)
PARAMETERS = {
    'split_xy_hz': ('split_hz', (0, 1)), 'split_z_hz': ('split_hz', (2,)),
    'split_rp_hz': ('split_hz', (3, 4)), 'split_yaw_hz': ('split_hz', (5,)),
    'weight_w': ('weight_angular_velocity', (0, 1, 2)),
    'cutoff_hz': ('prediction_cutoff_hz', None), 'terminal': ('terminal_weight', None),
    'weight_f_xy': ('weight_specific_force', (0, 1)), 'weight_pos_xy': ('weight_position', (0, 1)),
    'weight_vel_xy': ('weight_velocity', (0, 1)),
    'weight_acc_xy': ('weight_acceleration', (0, 1)),
    'horizon_s': ('horizon_s', None), 'decay_s': ('prediction_decay_s', None),
    'persistence_s': ('prediction_persistence_s', None),
    'persistence_share': ('prediction_persistence_share', None),
    'age_gain_x': ('prediction_age_gain', (0,)), 'age_gain_y': ('prediction_age_gain', (1,)),
    'age_onset_y': ('prediction_age_onset_s', (1,)),
}


def mpc_of(m, x):
    """The MPC parameters ``m`` with the candidate ``x``'s values (any group's names)."""
    for name, value in x.items():
        field, idx = PARAMETERS[name]
        if idx is not None:
            arr = np.array(getattr(m, field), dtype=float)
            arr[list(idx)] = value
            value = arr
        m = m.replace(**{field: value})
    return m


def scenario(name):
    """A bundled manoeuvre, or ``<kind>_<seed>`` of the corpus."""
    kind, _, seed = name.rpartition('_')
    if kind in CORPUS_KINDS and seed.isdigit():
        return corpus_scenario(kind, int(seed), 100.0)
    return make_scenario(name, 100.0)


def _cases(names):
    return [(s, c) for s in names for c in CABINS]


_DEFAULTS = {}


def _default(scen, cabin):
    key = (scen, cabin)
    if key not in _DEFAULTS:
        s = scenario(scen)
        r = simulate(load_config(os.path.join(ROOT, cabin)), s.t, s.specific_force,
                     s.angular_velocity).fidelity['driver']
        _DEFAULTS[key] = (r.mse_specific_force, r.mse_angular_velocity)
    return _DEFAULTS[key]


def evaluate(job):
    """Ratios to the default per case: (f, w, limited) for every (scenario, cabin)."""
    x, names = job
    out = []
    for scen, cabin in _cases(names):
        s = scenario(scen)
        config = load_config(os.path.join(ROOT, cabin))
        config = dataclasses.replace(config, mpc=mpc_of(config.mpc, x))
        res = simulate(config, s.t, s.specific_force, s.angular_velocity, method='mpc')
        fid = res.fidelity['driver']
        f0, w0 = _default(scen, cabin)
        out.append((fid.mse_specific_force / f0, fid.mse_angular_velocity / w0,
                    res.limited_share))
    return out


def objective(ratios):
    r = np.array(ratios)
    return float(r[:, 0].max() + 0.5 * r[:, 0].mean() + 0.2 * max(0.0, r[:, 1].max() - 1.0)
                 + 20.0 * max(0.0, r[:, 2].max() - 0.01))


def draw(rng, n, box, around=None):
    """``n`` candidates log-uniform over ``box``, or within a factor of 1.5 of the candidate
    ``around`` (a local search about the shipped values)."""
    def bounds(k):
        return box[k] if around is None else (around[k] / 1.5, around[k] * 1.5)
    return [{k: float(np.exp(rng.uniform(*np.log(bounds(k))))) for k in box} for _ in range(n)]


def current(box):
    """The shipped values of the names of ``box``."""
    m = load_config(os.path.join(ROOT, CABINS[0])).mpc
    out = {}
    for name in box:
        field, idx = PARAMETERS[name]
        value = getattr(m, field)
        out[name] = float(value if idx is None else value[idx[0]])
    return out


def show(x):
    return ' '.join(f'{k}={v:.3g}' for k, v in x.items())


def sweep(name, values, workers):
    """One parameter through ``values``, the rest as shipped: the specific-force and
    angular-velocity MSE ratios to the classical default per case, both sets."""
    if name not in PARAMETERS:
        raise SystemExit(f'--sweep: unknown name {name!r}; one of {", ".join(PARAMETERS)}')
    xs = [{name: v} for v in values]
    with multiprocessing.Pool(workers) as pool:
        tuning = pool.map(evaluate, [(x, TUNING) for x in xs], chunksize=1)
        held = pool.map(evaluate, [(x, HELD_OUT) for x in xs], chunksize=1)
    print('cases: ' + ', '.join(f'{s}/{os.path.basename(c)[:5]}'
                                for s, c in _cases(TUNING + HELD_OUT)))
    for x, a, b in zip(xs, tuning, held):
        r = np.array(a + b)
        print(f'{show(x)}: worst_f={r[:, 0].max():.3f} worst_w={r[:, 1].max():.3f} '
              f'limited={r[:, 2].max():.4f}')
        print('  f ratios ' + ' '.join(f'{v:.2f}' for v in r[:, 0]))
        print('  w ratios ' + ' '.join(f'{v:.2f}' for v in r[:, 1]))
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--candidates', type=int, default=48)
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--around', action='store_true',
                    help='draw within a factor of 1.5 of the shipped values (a local search)')
    ap.add_argument('--group', choices=sorted(GROUPS), default='split',
                    help='which parameters to search (default: split)')
    ap.add_argument('--sweep', nargs='+', metavar=('NAME', 'VALUE'),
                    help='instead of a search: the shipped values with the candidate name NAME '
                         'set to each VALUE in turn, on the tuning and the held-out set '
                         '(e.g. --sweep weight_w 9.9 30 100)')
    args = ap.parse_args(argv)
    if args.sweep:
        return sweep(args.sweep[0], [float(v) for v in args.sweep[1:]], args.workers)
    box = GROUPS[args.group]
    xs = [current(box)] + draw(np.random.default_rng(args.seed), args.candidates, box,
                               current(box) if args.around else None)
    with multiprocessing.Pool(args.workers) as pool:
        ratios = pool.map(evaluate, [(x, TUNING) for x in xs], chunksize=1)
        scored = sorted(zip([objective(r) for r in ratios], range(len(xs))))
        print('cases: ' + ', '.join(f'{s}/{os.path.basename(c)[:5]}'
                                    for s, c in _cases(TUNING)))
        for score, i in scored[:8]:
            r = np.array(ratios[i])
            tag = ' (the shipped defaults)' if i == 0 else ''
            print(f'objective={score:.3f} worst_f={r[:, 0].max():.3f} worst_w={r[:, 1].max():.2f}'
                  f' limited={r[:, 2].max():.4f} {show(xs[i])}{tag}')
            print('  f ratios ' + ' '.join(f'{v:.2f}' for v in r[:, 0]))
        best = xs[scored[0][1]]
        held = np.array(pool.map(evaluate, [(best, HELD_OUT)])[0])
    print('held out (' + ', '.join(f'{s}/{os.path.basename(c)[:5]}'
                                   for s, c in _cases(HELD_OUT)) + ')')
    print('  f ratios ' + ' '.join(f'{v:.2f}' for v in held[:, 0])
          + '  w ratios ' + ' '.join(f'{v:.2f}' for v in held[:, 1]))
    print(f'best_objective={scored[0][0]:.3f} shipped_objective={objective(ratios[0]):.3f} '
          f'heldout_worst_f={held[:, 0].max():.3f} {show(best)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
