"""Where the optimal washout position lies, and what of it the motion determines.

For each bundled scenario (100 Hz, its full length) and fitness mode: the default optimiser of
the config (ACPSO, 1,500 evaluations, seed 0) over the search box (the cabin, grown by 0, 1 or
3 m to see whether the optimum follows the box), then
:func:`washout_ros.core.optimize.settle`. Printed per row: the optimum as found and settled, its
fitness beside the common position's, the coordinates held at the common position (flat within
``optimizer.flat_tolerance``), those on a wall of the box, and the per-coordinate sensitivity.
An optimum that moves when the box grows, or sits on a wall, is the box's, not the fitness's.

Then the task-led model (eqs. 10-13) on the SPAAG scenarios whose stations feel different
motion (``firing_halt``, ``hull_rocking``): the drive, command and fire optima, and each crew
member's perceived specific-force MSE (from ``simulate()``) at each of them, beside the common
position's. A task's master should be served best by that task's optimum.

Ends with one line of ``name=value`` pairs: ``lane_change_shift_m`` (how far the single-occupant
lane-change optimum moves when the box grows by 3 m), ``walls`` (rows with a coordinate on a
wall), ``fig6_y_held`` (rows on fig6 whose y is held), and per task-led scenario
``<scenario>_spread_m`` (largest distance between two tasks' optima) and
``<scenario>_masters_served`` (how many of the three masters are served best by their own
task's optimum).

Run: ``python bench/settled_optimum.py`` (about 30 s).
"""

import argparse
import sys
import time

import numpy as np

from washout_ros.core.chain import load_config, simulate
from washout_ros.core.config import default_config_path
from washout_ros.core.fitness import load_fitness_settings, WashoutFitness
from washout_ros.core.optimize import minimize, settle
from washout_ros.core.scenarios import make_scenario

ROWS = [('washout.yaml', 'fig6', 'single', 'drive', 0.0),
        ('washout.yaml', 'lane_change', 'single', 'drive', 0.0),
        ('washout.yaml', 'lane_change', 'single', 'drive', 1.0),
        ('washout.yaml', 'lane_change', 'single', 'drive', 3.0),
        ('washout.yaml', 'slalom_rough', 'single', 'drive', 0.0),
        ('spaag.yaml', 'fig6', 'multi', 'drive', 0.0),
        ('spaag.yaml', 'lane_change', 'multi', 'drive', 0.0),
        ('spaag.yaml', 'lane_change', 'multi', 'drive', 1.0),
        ('spaag.yaml', 'lane_change', 'multi', 'command', 0.0),
        ('spaag.yaml', 'lane_change', 'multi', 'fire', 0.0)]


def run(config_name, scenario, mode, task, grow, rate_hz, seed):
    path = default_config_path(config_name)
    config, s = load_config(path), load_fitness_settings(path)
    sc = make_scenario(scenario, rate_hz)
    fit = WashoutFitness(config, [(sc.t, sc.specific_force, sc.angular_velocity)], mode, task,
                         settings=s)
    lo, hi = fit.lower - grow, fit.upper + grow
    r = minimize(fit, lo, hi, method=s.method, swarm_size=s.swarm_size, max_iter=s.max_iter,
                 max_evals=s.max_evals, seed=seed)
    st = settle(fit, r.x, lo, hi, fit.common_position_m, s.flat_tolerance, s.sensitivity_step)
    return r, st, float(fit(fit.common_position_m[None])[0])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rate-hz', type=float, default=100.0)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    found = {}
    walls = fig6_held = 0
    for row in ROWS:
        t0 = time.perf_counter()
        r, st, common = run(*row, args.rate_hz, args.seed)
        found[row] = st.x
        held = ''.join(a for a, h in zip('xyz', st.held) if h) or '-'
        bound = ', '.join(f'{a} {b}' for a, b in zip('xyz', st.on_bound) if b) or '-'
        walls += bound != '-'
        fig6_held += row[1] == 'fig6' and bool(st.held[1])
        print(f'{row[0]:12s} {row[1]:13s} {row[2]:6s} {row[3]:7s} box +{row[4]:.0f} m: found '
              f'{np.round(r.x, 3).tolist()} -> {np.round(st.x, 3).tolist()} m, F {st.fun:.4f} '
              f'(common {common:.4f}); held {held}; on a wall {bound}; sensitivity '
              f'{np.round(st.sensitivity, 4).tolist()} ({time.perf_counter() - t0:.1f} s)',
              flush=True)
    shift = np.linalg.norm(found[ROWS[3]] - found[ROWS[1]])
    pairs = [f'lane_change_shift_m={shift:.4f}', f'walls={walls}', f'fig6_y_held={fig6_held}']
    config = load_config(default_config_path('spaag.yaml'))
    tasks = ('drive', 'command', 'fire')
    for scenario in ('firing_halt', 'hull_rocking'):
        sc = make_scenario(scenario, args.rate_hz)
        traj = (sc.t, sc.specific_force, sc.angular_velocity)
        at = {'common': config.common_washout_position_m}
        for task in tasks:
            at[task] = run('spaag.yaml', scenario, 'multi', task, 0.0, args.rate_hz,
                           args.seed)[1].x
        mse = {where: simulate(config, *traj, x).fidelity for where, x in at.items()}
        print(f'{scenario}: perceived specific-force MSE, (m/s^2)^2, of each crew member '
              '(columns) at each optimum (rows)')
        crew = [config.master(task) for task in tasks]
        print(f'  {"at":8s} {"washout position, m":26s} ' + ' '.join(f'{n:>10s}' for n in crew))
        for where, x in at.items():
            print(f'  {where:8s} {str(np.round(x, 3).tolist()):26s} '
                  + ' '.join(f'{mse[where][n].mse_specific_force:10.5f}' for n in crew))
        served = sum(
            all(mse[task][config.master(task)].mse_specific_force
                <= mse[other][config.master(task)].mse_specific_force for other in tasks)
            for task in tasks)
        spread = max(np.linalg.norm(at[a] - at[b]) for a in tasks for b in tasks)
        print(f"  masters served best by their own task's optimum: {served} of 3; optima "
              f'up to {spread:.3f} m apart', flush=True)
        pairs += [f'{scenario}_spread_m={spread:.3f}', f'{scenario}_masters_served={served}']
    print('settled_optimum ' + ' '.join(pairs))
    return 0


if __name__ == '__main__':
    sys.exit(main())
