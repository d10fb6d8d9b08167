"""Fitness throughput of this tree against other trees, their calls alternating in one process.

A machine whose speed drifts between runs (a shared or throttled one: up to a factor of 2
minutes apart on the 2-core development machines) cannot compare two runs of
``bench/fitness_throughput.py``. This script imports each tree's ``washout_ros`` package side
by side (copied to a temporary directory under another name), builds each one's fitness on
the same input (fig6, 20 s, a swarm of 30 or ``--swarm``, this tree's bundled config) and
alternates their calls, so drift hits them alike; it prints each tree's median rate, how fast
this tree runs against it, and how far its values are from this tree's. A small ``--swarm``
shows what a call costs whatever its size (per thread and sample), a large one what each
particle adds.

``--config washout.yaml`` (single occupant) or ``spaag.yaml`` (multi-occupant, drive task):
the washout position alone (:class:`~washout_ros.core.fitness.WashoutFitness`). ``--cotune``:
the position with the translational scales and the tilt gains
(:class:`~washout_ros.core.tuning.TuningFitness`, 8 coordinates; trees from before it had
co-tuning cannot take part).

Run from the package root, e.g. against the landed commit::

    git worktree add /tmp/landed 31320fc
    python bench/fitness_alternating.py /tmp/landed [--threads 2] [--rate 100] [--calls 30] \
        [--swarm 30]

Numba compiles each other tree afresh on every run (its copy is new): a few minutes each.
"""

import argparse
import importlib
import os
import re
import shutil
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from washout_ros.nodes.launcher import single_threaded_maths  # noqa: E402

single_threaded_maths()

import numba  # noqa: E402
import numpy as np  # noqa: E402

SWARM = 30


def import_tree(tree, name, into):
    """``tree``'s ``washout_ros`` package, importable as ``name`` from ``into``."""
    dst = os.path.join(into, name)
    shutil.copytree(os.path.join(tree, 'washout_ros'), dst,
                    ignore=shutil.ignore_patterns('__pycache__'))
    pattern = re.compile(r'\bwashout_ros\.(core|nodes|bag|cluster|replay)\b|'
                         r'\bfrom washout_ros import\b')
    for folder, _, files in os.walk(dst):
        for fname in files:
            if fname.endswith('.py'):
                path = os.path.join(folder, fname)
                with open(path) as fh:
                    text = fh.read()
                text = pattern.sub(lambda m: m.group(0).replace('washout_ros', name), text)
                with open(path, 'w') as fh:
                    fh.write(text)
    return name


def build(package, config_name, rate_hz, cotune, size=SWARM):
    """``(fitness, swarm)`` of one tree's package on fig6 at ``rate_hz``, ``size``
    particles."""
    mod = lambda m: importlib.import_module(f'{package}.core.{m}')  # noqa: E731
    path = os.path.join(ROOT, 'config', config_name)
    sc = mod('scenarios').make_scenario('fig6', rate_hz, 20.0)
    motion = [(sc.t, sc.specific_force, sc.angular_velocity)]
    fitness = mod('fitness')
    if cotune:
        params = mod('config').load_parameters(path)
        settings = fitness.fitness_settings(params).replace(
            tune=('washout_position', 'translation.scale', 'tilt.scale'))
        fit = mod('tuning').TuningFitness(params, motion, settings=settings)
    else:
        mode = 'multi' if config_name == 'spaag.yaml' else 'single'
        fit = fitness.WashoutFitness(mod('chain').load_config(path), motion, mode=mode,
                                     settings=fitness.load_fitness_settings(path))
    swarm = np.random.default_rng(0).uniform(fit.lower, fit.upper, (size, fit.lower.size))
    return fit, swarm


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('trees', nargs='+', help='other source trees (package roots)')
    parser.add_argument('--config', default='washout.yaml', choices=('washout.yaml',
                                                                     'spaag.yaml'))
    parser.add_argument('--cotune', action='store_true')
    parser.add_argument('--rate', type=float, default=100.0, help='sample rate (Hz)')
    parser.add_argument('--threads', type=int, default=numba.config.NUMBA_NUM_THREADS)
    parser.add_argument('--calls', type=int, default=30, help='timed calls per tree')
    parser.add_argument('--swarm', type=int, default=SWARM,
                        help='particles per call (a per-call cost shows at few)')
    args = parser.parse_args(argv)
    numba.set_num_threads(args.threads)
    labels = ['this tree'] + args.trees
    with tempfile.TemporaryDirectory() as tmp:
        sys.path.insert(0, tmp)
        packages = ['washout_ros'] + [import_tree(t, f'washout_ros_alt{i}', tmp)
                                      for i, t in enumerate(args.trees)]
        runs = [build(p, args.config, args.rate, args.cotune, args.swarm) for p in packages]
        values = [fit(swarm) for fit, swarm in runs]
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 1.0:     # warm up, every tree alike
            for fit, swarm in runs:
                fit(swarm)
        times = [[] for _ in runs]
        for c in range(args.calls):
            order = range(len(runs)) if c % 2 == 0 else reversed(range(len(runs)))
            for i in order:
                t0 = time.perf_counter()
                runs[i][0](runs[i][1])
                times[i].append(time.perf_counter() - t0)
    what = 'co-tuning, 8 coordinates' if args.cotune else args.config
    print(f'{what}, fig6 20 s at {args.rate:g} Hz, swarm {args.swarm}, {args.threads} threads, '
          f'{args.calls} alternating calls each (median)')
    med = [float(np.median(t)) for t in times]
    for label, m, v in zip(labels, med, values):
        diff = float(np.max(np.abs(v - values[0]) / np.abs(values[0])))
        print(f'{label:30s} {args.swarm / m:8.0f} evals/s  this tree runs {m / med[0]:6.3f} x its '
              f'speed  max rel diff {diff:.1e}')


if __name__ == '__main__':
    main()
