"""The paper's experiments (section 6.2), redone: ``washout_experiments [--out DIR]``.

Writes into ``--out`` (default ``docs/experiments/``):

``fig7_sensation.png``
    The master occupant's perceived surge specific force in the vehicle (curve B), in the
    simulator at the common washout position (A) and at the optimal one (C); single-occupant
    mode (``config/washout.yaml``) and multi-occupant mode (``config/spaag.yaml``, drive task).
``fig8_actuator_usage.png``
    ``sum_i |l_i - l_i,neutral|`` over time at the common and the optimal position,
    multi-occupant mode (as the paper's Fig. 8).
``fig9_convergence.png``
    Best fitness per iteration of PSO and ACPSO (median over the runs, and the spread), single
    and multi-occupant mode.
``table1.md``
    The Table 1 analogue: the solution of the 5th run and the mean solution over the runs (10
    runs of 50 iterations, swarm 30 by default), PSO and ACPSO, both modes; then the fidelity
    at the optimal position against the common one (the paper's "about 5 % higher").

Everything is seeded (run ``k`` uses seed ``seed + k``), so the command reproduces its output.
The default run takes about a minute on two cores.
"""

import argparse
import math
import os
import sys
import time

import numpy as np

from washout_ros.core.chain import load_config, simulate
from washout_ros.core.config import default_config_path
from washout_ros.core.fitness import load_fitness_settings, WashoutFitness
from washout_ros.core.optimize import minimize, settle
from washout_ros.core.scenarios import make_scenario, scenario_names

__all__ = ['main', 'run_experiments']

MODES = (('single', 'washout.yaml'), ('multi', 'spaag.yaml'))


def _runs(fit, method, runs, iterations, swarm, seed):
    """``runs`` optimiser runs; each result gains ``evals``, the evaluations spent by the end
    of each entry of its ``history_best`` (the initial swarm, then every iteration)."""
    out = []
    for k in range(runs):
        start = fit.evaluations
        evals = []

        def count(iteration, best_x, best_f):
            evals.append(fit.evaluations - start)

        r = minimize(fit, fit.lower, fit.upper, method=method, swarm_size=swarm,
                     max_iter=iterations, seed=seed + k, callback=count)
        r.evals = np.array(evals)
        out.append(r)
    return out


def best_at(result, evaluations):
    """The best fitness a run had reached within ``evaluations`` evaluations (``inf`` if its
    initial swarm alone spent more)."""
    done = result.evals <= evaluations
    return float(result.history_best[done][-1]) if done.any() else math.inf


def _best_on_grid(results, grid):
    return np.array([[best_at(r, e) for e in grid] for r in results])


def _fidelity(res, name):
    fid = res.fidelity[name]
    return fid.mse_specific_force, fid.correlation_specific_force, res.mean_actuator_usage_m


def run_experiments(out_dir, scenario='fig6', rate_hz=100.0, runs=10, iterations=50, swarm=30,
                    seed=0, task='drive', log=print):
    """Run everything and write the figures and ``table1.md`` into ``out_dir``.

    Returns a dict with the optimisation results per mode and method.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    sc = make_scenario(scenario, rate_hz, 20.0)
    traj = (sc.t, sc.specific_force, sc.angular_velocity)
    results = {}
    for mode, cfg_name in MODES:
        path = default_config_path(cfg_name)
        config = load_config(path)
        settings = load_fitness_settings(path)
        fit = WashoutFitness(config, [traj], mode=mode, task=task, settings=settings)
        t0 = time.perf_counter()
        entry = {'fit': fit, 'config': config}
        for method in ('pso', 'acpso'):
            entry[method] = _runs(fit, method, runs, iterations, swarm, seed)
        best = min(entry['acpso'] + entry['pso'], key=lambda r: r.fun)
        entry['best'] = best
        # what the optimizer applies: coordinates the signal does not determine held at the
        # common position (core.optimize.settle)
        entry['settled'] = settle(fit, best.x, fit.lower, fit.upper, fit.common_position_m,
                                  settings.flat_tolerance, settings.sensitivity_step)
        entry['common_sim'] = simulate(config, *traj, fit.common_position_m)
        entry['optimal_sim'] = simulate(config, *traj, entry['settled'].x)
        results[mode] = entry
        log(f'{mode}: {2 * runs} runs in {time.perf_counter() - t0:.1f} s, best F '
            f'{best.fun:.6f} at {np.round(best.x, 4).tolist()}, settled '
            f'{np.round(entry["settled"].x, 4).tolist()} (common {fit.common_fitness():.6f})')

    # Fig. 7: master's perceived surge specific force
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    for ax, (mode, _) in zip(axes, MODES):
        e = results[mode]
        m = e['fit'].master
        t = e['common_sim'].t
        ax.plot(t, e['common_sim'].perceived[m][2][:, 0], label='A: simulator, common position')
        ax.plot(t, e['common_sim'].perceived[m][0][:, 0], 'k--', label='B: vehicle')
        ax.plot(t, e['optimal_sim'].perceived[m][2][:, 0], label='C: simulator, optimal position')
        ax.set_title(f'{mode}-occupant mode, master {m}')
        ax.set_xlabel('time / s')
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel('perceived specific force x / (m/s$^2$)')
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, 'fig7_sensation.png'), dpi=110)
    plt.close(fig)

    # Fig. 8: actuator usage, multi-occupant mode
    e = results['multi']
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(e['common_sim'].t, e['common_sim'].actuator_usage_m, label='common position')
    ax.plot(e['optimal_sim'].t, e['optimal_sim'].actuator_usage_m, ':', label='optimal position')
    ax.set_xlabel('time / s')
    ax.set_ylabel(r'$\sum_i |l_i - l_{i,0}|$ / m')
    ax.set_title('actuator usage, multi-occupant mode (drive task)')
    ax.legend()
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, 'fig8_actuator_usage.png'), dpi=110)
    plt.close(fig)

    # Fig. 9: convergence, against the evaluations spent (at equal iterations ACPSO spends
    # about twice PSO's: an axis in iterations would favour it)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for ax, (mode, _) in zip(axes, MODES):
        most = max(r.evals[-1] for m in ('pso', 'acpso') for r in results[mode][m])
        for method, style in (('pso', '-'), ('acpso', '--')):
            rs = results[mode][method]
            grid = np.arange(min(r.evals[0] for r in rs), most + 1, 10)
            h = _best_on_grid(rs, grid)
            ax.plot(grid, np.median(h, 0), style,
                    label=f'{method.upper()} (median of {len(rs)})')
            ax.fill_between(grid, h.min(0), h.max(0), alpha=0.2)
        ax.set_title(f'{mode}-occupant mode')
        ax.set_xlabel('fitness evaluations')
        ax.set_ylabel('best fitness')
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, 'fig9_convergence.png'), dpi=110)
    plt.close(fig)

    _write_table(out_dir, results, scenario, rate_hz, runs, iterations, swarm, seed, task)
    return results


def _vec(x):
    return '[' + ' '.join(f'{v:.4f}' for v in x) + ']'


def _write_table(out_dir, results, scenario, rate_hz, runs, iterations, swarm, seed, task):
    fifth = min(4, runs - 1)
    lines = [
        '# Table 1 analogue: solutions of PSO and ACPSO',
        '',
        f'Scenario `{scenario}` (20 s, {rate_hz:g} Hz); {runs} runs of {iterations} iterations, '
        f'swarm {swarm}, seeds {seed}-{seed + runs - 1}; washout positions in metres from the '
        f'vehicle CG (x forward, y left, z up). Written by `washout_experiments`.',
        '',
        f'| mode | solution of run {fifth + 1}, PSO | run {fifth + 1}, ACPSO | mean, PSO | '
        'mean, ACPSO | best F PSO (median / worst) | best F ACPSO (median / worst) | '
        "best F ACPSO at PSO's evaluations (median / worst) | evaluations per run PSO / ACPSO |",
        '|---|---|---|---|---|---|---|---|---|',
    ]
    for mode, _ in MODES:
        e = results[mode]
        label = 'single occupant' if mode == 'single' else f'multi-occupant ({task} task)'
        cells = [label]
        for method in ('pso', 'acpso'):
            cells.append(_vec(e[method][fifth].x))
        for method in ('pso', 'acpso'):
            cells.append(_vec(np.mean([r.x for r in e[method]], axis=0)))
        for method in ('pso', 'acpso'):
            f = np.array([r.fun for r in e[method]])
            cells.append(f'{np.median(f):.6f} / {f.max():.6f}')
        equal = np.array([best_at(r, min(p.nfev for p in e['pso'])) for r in e['acpso']])
        cells.append(f'{np.median(equal):.6f} / {equal.max():.6f}')
        cells.append(' / '.join(f'{np.mean([r.nfev for r in e[m]]):.0f}'
                                for m in ('pso', 'acpso')))
        lines.append('| ' + ' | '.join(cells) + ' |')
    lines += ['', '## Optimal against common washout position (master occupant)', '',
              'The optimal position as the optimizer applies it: the best of all runs, with the '
              'coordinates the signal does not determine (sensitivity below '
              '`optimizer.flat_tolerance`) held at the common position.', '',
              '| mode | master | common r_w | optimal r_w | held | F common | F optimal | '
              'MSE f common | MSE f optimal | corr common | corr optimal | usage common (m) | '
              'usage optimal (m) |', '|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for mode, _ in MODES:
        e = results[mode]
        m = e['fit'].master
        mc, rc, uc = _fidelity(e['common_sim'], m)
        mo, ro, uo = _fidelity(e['optimal_sim'], m)
        st = e['settled']
        held = ', '.join(a for a, h in zip('xyz', st.held) if h) or '-'
        lines.append(f'| {mode} | {m} | {_vec(e["fit"].common_position_m)} | '
                     f'{_vec(st.x)} | {held} | {e["fit"].common_fitness():.5f} | '
                     f'{st.fun:.5f} | {mc:.5f} | {mo:.5f} | {rc:.5f} | {ro:.5f} | '
                     f'{uc:.5f} | {uo:.5f} |')
        e['change'] = (100 * (mo / mc - 1), 100 * (ro / rc - 1), 100 * (uo / uc - 1))
    lines += ['', 'Changes at the optimal position against the common one: ' + '; '.join(
        f'{mode}: MSE {results[mode]["change"][0]:+.2f} %, correlation '
        f'{results[mode]["change"][1]:+.2f} %, actuator usage {results[mode]["change"][2]:+.2f} %'
        for mode, _ in MODES) + '.', '']
    with open(os.path.join(out_dir, 'table1.md'), 'w', encoding='utf-8') as fh:
        fh.write('\n'.join(lines))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--out', default=os.path.join('docs', 'experiments'),
                        help='output folder (docs/experiments)')
    parser.add_argument('--scenario', default='fig6', choices=scenario_names())
    parser.add_argument('--rate-hz', type=float, default=100.0)
    parser.add_argument('--runs', type=int, default=10)
    parser.add_argument('--iterations', type=int, default=50)
    parser.add_argument('--swarm', type=int, default=30)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--task', default='drive', choices=('drive', 'command', 'fire'))
    args = parser.parse_args(argv)
    if args.runs < 1 or args.iterations < 1:
        parser.error('--runs and --iterations must be at least 1')
    run_experiments(args.out, args.scenario, args.rate_hz, args.runs, args.iterations,
                    args.swarm, args.seed, args.task)
    print(f'wrote {args.out}/table1.md and fig7/fig8/fig9 PNGs')
    return 0


if __name__ == '__main__':
    sys.exit(main())
