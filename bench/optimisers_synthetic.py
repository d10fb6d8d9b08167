"""Compare pso / acpso / acpso-paper / differential evolution on 3-D synthetic landscapes.

The washout position fitness (eqs. 9-13) is a smooth bowl over a 3-D box in metres with small
ripples (from the barrier and correlation terms) and an optimum often near, or on, a face of
the box (the paper's Table 1 optima sit at x ~ 1.96-1.98 m). The landscapes imitate that, plus
two classics:

``bowl_ripple``
    ``sum(4 u^2 + 0.05 (1 - cos(16 pi u)))`` with ``u = (x - s) / width``, box
    [0, 2] x [-1, 1] x [0, 1] m, optimum ``s = (1.93, 0.26, 0.59)`` near the x face; the ripple
    makes local minima wherever ``|u| < 0.31`` in a dimension.
``bowl_ripple_edge``
    The same with ``s_x = 2.05`` outside the box: the optimum lies on the face ``x = 2``.
``rastrigin``
    Shifted Rastrigin, ``10 D + sum(y^2 - 10 cos(2 pi y))``, ``y = x - (1.2, -2.3, 3.1)``, box
    [-5.12, 5.12]^3 (shifted, so a search biased to the centre gains nothing).
``rosenbrock``
    ``sum(100 (x_{d+1} - x_d^2)^2 + (1 - x_d)^2)``, box [-2.048, 2.048]^3, optimum (1, 1, 1).

Every method gets exactly ``BUDGET`` fitness rows per run, counted by a wrapper. The swarms run
with their default settings (swarm size 13 for D = 3) and ``max_iter`` large, so that the
budget is what stops them. Differential evolution is
``scipy.optimize.differential_evolution(vectorized=True, updating='deferred', polish=False,
tol=0)`` (polishing would spend evaluations outside the budget; ``tol=0`` lets it use the whole
budget), ``de`` with ``popsize=10`` (30 members) and ``maxiter=49`` (30 x 50 = 1,500 rows),
``de15`` with ``popsize=5`` (15 members) and ``maxiter=99``; the counting wrapper would return
``+inf`` beyond the budget but is never reached. The target is judged against ``de``; ``de15``
is shown because a smaller population does better on some landscapes (Rosenbrock).

Success ("in the best basin"): a run's best value ``f`` is within
``max(1e-3 |f*|, 1e-3)`` of ``f*``, the best value any method found on that landscape over all
seeds: 0.1 % relative, with an absolute floor of 1e-3 for landscapes whose optimum is 0 (the
nearest local minimum of each landscape is at least 0.02 above its global minimum, so the floor
still separates basins; on Rosenbrock, a single basin, it measures convergence).

Measured (acpso as changed on the ACPSO budget rules, see ``_ACPSO`` in
``washout_ros/core/optimize.py``; successes over seeds 0-29 at 1,500 evaluations, acpso / de):
bowl_ripple 30/30 / 30/30 (medians 5.6e-12 / 8.5e-10), bowl_ripple_edge 30/30 / 9/30,
rastrigin 29/30 / 16/30 (1.5e-7 / 3.9e-4), rosenbrock 29/30 / 28/30 (2.0e-10 / 5.9e-5). With 10
seeds acpso is 10, 10, 9, 9 of 10, so ``target_met=False``: a Rastrigin run (0.995, one
coordinate one basin off) and a Rosenbrock run (0.21, still in the valley) miss. The previous
acpso had 30, 30, 22, 27 of 30 (10, 10, 8, 9 of 10).

Run: ``python bench/optimisers_synthetic.py [--seeds 10] [--budget 1500]`` from the package
root (a few seconds for 10 seeds). ``target_met`` in the summary line says whether ``acpso``
was in the best basin on every seed of every landscape with a median no worse than ``de``'s.
"""

import argparse
import sys
import time

import numpy as np
import scipy.optimize

from washout_ros.core.optimize import minimize

BUDGET = 1500
SEEDS = range(10)
REL_TOL = 1e-3
ABS_TOL = 1e-3


def bowl_ripple(optimum):
    lower = np.array([0.0, -1.0, 0.0])
    upper = np.array([2.0, 1.0, 1.0])
    s = np.asarray(optimum, dtype=float)

    def f(x):
        u = (x - s) / (upper - lower)
        return np.sum(4.0 * u ** 2 + 0.05 * (1.0 - np.cos(16.0 * np.pi * u)), axis=1)
    return f, lower, upper


def rastrigin():
    shift = np.array([1.2, -2.3, 3.1])

    def f(x):
        y = x - shift
        return 10.0 * x.shape[1] + np.sum(y ** 2 - 10.0 * np.cos(2.0 * np.pi * y), axis=1)
    return f, np.full(3, -5.12), np.full(3, 5.12)


def rosenbrock():
    def f(x):
        return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=1)
    return f, np.full(3, -2.048), np.full(3, 2.048)


LANDSCAPES = {
    'bowl_ripple': bowl_ripple([1.93, 0.26, 0.59]),
    'bowl_ripple_edge': bowl_ripple([2.05, 0.26, 0.59]),
    'rastrigin': rastrigin(),
    'rosenbrock': rosenbrock(),
}


class Counted:
    """Fitness on (n, D) rows that counts them and returns +inf beyond the budget."""

    def __init__(self, f, budget):
        self.f = f
        self.budget = budget
        self.nfev = 0
        self.best = np.inf

    def __call__(self, x):
        out = np.full(x.shape[0], np.inf)
        k = max(0, min(x.shape[0], self.budget - self.nfev))
        if k:
            out[:k] = self.f(x[:k])
            self.nfev += k
            self.best = min(self.best, float(out[:k].min()))
        return out


def run_swarm(method, f, lower, upper, seed):
    counted = Counted(f, BUDGET)
    res = minimize(counted, lower, upper, method=method, max_iter=10 ** 6, max_evals=BUDGET,
                   seed=seed)
    assert counted.nfev == res.nfev <= BUDGET
    return res.fun, counted.nfev


def run_de(f, lower, upper, seed, members=30):
    counted = Counted(f, BUDGET)
    popsize = members // lower.size
    maxiter = BUDGET // (popsize * lower.size) - 1
    scipy.optimize.differential_evolution(
        lambda xt: counted(np.ascontiguousarray(xt.T)), list(zip(lower, upper)),
        popsize=popsize, maxiter=maxiter, tol=0.0, atol=0.0, polish=False, vectorized=True,
        updating='deferred', rng=np.random.default_rng(seed))
    return counted.best, counted.nfev


METHODS = {
    'pso': lambda f, lo, hi, s: run_swarm('pso', f, lo, hi, s),
    'acpso': lambda f, lo, hi, s: run_swarm('acpso', f, lo, hi, s),
    'acpso-paper': lambda f, lo, hi, s: run_swarm('acpso-paper', f, lo, hi, s),
    'de': run_de,
    'de15': lambda f, lo, hi, s: run_de(f, lo, hi, s, members=15),
}


def main(argv=None):
    global BUDGET, SEEDS
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seeds', type=int, default=len(SEEDS), help='runs per method (10)')
    parser.add_argument('--budget', type=int, default=BUDGET, help='evaluations per run (1500)')
    args = parser.parse_args(argv)
    BUDGET, SEEDS = args.budget, range(args.seeds)
    t0 = time.perf_counter()
    results = {}
    for lname, (f, lower, upper) in LANDSCAPES.items():
        for mname, run in METHODS.items():
            vals, evals = zip(*(run(f, lower, upper, seed) for seed in SEEDS))
            results[lname, mname] = (np.array(vals), max(evals))
    summary = {}
    target_met = True
    for lname in LANDSCAPES:
        f_star = min(results[lname, m][0].min() for m in METHODS)
        tol = max(REL_TOL * abs(f_star), ABS_TOL)
        print(f'\n{lname}: best found f* = {f_star:.6g}, success if f <= f* + {tol:.3g}')
        print(f'  {"method":12s} {"median":>12s} {"worst":>12s} {"success":>8s} {"max nfev":>9s}')
        for mname in METHODS:
            vals, max_evals = results[lname, mname]
            ok = int(np.sum(vals <= f_star + tol))
            print(f'  {mname:12s} {np.median(vals):12.5g} {vals.max():12.5g} '
                  f'{ok:>5d}/{len(vals):<2d} {max_evals:9d}')
            summary[f'{lname}.{mname}.success'] = ok
            summary[f'{lname}.{mname}.median'] = float(np.median(vals))
        acpso, de = results[lname, 'acpso'][0], results[lname, 'de'][0]
        target_met &= bool(np.all(acpso <= f_star + tol)) and np.median(acpso) <= np.median(de)
    elapsed = time.perf_counter() - t0
    print()
    print(' '.join([f'budget={BUDGET}', f'seeds={len(SEEDS)}', f'target_met={target_met}']
                   + [f'{k}={v:.3g}' if isinstance(v, float) else f'{k}={v}'
                      for k, v in summary.items()] + [f'elapsed_s={elapsed:.1f}']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
