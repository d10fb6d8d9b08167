"""Where the optimal washout position lies, and what of it the motion determines.

For each bundled scenario (100 Hz, its full length) and fitness mode: the default optimiser of
the config (ACPSO, 1,500 evaluations, seed 0) over the search box (the cabin, grown by 0, 1 or
3 m to see whether the optimum follows the box), then
:func:`washout_ros.core.optimize.settle`. Printed per row: the optimum as found and settled, its
fitness beside the common position's, the coordinates held at the common position (flat within
``optimizer.flat_tolerance``), those on a wall of the box, and the per-coordinate sensitivity.
An optimum that moves when the box grows, or sits on a wall, is the box's, not the fitness's.

Ends with one line of ``name=value`` pairs: ``lane_change_shift_m`` (how far the single-occupant
lane-change optimum moves when the box grows by 3 m), ``walls`` (rows with a coordinate on a
wall), ``fig6_y_held`` (rows on fig6 whose y is held).

Run: ``python bench/settled_optimum.py`` (about 15 s).
"""

import argparse
import sys
import time

import numpy as np

from washout_ros.core.chain import load_config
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
    print(f'settled_optimum lane_change_shift_m={shift:.4f} walls={walls} '
          f'fig6_y_held={fig6_held}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
