"""Optimisers on the washout-position fitness: best value over seeds at a fixed budget.

Problems: the ``fig6`` scenario and the ``lane_change`` manoeuvre (20 s at 100 Hz), each in
single-occupant mode (``config/washout.yaml``, eq. 9) and in multi-occupant mode
(``config/spaag.yaml``, drive task, eqs. 10-13), the fitness of
:class:`~washout_ros.core.fitness.WashoutFitness` over the configured search box.

Methods, each with a budget of 1,500 fitness rows and seeds 0-9:
``acpso`` (default), ``acpso-paper``, ``pso`` (:func:`~washout_ros.core.optimize.minimize`,
swarm of 30 as in the config, iterations until the budget is spent);
``de``: ``scipy.optimize.differential_evolution(vectorized=True, updating='deferred',
polish=False, tol=0)``, 30 members (``popsize=10``), ``maxiter=49`` (30 x 50 = 1,500 rows), the
counting wrapper returning ``+inf`` beyond the budget; ``pyswarms`` (GlobalBestPSO, 30 particles,
50 iterations) only if it is importable (it is not installed by the project).

Success: a run's best value is within 0.1 % of the best value any method found on that problem
(also counted at 1e-5, which separates the methods better on this smooth landscape).
Prints median and worst best-fitness and the success count per method and problem; ends with one
summary line of name=value pairs. ``target_met``: acpso succeeded on every seed of every problem
with a median no worse than de's (to within ``MEDIAN_TOL``, 1e-9 of f*).

With ``--cotune``: the co-tuning problem instead (``config/washout.yaml`` with
``config/cotune.yaml``, 14 coordinates, worst case over the lane change and the rough slalom),
``acpso`` against ``de`` at ``--budget`` evaluations (400) per run, seeds 0-9; DE's population
about 30 members whatever the dimension (``popsize = 30 // D``).

Run: ``python bench/optimisers.py [--seeds 10]`` from the package root (a few minutes);
``python bench/optimisers.py --cotune`` (about 10 minutes).
"""

import argparse
import os
import sys
import time

import scipy.optimize

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

# BLAS on one thread, before numpy loads it: the fitness's matrices are tiny, and OpenBLAS's idle
# threads spin on the cores the swarm kernel needs (launcher.single_threaded_maths)
from washout_ros.nodes.launcher import single_threaded_maths  # noqa: E402

single_threaded_maths()

import numpy as np  # noqa: E402

# the budget-enforcing wrapper is the synthetic benchmark's (same folder, on sys.path[0])
from optimisers_synthetic import Counted  # noqa: E402

from washout_ros.core import config as cfg  # noqa: E402
from washout_ros.core.chain import load_config  # noqa: E402
from washout_ros.core.config import default_config_path  # noqa: E402
from washout_ros.core.fitness import (  # noqa: E402
    fitness_settings,
    load_fitness_settings,
    WashoutFitness,
)
from washout_ros.core.optimize import minimize  # noqa: E402
from washout_ros.core.scenarios import make_scenario  # noqa: E402
from washout_ros.core.tuning import TuningFitness  # noqa: E402

BUDGET = 1500
REL_TOL = 1e-3
# A stricter count as well: the whole gain over the common position is ~1.5 % of F on fig6, so
# 0.1 % of F does not separate nearby points of the basin.
TIGHT_TOL = 1e-5
# "Median at least as good as de's", to within 1e-9 of f: both converge to ~1e-10, and 1e-9 of F
# is a change of the washout position of about 0.1 mm (F rises by ~0.04 over 0.3 m).
MEDIAN_TOL = 1e-9
SWARM = 30


def run_swarm(method, fit, seed, budget=BUDGET):
    counted = Counted(fit, budget)
    res = minimize(counted, fit.lower, fit.upper, method=method, swarm_size=SWARM,
                   max_iter=10 ** 6, max_evals=budget, seed=seed)
    assert counted.nfev == res.nfev <= budget
    return res.fun


def run_de(fit, seed, budget=BUDGET):
    # scipy's popsize multiplies the dimension: about SWARM members whatever the dimension
    counted = Counted(fit, budget)
    dims = fit.lower.size
    popsize = max(1, SWARM // dims)
    scipy.optimize.differential_evolution(
        lambda xt: counted(np.ascontiguousarray(xt.T)), list(zip(fit.lower, fit.upper)),
        popsize=popsize, maxiter=budget // (popsize * dims) - 1, tol=0.0, atol=0.0,
        polish=False, vectorized=True, updating='deferred', rng=np.random.default_rng(seed))
    assert counted.nfev <= budget
    return counted.best


def cotune_problem():
    """Co-tuning: ``config/washout.yaml`` with ``config/cotune.yaml`` (14 coordinates), worst
    case over the bundled lane change and rough slalom (20 s at 100 Hz)."""
    params = cfg.load_parameters(default_config_path())
    params.update(cfg.load_parameters(default_config_path('cotune.yaml')))
    trajs = [(sc.t, sc.specific_force, sc.angular_velocity)
             for sc in (make_scenario(n, 100.0, 20.0) for n in ('lane_change', 'slalom_rough'))]
    return TuningFitness(params, trajs, aggregate='worst', settings=fitness_settings(params))


def main_cotune(seeds, budget):
    """ACPSO against differential evolution on the co-tuning problem, equal budget."""
    fit = cotune_problem()
    t0 = time.perf_counter()
    vals = {'acpso': np.array([run_swarm('acpso', fit, s, budget) for s in seeds]),
            'de': np.array([run_de(fit, s, budget) for s in seeds])}
    f_star = min(v.min() for v in vals.values())
    configured = float(fit(fit.reference_point[None])[0])
    print(f'co-tuning, {fit.lower.size} coordinates ({", ".join(fit.labels)}), worst case over '
          f'lane_change and slalom_rough, {budget} evaluations, seeds 0-{len(seeds) - 1}: '
          f'f* = {f_star:.5f} (configured tuning: {configured:.5f})')
    for m, v in vals.items():
        ok = int(np.sum(v <= f_star * (1.0 + REL_TOL)))
        print(f'  {m:6s} median {np.median(v):.5f} worst {v.max():.5f} best {v.min():.5f} '
              f'within 0.1 % of f*: {ok}/{len(v)}')
    gap = (np.median(vals['acpso']) - np.median(vals['de'])) / abs(f_star)
    print(f'cotune budget={budget} seeds={len(seeds)} acpso_median={np.median(vals["acpso"]):.5f} '
          f'de_median={np.median(vals["de"]):.5f} median_gap_vs_de={gap:+.3e} '
          f'configured={configured:.5f} elapsed_s={time.perf_counter() - t0:.1f}')
    return 0


def pyswarms_runner():
    try:
        import pyswarms
    except ImportError:
        return None

    def run(fit, seed):
        np.random.seed(seed)
        counted = Counted(fit, BUDGET)
        opt = pyswarms.single.GlobalBestPSO(SWARM, 3, {'c1': 1.5, 'c2': 1.5, 'w': 0.7},
                                            bounds=(fit.lower, fit.upper))
        opt.optimize(counted, iters=BUDGET // SWARM, verbose=False)
        return counted.best
    return run


def problems():
    out = {}
    for scen in ('fig6', 'lane_change'):
        sc = make_scenario(scen, 100.0, 20.0)
        traj = [(sc.t, sc.specific_force, sc.angular_velocity)]
        for mode, name in (('single', 'washout.yaml'), ('multi', 'spaag.yaml')):
            path = default_config_path(name)
            out[f'{scen}.{mode}'] = WashoutFitness(load_config(path), traj, mode=mode,
                                                   task='drive',
                                                   settings=load_fitness_settings(path))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seeds', type=int, default=10, help='runs per method (10)')
    parser.add_argument('--cotune', action='store_true',
                        help='the co-tuning problem instead (acpso against de)')
    parser.add_argument('--budget', type=int, default=400,
                        help='evaluations per run of --cotune (400)')
    args = parser.parse_args(argv)
    seeds = range(args.seeds)
    if args.cotune:
        return main_cotune(seeds, args.budget)
    methods = {'acpso': lambda f, s: run_swarm('acpso', f, s),
               'acpso-paper': lambda f, s: run_swarm('acpso-paper', f, s),
               'pso': lambda f, s: run_swarm('pso', f, s),
               'de': run_de}
    ps = pyswarms_runner()
    if ps is not None:
        methods['pyswarms'] = ps
    else:
        print('pyswarms not importable: skipped')
    t0 = time.perf_counter()
    summary = {}
    target_met = True
    for pname, fit in problems().items():
        vals = {m: np.array([run(fit, s) for s in seeds]) for m, run in methods.items()}
        f_star = min(v.min() for v in vals.values())
        tol = REL_TOL * abs(f_star)
        common = fit.common_fitness()
        print(f'\n{pname}: f* = {f_star:.6f} (common position {common:.6f}), success if '
              f'f <= f* + {tol:.2g}')
        print(f'  {"method":12s} {"median":>10s} {"worst":>10s} {"success":>8s} '
              f'{"within 1e-5":>12s}')
        for m, v in vals.items():
            ok = int(np.sum(v <= f_star + tol))
            tight = int(np.sum(v <= f_star + TIGHT_TOL * abs(f_star)))
            print(f'  {m:12s} {np.median(v):10.6f} {v.max():10.6f} {ok:>5d}/{len(v):<2d} '
                  f'{tight:>9d}/{len(v):<2d}')
            summary[f'{pname}.{m}.success'] = ok
            summary[f'{pname}.{m}.tight'] = tight
            summary[f'{pname}.{m}.median'] = float(np.median(v))
        a = vals['acpso']
        gap = (np.median(a) - np.median(vals['de'])) / abs(f_star)
        print(f'  acpso median - de median: {gap:+.2e} of f*')
        summary[f'{pname}.median_gap_vs_de'] = float(gap)
        target_met &= bool(np.all(a <= f_star + tol)) and gap <= MEDIAN_TOL
    print()
    print(' '.join([f'budget={BUDGET}', f'seeds={len(seeds)}', f'target_met={target_met}']
                   + [f'{k}={v:.6g}' if isinstance(v, float) else f'{k}={v}'
                      for k, v in summary.items()]
                   + [f'elapsed_s={time.perf_counter() - t0:.1f}']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
