"""What one step of the model predictive cueing costs: OSQP solve time per control step.

Runs ``MpcCueing.step`` (the live node's path) over a 60 s manoeuvre at 100 Hz with the
bundled ``config/washout.yaml`` (its ``mpc.*`` parameters, the default horizon), once per
manoeuvre of ``--scenarios``, and records the wall time of every solve (one per control period,
``mpc.control_period_s``) and of every input sample (the samples between solves only advance
the state). The solve budget is not applied here (every solve runs to convergence), so the
figures show what the solver needs. Beside it, the classical filter's step on the same samples
is the baseline.

Printed per manoeuvre: the number of solves; median / p99 / max solve time,
ms, and the share of solves over the 5 ms target and over the 10 ms of one 100 Hz sample; the
per-sample cost of MPC and classical and their ratio. The last line is
``median_ms= p99_ms= max_ms=`` over all solves.

Run: ``python bench/mpc_step.py`` from the package root (about a minute per manoeuvre).
"""

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from washout_ros.core.chain import load_config, make_cueing  # noqa: E402
from washout_ros.core.scenarios import make_scenario  # noqa: E402

TARGET_MS = 5.0
SAMPLE_MS = 10.0


def per_sample_ms(cue, stamps, f, w):
    out = np.empty(stamps.size)
    for k in range(stamps.size):
        t0 = time.perf_counter()
        cue.step(int(stamps[k]), f[k], w[k])
        out[k] = time.perf_counter() - t0
    return out * 1e3


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenarios', nargs='+', default=['slalom_rough', 'lane_change'])
    parser.add_argument('--duration-s', type=float, default=60.0)
    args = parser.parse_args(argv)
    config = load_config(os.path.join(ROOT, 'config', 'washout.yaml'))
    p = config.mpc
    print(f'MPC step: {p.horizon_steps} steps over {p.horizon_s:g} s, control period '
          f'{1e3 * p.control_period_s:g} ms, {args.duration_s:g} s at 100 Hz, '
          f'{os.cpu_count()} CPUs')
    every = []
    for name in args.scenarios:
        s = make_scenario(name, 100.0, args.duration_s)
        stamps = np.rint(s.t * 1e9).astype(np.int64)
        classical = make_cueing(config, method='classical')
        per_sample_ms(classical, stamps[:10], s.specific_force[:10], s.angular_velocity[:10])
        classical.reset()
        base = per_sample_ms(classical, stamps, s.specific_force, s.angular_velocity)
        mpc = make_cueing(config, method='mpc')
        mpc.solve_times_s = []
        steps = per_sample_ms(mpc, stamps, s.specific_force, s.angular_velocity)
        solves = np.array(mpc.solve_times_s) * 1e3
        every.append(solves)
        print(f'{name:16s} solves {solves.size}: median {np.median(solves):.2f} ms, p99 '
              f'{np.percentile(solves, 99):.2f} ms, max {solves.max():.2f} ms; over '
              f'{TARGET_MS:g} ms {100 * np.mean(solves > TARGET_MS):.1f} %, over '
              f'{SAMPLE_MS:g} ms {100 * np.mean(solves > SAMPLE_MS):.1f} %; per sample MPC '
              f'{steps.mean():.3f} ms vs classical {base.mean():.4f} ms '
              f'({steps.mean() / base.mean():.0f}x); fallbacks {mpc.fallbacks or 0}',
              flush=True)
    solves = np.concatenate(every)
    print(f'median_ms={np.median(solves):.2f} p99_ms={np.percentile(solves, 99):.2f} '
          f'max_ms={solves.max():.2f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
