"""Co-tuning over a corpus of bags, held-out bags apart, on 1 and 2 Dask workers.

The corpus: ``scenarios.corpus_scenario`` of every kind (launch and braking, lane changes,
slaloms over rough ground, curves, motorway drifts on rough roads) at 100 Hz, 20 s each,
seeds 1-4 for training (20 bags) and seed 0 of each kind held out (5 bags), written as bags
and read back the way the optimizer reads them. The co-tuning: ``config/washout.yaml`` with
``config/cotune.yaml`` on top (the washout position, the translational scales and cut-offs
and the tilt gains; fidelity weights; the tilt and limit constraints), the default ACPSO,
worst case over the training bags (``aggregate max``), ``--evals`` evaluations, seed 0, then
settled as the optimizer settles. Run once in this process and once on an embedded Dask
``LocalCluster`` of 2 workers: the results must be the same.

Printed: per bag, the driver's perceived specific-force MSE ratio to standing still for the
shipped default and the co-tuned result, the same for angular velocity, with the co-tuned
tilt rate and limited share and the false-cue share of both; then the
worst ratios of training and held-out bags, and the wall times. Ends with one line of
``name=value`` pairs including ``heldout_worst_ratio_default``, ``heldout_worst_ratio_cotuned``,
``train_worst_ratio_default``, ``train_worst_ratio_cotuned``, ``max_tilt_rate_deg_s``,
``max_limited_share``, ``max_false_cue_share`` (the co-tuned result's), ``wall_s_1_worker``,
``wall_s_2_workers``, ``same_result``.

Run: ``python bench/corpus_tuning.py [--evals 1000] [--tune NAME ...]`` (about two minutes on
2 cores at 1,000 evaluations). ``--params-file FILE`` adds a parameter file on top
(``config/cotune_specific_force.yaml``: the fitness is the target's measure alone, 26
coordinates, 4,000 evaluations). ``--per-bag`` then tunes on each held-out bag alone and rates
it on itself (``heldout_per_bag_worst_ratio=``, the highest of those): no one tuning for the
whole corpus is lower on that bag, so it tells a method's limit on a bag from the price of
serving every kind of manoeuvre with one tuning.

``--method mpc`` co-tunes the model predictive cueing instead (``config/cotune_mpc.yaml`` on top:
its washout position, the held prediction's decay, the surge and sway pull home and the
terminal cost; every candidate one ``simulate()`` per bag, seconds each), still against the
shipped classical default, and adds a column and ``heldout_worst_ratio_shipped=``: the MPC at
its shipped parameters, which were tuned on other manoeuvres (``bench/tune_mpc.py``). With
``--workers 2`` (a list: ``--workers 1 2`` is the default) it runs on two workers only
(``same_result=`` then compares nothing and reads ``n/a``; ``wall_s_1_worker=`` reads ``nan``):
``python bench/corpus_tuning.py --method mpc --workers 2`` (about half an hour on 2 cores).
"""

import argparse
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

# BLAS on one thread, before numpy loads it: the fitness's matrices are tiny, and OpenBLAS's idle
# threads spin on the cores the swarm kernel needs (launcher.single_threaded_maths)
from washout_ros.nodes.launcher import single_threaded_maths  # noqa: E402

single_threaded_maths()

import numpy as np  # noqa: E402

from washout_ros.bag import read_imu  # noqa: E402
from washout_ros.cluster import open_evaluator  # noqa: E402
from washout_ros.core import config as cfg  # noqa: E402
from washout_ros.core.chain import config_from_parameters, simulate  # noqa: E402
from washout_ros.core.fitness import fitness_settings  # noqa: E402
from washout_ros.core.optimize import keep_if_not_better, minimize, settle  # noqa: E402
from washout_ros.core.scenarios import CORPUS_KINDS, corpus_scenario  # noqa: E402
from washout_ros.core.tuning import constraint_values, TuningFitness  # noqa: E402
from washout_ros.make_bags import START_NS, write_imu_bag  # noqa: E402

TRAIN_SEEDS = (1, 2, 3, 4)
HELD_OUT_SEED = 0


def write_corpus(folder, rate_hz):
    names = {'train': [], 'held_out': []}
    for kind in CORPUS_KINDS:
        for seed in (HELD_OUT_SEED,) + TRAIN_SEEDS:
            sc = corpus_scenario(kind, seed, rate_hz)
            path = os.path.join(folder, sc.name)
            stamps = START_NS + np.arange(sc.t.size, dtype=np.int64) * int(round(1e9 / rate_hz))
            write_imu_bag(path, stamps, sc.specific_force, sc.angular_velocity)
            names['held_out' if seed == HELD_OUT_SEED else 'train'].append(path)
    return names


def read(paths):
    out = []
    for path in paths:
        s = read_imu(path, 'vehicle/imu')
        out.append((s.stamp_ns, s.specific_force, s.angular_velocity))
    return out


def tune(params, settings, trajectories, workers):
    with open_evaluator(workers) as evaluator:
        fit = TuningFitness(params, trajectories, settings.mode, settings.task,
                            aggregate='worst', settings=settings, evaluator=evaluator)
        t0 = time.perf_counter()
        r = minimize(fit, fit.lower, fit.upper, method=settings.method,
                     swarm_size=settings.swarm_size, max_iter=settings.max_iter,
                     max_evals=settings.max_evals, seed=settings.seed)
        st = settle(fit, r.x, fit.lower, fit.upper, fit.reference_point,
                    settings.flat_tolerance, settings.sensitivity_step)
        wall = time.perf_counter() - t0
        configured = float(fit(fit.reference_point[None])[0])
        # as the optimizer does: a result no better than the configured values is not taken
        st, kept = keep_if_not_better(st, fit.reference_point, configured)
        if kept:
            print(f'{workers} worker(s): the search found nothing better than the configured '
                  f'values (fitness {r.fun:.5g} against {configured:.5g}): they are kept',
                  flush=True)
        return fit, st, wall, configured


def rate(params, overrides, trajectory):
    config = config_from_parameters({**params, **overrides})
    res = simulate(config, *trajectory)
    figures = constraint_values(res, ['driver'], config.method)
    figures['ratio_w'] = res.fidelity['driver'].ratio_angular_velocity
    return res.fidelity['driver'].ratio_specific_force, figures


def per_bag(shipped, params, settings, names, held, defaults):
    """Tune on each held-out bag alone (in-process, the same settings) and rate the result on
    that bag: the best the method reaches there in-sample. A tuning for the whole corpus is
    one point of every bag's search space, so on each bag its fitness is no lower than this
    one's (up to the search's own shortfall): the highest of these is a floor under the
    corpus's worst. That holds for the ratio printed when the fitness is that ratio alone
    (``config/cotune_specific_force.yaml``); with other terms in the fitness it is a guide.
    ``defaults``: the shipped default's ratio per bag path (rated already). Returns the highest
    ratio."""
    print('each held-out bag tuned on itself (in-sample):', flush=True)
    highest = 0.0
    for path, tr in zip(names['held_out'], held):
        fit, st, _, _ = tune(params, settings, [tr], 1)
        tuned = fit.candidate(st.x)[0]
        tuned['method'] = params['method']
        base = defaults[path]
        ratio, figures = rate(shipped, tuned, tr)
        highest = max(highest, ratio)
        print(f'  {os.path.basename(path):18s} default {base:.3f}  tuned on itself {ratio:.3f}  '
              f'tilt {np.degrees(figures["tilt_rate_rad_s"]):.2f} deg/s  limited '
              f'{100 * figures["limited_share"]:.1f} %  '
              + ', '.join(f'{k} {np.round(v, 3).tolist()}' for k, v in tuned.items()
                          if k != 'method'), flush=True)
    return highest


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--evals', type=int, default=None,
                        help='evaluations (default: optimizer.max_evals of the parameter '
                             'files, 1000 classical, 40 mpc)')
    parser.add_argument('--rate-hz', type=float, default=100.0)
    parser.add_argument('--tune', action='append', metavar='NAME',
                        help="tune these instead of config/cotune.yaml's optimizer.tune "
                             '(repeat it)')
    parser.add_argument('--method', choices=('classical', 'mpc'), default='classical',
                        help='the cueing method co-tuned (mpc: config/cotune_mpc.yaml on top)')
    parser.add_argument('--workers', type=int, nargs='+', default=[1, 2],
                        help='run the tuning on each of these numbers of Dask workers')
    parser.add_argument('--params-file', action='append', default=[], metavar='FILE',
                        help='a parameter file on top of cotune.yaml (and cotune_mpc.yaml), '
                             'e.g. config/cotune_specific_force.yaml (repeat it)')
    parser.add_argument('--per-bag', action='store_true',
                        help='then tune on each held-out bag alone and rate it on itself: '
                             'the best the method reaches on that bag (in-sample), which no '
                             'one tuning for the whole corpus can beat there')
    args = parser.parse_args(argv)
    shipped = cfg.load_parameters(cfg.default_config_path())
    params = {**shipped, **cfg.load_parameters(cfg.default_config_path('cotune.yaml'))}
    if args.method == 'mpc':
        params.update(cfg.load_parameters(cfg.default_config_path('cotune_mpc.yaml')))
    for path in args.params_file:
        params.update(cfg.load_parameters(path))
    evals = args.evals if args.evals is not None else params['optimizer.max_evals']
    # the evaluations are the budget (not the iterations)
    settings = fitness_settings(params).replace(max_evals=evals, max_iter=max(50, evals))
    if args.tune:
        settings = settings.replace(tune=tuple(args.tune))
    with tempfile.TemporaryDirectory() as folder:
        names = write_corpus(folder, args.rate_hz)
        train, held = read(names['train']), read(names['held_out'])
    print(f'corpus: {len(train)} training bags, {len(held)} held out, {args.rate_hz:g} Hz; '
          f'tuning {", ".join(settings.tune)}; {settings.max_evals} evaluations', flush=True)
    runs = {}
    for workers in args.workers:
        fit, st, wall, configured = tune(params, settings, train, workers)
        runs[workers] = (fit, st, wall)
        print(f'{workers} worker(s): {wall:.1f} s, fitness {st.fun:.5g} (configured: '
              f'{configured:.5g})', flush=True)
    fit, st, _ = runs[args.workers[0]]
    same = 'n/a' if len(runs) < 2 else all(
        np.array_equal(st.x, r[1].x) and st.fun == r[1].fun for r in runs.values())
    tuned = fit.candidate(st.x)[0]
    print(f'co-tuned ({args.method}): '
          + ', '.join(f'{k} {np.round(v, 4).tolist()}' for k, v in tuned.items()))
    as_shipped = all(k in shipped and np.array_equal(v, shipped[k]) for k, v in tuned.items())
    tuned['method'] = args.method
    # [default, co-tuned, the co-tuned method at its shipped parameters (mpc only)]
    worst = {'train': [0.0, 0.0, 0.0], 'held_out': [0.0, 0.0, 0.0]}
    max_tilt = max_limited = max_false = 0.0
    defaults = {}
    for part, paths, trajs in (('train', names['train'], train),
                               ('held_out', names['held_out'], held)):
        for path, tr in zip(paths, trajs):
            base, base_figures = rate(shipped, {}, tr)
            defaults[path] = base
            plain = float('nan')
            if args.method == 'classical':
                ratio, figures = rate(shipped, tuned, tr)
            else:
                plain, plain_figures = rate(shipped, {'method': args.method}, tr)
                # the tuning kept the shipped values: that run is the one just made
                ratio, figures = ((plain, plain_figures) if as_shipped
                                  else rate(shipped, tuned, tr))
            worst[part] = [max(worst[part][0], base), max(worst[part][1], ratio),
                           max(worst[part][2], plain)]
            max_tilt = max(max_tilt, np.degrees(figures['tilt_rate_rad_s']))
            max_limited = max(max_limited, figures['limited_share'])
            max_false = max(max_false, figures['false_cue_share'])
            also = '' if args.method == 'classical' else f'{args.method} shipped {plain:.3f}  '
            print(f'  {part:8s} {os.path.basename(path):18s} default {base:.3f}  {also}co-tuned '
                  f'{ratio:.3f}  (angular velocity {base_figures["ratio_w"]:.3f} -> '
                  f'{figures["ratio_w"]:.3f})  tilt '
                  f'{np.degrees(figures["tilt_rate_rad_s"]):.2f} deg/s  limited '
                  f'{100 * figures["limited_share"]:.1f} %  false cues '
                  f'{100 * base_figures["false_cue_share"]:.1f} -> '
                  f'{100 * figures["false_cue_share"]:.1f} %')
    print(f'worst ratio to standing still: training {worst["train"][0]:.3f} -> '
          f'{worst["train"][1]:.3f}, held out {worst["held_out"][0]:.3f} -> '
          f'{worst["held_out"][1]:.3f} (target: held out at least 25 % below the default)')
    floor = ''
    if args.per_bag:
        highest = per_bag(shipped, params, settings, names, held, defaults)
        floor = f'heldout_per_bag_worst_ratio={highest:.4f} '
    print(f'corpus_tuning heldout_worst_ratio_default={worst["held_out"][0]:.4f} '
          f'heldout_worst_ratio_cotuned={worst["held_out"][1]:.4f} '
          f'train_worst_ratio_default={worst["train"][0]:.4f} '
          f'train_worst_ratio_cotuned={worst["train"][1]:.4f} '
          f'max_tilt_rate_deg_s={max_tilt:.2f} max_limited_share={max_limited:.4f} '
          f'max_false_cue_share={max_false:.4f} '
          + (f'heldout_worst_ratio_shipped={worst["held_out"][2]:.4f} '
             f'train_worst_ratio_shipped={worst["train"][2]:.4f} '
             if args.method != 'classical' else '')
          + floor + f'wall_s_1_worker={runs[1][2] if 1 in runs else float("nan"):.1f} '
          f'wall_s_2_workers={runs[2][2] if 2 in runs else float("nan"):.1f} '
          f'method={args.method} same_result={same}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
