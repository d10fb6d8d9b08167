"""Fitness evaluations per second: the compiled swarm path against straightforward ones.

Input: the ``fig6`` scenario, 20 s, at 100 Hz (2,001 samples) and at 1 kHz (20,001 samples),
the bundled single-occupant config (``config/washout.yaml``) and the three-occupant SPAAG config
(``config/spaag.yaml``, multi-occupant mode, drive task). A swarm of 30 random washout positions
in the configured search box is evaluated at once by :class:`WashoutFitness` (numba, particles
in parallel over the cores). Two baselines compute the same fitness in the same process:

``per-sample``
    The straightforward implementation: a Python loop over the samples through the live
    nodes' streaming steps (``WashoutFilter.step``, ``PoseLimiter.step``, ``Perception.step``),
    then the metrics and :func:`~washout_ros.core.fitness.combine`. One particle (it is slow).
``simulate()``
    One :func:`~washout_ros.core.chain.simulate` per particle (:meth:`WashoutFitness.reference`:
    the chain's batch kernels, then the metrics in numpy).

All three are checked to agree (largest relative difference printed; must be below 1e-9). The
swarm is timed after a warm-up of at least 0.5 s of calls (the first calls after the set-up
run while numpy's BLAS threads still spin, about 2.5 times slower); best of ``--repeats``.

Target (issue 5): >= 5,000 evaluations/s at 100 Hz and >= 500/s at 1 kHz, single occupant.

Then co-tuning (the washout position with the translational scales and the tilt gains,
:class:`~washout_ros.core.tuning.TuningFitness`, 8 coordinates): the same swarm kernel, each
particle with its own filter parameters (``cotune_100hz_evals_s``, ``cotune_1khz_evals_s``;
issue 12's target, 4,000/s and 400/s), against one ``simulate()`` per candidate
(``cotune_ratio_simulate_100hz``), checked to agree like the others.

The washout runs as configured (``gravity_mode 'reid_nahon'`` by default); ``--gravity-mode
paper`` measures the paper's form instead (the same kernel, the translational input not rotated).
Throughput depends on the machine and its load: compare against other code in the same session
(e.g. the landed commit, from its own tree with its own ``PYTHONPATH``), not across sessions.
This script runs BLAS on one thread (as the ``optimizer`` does); give older code
``OPENBLAS_NUM_THREADS=1`` to compare like with like.

Run: ``python bench/fitness_throughput.py [--repeats 20] [--gravity-mode paper]`` from the
package root (about half a minute, most of it the per-sample baseline at 1 kHz). Ends with one
summary line of name=value pairs.
"""

import argparse
import dataclasses
import os
import sys
import time
from types import SimpleNamespace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

# BLAS on one thread, before numpy loads it: the fitness's matrices are tiny, and OpenBLAS's idle
# threads spin on the cores the swarm kernel needs (launcher.single_threaded_maths)
from washout_ros.nodes.launcher import single_threaded_maths  # noqa: E402

single_threaded_maths()

import numba  # noqa: E402
import numpy as np  # noqa: E402

from washout_ros.core import config as cfg  # noqa: E402
from washout_ros.core.chain import load_config  # noqa: E402
from washout_ros.core.config import default_config_path  # noqa: E402
from washout_ros.core.fidelity import actuator_usage  # noqa: E402
from washout_ros.core.fitness import (  # noqa: E402
    fitness_settings,
    load_fitness_settings,
    WashoutFitness,
)
from washout_ros.core.perception import Perception  # noqa: E402
from washout_ros.core.platform import PoseLimiter  # noqa: E402
from washout_ros.core.scenarios import make_scenario  # noqa: E402
from washout_ros.core.tuning import TuningFitness  # noqa: E402
from washout_ros.core.washout import GRAVITY_MODES, WashoutFilter  # noqa: E402

SWARM = 30


def per_sample_fitness(fit, x):
    """The fitness of ``x`` (3,), one sample at a time through the streaming steps."""
    config = fit.config
    geometry = config.platform
    results = []
    for tr in fit.trajectories:
        washout = WashoutFilter(config.washout, x, config.platform_centre_m)
        limiter = PoseLimiter(geometry)
        perception = Perception([config.occupant(n) for n in fit.names],
                                config.platform_centre_m, config.washout.gravity_m_s2,
                                config.washout.angular_acceleration_cutoff_hz)
        stamps = tr.stamps
        commanded, lengths = [], []
        for k, stamp in enumerate(stamps):
            pose = washout.step(stamp, tr.f[k], tr.w[k])[:6]
            dt_s = (stamps[k] - stamps[k - 1] if k else stamps[1] - stamps[0]) * 1e-9
            limited = limiter.step(pose, dt_s)
            perception.step(stamp, tr.f[k], tr.w[k], limited.pose)
            commanded.append(pose)
            lengths.append(limited.lengths_m)
        usage = actuator_usage(np.array(lengths), geometry.neutral_lengths_m)
        results.append(SimpleNamespace(
            commanded_pose=np.array(commanded), mean_actuator_usage_m=float(np.mean(usage)),
            fidelity={n: acc.result() for n, acc in perception.fidelity.items()}))
    return fit.fitness_of_results(results)


def best_rate(fit, X, repeats):
    """``(fit(X), rows of X per second)``, the best of ``repeats`` calls after at least 0.5 s
    of them (compile, then warm up)."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 0.5:
        fast = fit(X)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fast = fit(X)
        times.append(time.perf_counter() - t0)
    return fast, X.shape[0] / min(times)


def measure(config_name, mode, rate_hz, repeats, reference_particles, gravity_mode=None):
    path = default_config_path(config_name)
    config = load_config(path)
    if gravity_mode is not None:
        config = dataclasses.replace(config,
                                     washout=config.washout.replace(gravity_mode=gravity_mode))
    sc = make_scenario('fig6', rate_hz, 20.0)
    t0 = time.perf_counter()
    fit = WashoutFitness(config, [(sc.t, sc.specific_force, sc.angular_velocity)], mode=mode,
                         settings=load_fitness_settings(path))
    setup_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    X = rng.uniform(fit.lower, fit.upper, (SWARM, 3))
    fast, fast_rate = best_rate(fit, X, repeats)
    t0 = time.perf_counter()
    slow = np.array([fit.reference(x) for x in X[:reference_particles]])
    slow_rate = reference_particles / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    step = per_sample_fitness(fit, X[0])
    step_rate = 1.0 / (time.perf_counter() - t0)
    err = float(max(np.max(np.abs(fast[:reference_particles] - slow) / np.abs(slow)),
                    abs(fast[0] - step) / abs(step)))
    print(f'{config_name:13s} {mode:6s} {rate_hz:6.0f} Hz  setup {setup_s:5.2f} s  '
          f'swarm {fast_rate:7.0f} evals/s  per-sample {step_rate:6.2f} evals/s  '
          f'(ratio {fast_rate / step_rate:6.0f})  simulate() {slow_rate:6.1f} evals/s  '
          f'(ratio {fast_rate / slow_rate:4.0f})  max rel diff {err:.1e}')
    return fast_rate, step_rate, slow_rate, err


def measure_cotune(rate_hz, repeats):
    """Co-tuning (:class:`~washout_ros.core.tuning.TuningFitness`, the washout position with
    the translational scales and the tilt gains, 8 coordinates): the compiled swarm kernel,
    each particle with its own filter parameters, against one ``simulate()`` per candidate
    (the chain, the path of the MPC's parameters), in this process. Returns ``(swarm rate,
    chain rate, largest relative difference)``."""
    params = cfg.load_parameters(default_config_path())
    settings = fitness_settings(params).replace(
        tune=('washout_position', 'translation.scale', 'tilt.scale'))
    sc = make_scenario('fig6', rate_hz, 20.0)
    fit = TuningFitness(params, [(sc.t, sc.specific_force, sc.angular_velocity)],
                        settings=settings)
    X = np.random.default_rng(0).uniform(fit.lower, fit.upper, (SWARM, fit.lower.size))
    fast, fast_rate = best_rate(fit, X, repeats)
    fit.swarm = False
    n_slow = 6 if rate_hz < 500 else 2
    t0 = time.perf_counter()
    slow = fit(X[:n_slow])
    slow_rate = n_slow / (time.perf_counter() - t0)
    err = float(np.max(np.abs(fast[:n_slow] - slow) / np.abs(slow)))
    print(f'co-tuning {len(fit.labels)} coordinates {rate_hz:6.0f} Hz: swarm {fast_rate:7.0f} '
          f'evals/s, simulate() {slow_rate:6.1f} evals/s (ratio {fast_rate / slow_rate:4.0f}), '
          f'max rel diff {err:.1e}')
    return fast_rate, slow_rate, err


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=20, help='timed swarm calls (best of)')
    parser.add_argument('--gravity-mode', choices=GRAVITY_MODES, default=None,
                        help='override the configured washout.gravity_mode')
    args = parser.parse_args(argv)
    print(f'swarm of {SWARM}, fig6 20 s, numba threads {numba.get_num_threads()}, '
          f'{os.cpu_count()} CPUs, gravity_mode {args.gravity_mode or "as configured"}')
    out = {}
    for name, mode in (('washout.yaml', 'single'), ('spaag.yaml', 'multi')):
        for rate in (100.0, 1000.0):
            out[mode, rate] = measure(name, mode, rate, args.repeats,
                                      10 if rate < 500 else 3, args.gravity_mode)
    cotune = {rate: measure_cotune(rate, args.repeats if rate < 500 else 3)
              for rate in (100.0, 1000.0)}
    worst = max([v[3] for v in out.values()] + [v[2] for v in cotune.values()])
    ok = out['single', 100.0][0] >= 5000 and out['single', 1000.0][0] >= 500
    print()
    pairs = [f'single_100hz_evals_s={out["single", 100.0][0]:.0f}',
             f'single_1khz_evals_s={out["single", 1000.0][0]:.0f}',
             f'multi_100hz_evals_s={out["multi", 100.0][0]:.0f}',
             f'multi_1khz_evals_s={out["multi", 1000.0][0]:.0f}',
             f'ratio_per_sample_100hz={out["single", 100.0][0] / out["single", 100.0][1]:.0f}',
             f'ratio_per_sample_1khz={out["single", 1000.0][0] / out["single", 1000.0][1]:.0f}',
             f'ratio_simulate_100hz={out["single", 100.0][0] / out["single", 100.0][2]:.0f}',
             f'max_rel_diff={worst:.1e}', f'target_met={ok}', f'values_agree={worst < 1e-9}',
             f'cotune_100hz_evals_s={cotune[100.0][0]:.0f}',
             f'cotune_1khz_evals_s={cotune[1000.0][0]:.0f}',
             f'cotune_ratio_simulate_100hz={cotune[100.0][0] / cotune[100.0][1]:.0f}']
    print(' '.join(pairs))
    return 0 if worst < 1e-9 else 1


if __name__ == '__main__':
    sys.exit(main())
