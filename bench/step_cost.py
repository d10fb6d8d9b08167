"""Per-sample cost of the streaming steps the live nodes run, in microseconds.

Input: 60 s of the ``fig6`` scenario at 1 kHz (60,001 samples), the bundled config. Each step
is timed alone, the median of ``--runs`` runs:

``washout``
    ``WashoutFilter.step`` (transfer to the washout position, eq. 5, and the washout, eqs. 1-4).
``ik``
    ``PoseLimiter.step`` on the washout's poses (inverse kinematics with the length and rate
    limits).
``washout_ik``
    Both, one after the other (the target: at most 20 us per sample).
``fk``
    ``forward_kinematics`` of the limited lengths, warm-started (what ``sensation_evaluator``
    does per joint state).
``perception_step``
    ``Perception.step`` for the configured occupants (over the first 2 s only: it is slow).
``perception_block``
    ``Perception.run`` on blocks of 50 samples, the node's path (``block_duration_s`` = 0.05 s
    at 1 kHz), per sample.
``washout_node``
    The washout filter node's whole callback body: read the serialized Imu, step, write the
    serialized pose and twist (``conversions``), without the middleware.

Then a breakdown of ``WashoutFilter.step`` (where its Python overhead goes), and one summary
line of ``name=value`` pairs.

Run: ``python bench/step_cost.py`` (about a minute); ``--runs 3`` is quicker.
"""

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from washout_ros import conversions as cv  # noqa: E402
from washout_ros.core import config as cfg  # noqa: E402
from washout_ros.core.perception import Perception  # noqa: E402
from washout_ros.core.platform import forward_kinematics, limit_run, PoseLimiter  # noqa: E402
from washout_ros.core.scenarios import make_scenario  # noqa: E402
from washout_ros.core.washout import _INDEX0, N_OUT, washout_kernel, WashoutFilter  # noqa: E402


def _median_us(fn, n_samples, runs):
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) / n_samples * 1e6)
    return float(np.median(times)), times


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=5)
    parser.add_argument('--params-file', default=None)
    args = parser.parse_args(argv)
    params = cfg.load_parameters(args.params_file or cfg.default_config_path())
    wp, r_w, centre = (cfg.washout_parameters(params), cfg.washout_position(params),
                       cfg.platform_centre(params))
    geometry = cfg.platform_geometry(params)
    occupants = cfg.occupants(params)
    sc = make_scenario('fig6', 1000.0, 60.0)
    n = sc.t.size
    stamps = (np.rint(sc.t * 1e9)).astype(np.int64) + 10**9
    f_rows = [tuple(r) for r in sc.specific_force]
    w_rows = [tuple(r) for r in sc.angular_velocity]
    offline = WashoutFilter(wp, r_w, centre).run(stamps, sc.specific_force, sc.angular_velocity)
    poses = [row for row in offline.pose]
    dt_s = np.diff(stamps, prepend=stamps[0] - 1_000_000) * 1e-9
    dts = dt_s.tolist()
    lengths = PoseLimiter(geometry).run(offline.pose, dt_s).lengths_m
    length_rows = [row for row in lengths]
    results = {}

    def washout():
        filt = WashoutFilter(wp, r_w, centre)
        for k in range(n):
            filt.step(stamps[k], f_rows[k], w_rows[k])

    def ik():
        lim = PoseLimiter(geometry)
        for k in range(n):
            lim.step(poses[k], dts[k])

    def washout_ik():
        filt = WashoutFilter(wp, r_w, centre)
        lim = PoseLimiter(geometry)
        last = None
        for k in range(n):
            s = int(stamps[k])
            row = filt.step(s, f_rows[k], w_rows[k])
            lim.step(row[0:6], (s - last) * 1e-9 if last is not None else 0.001)
            last = s

    def fk():
        q = np.zeros(6)
        for k in range(n):
            q = forward_kinematics(geometry, length_rows[k], q)

    short = 2000

    def perception_step():
        p = Perception(occupants, centre, wp.gravity_m_s2, wp.angular_acceleration_cutoff_hz)
        for k in range(short):
            p.step(stamps[k], f_rows[k], w_rows[k], poses[k])

    def perception_block():
        p = Perception(occupants, centre, wp.gravity_m_s2, wp.angular_acceleration_cutoff_hz)
        for a in range(0, n, 50):
            b = min(a + 50, n)
            p.run(stamps[a:b], sc.specific_force[a:b], sc.angular_velocity[a:b],
                  offline.pose[a:b])

    imu_bytes = [cv.ImuWriter('base_link').pack(s, f, w) for s, f, w in
                 zip(stamps.tolist(), f_rows, w_rows)]

    def washout_node():
        filt = WashoutFilter(wp, r_w, centre)
        pose_writer, twist_writer = cv.PoseWriter('platform_neutral'), \
            cv.TwistWriter('platform_neutral')
        for data in imu_bytes:
            stamp_ns, f, w = cv.imu_from_bytes(data)
            if not cv.finite(*f, *w):
                continue
            row = filt.step(stamp_ns, f, w)
            pose_writer.pack(stamp_ns, row[0:6])
            twist_writer.pack(stamp_ns, row[0:6], row[6:12])

    for fn in (washout, ik):       # compile/load the kernels before timing
        fn()
    print(f'step cost: fig6 at 1 kHz for 60 s ({n} samples), {len(occupants)} occupant(s), '
          f'median of {args.runs} runs, us per sample')
    cases = [('washout', washout, n), ('ik', ik, n), ('washout_ik', washout_ik, n),
             ('fk', fk, n), ('perception_step', perception_step, short),
             ('perception_block', perception_block, n), ('washout_node', washout_node, n)]
    for name, fn, count in cases:
        med, times = _median_us(fn, count, args.runs)
        results[name] = med
        print(f'  {name:18s} {med:8.2f} us   (runs: {", ".join(f"{t:.2f}" for t in times)})',
              flush=True)

    # where WashoutFilter.step spends its time (one sample, primed, regular interval)
    filt = WashoutFilter(wp, r_w, centre)
    for k in range(3):
        filt.step(stamps[k], f_rows[k], w_rows[k])
    f1, w1 = np.array([f_rows[3]]), np.array([w_rows[3]])
    out = np.empty((1, 1, N_OUT))
    kernel_args = (filt._step_banks, _INDEX0, filt._step_dt, f1, w1, filt._copies(),
                   filt._inertial, filt._state, True, out)
    m = 20000
    parts = {
        'washout_kernel call': lambda: washout_kernel(*kernel_args),
        'np.all(np.isfinite(x)) (called twice)': lambda: np.all(np.isfinite(f1)),
        'np.asarray(tuple).reshape(1, 3) (twice)': lambda: np.asarray(f_rows[3],
                                                                      dtype=float).reshape(1, 3),
        'limit_run call (PoseLimiter.step)': lambda: limit_run(
            geometry._joints, geometry._limits, np.zeros((1, 6)), np.full(1, 1e-3),
            np.concatenate([np.zeros(6), geometry.neutral_lengths_m])),
    }
    print('  breakdown (us per call):')
    for label, fn in parts.items():
        fn()
        t0 = time.perf_counter()
        for _ in range(m):
            fn()
        print(f'    {label:42s} {(time.perf_counter() - t0) / m * 1e6:6.2f}')
    target = 'met' if results['washout_ik'] <= 20.0 else 'missed'
    print(f'  washout + ik: {results["washout_ik"]:.2f} us per sample, target 20 us {target}')
    print('step_cost ' + ' '.join(f'{k}_us={v:.2f}' for k, v in results.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
