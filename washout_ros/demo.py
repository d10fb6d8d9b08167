"""``washout_demo``: the paper's Fig. 6 test signal through the whole cueing chain.

Prints the peak platform displacement and tilt, whether the platform returned to neutral, the
actuator usage and limit cuts, and each occupant's fidelity (MSE, correlation) at the common
washout position; writes a plot in the spirit of the paper's Fig. 5.
"""

import argparse
import os
import sys

import numpy as np

from washout_ros.core.chain import load_config, simulate
from washout_ros.core.errors import WashoutError
from washout_ros.core.scenarios import make_scenario, scenario_names

__all__ = ['main']


def _summary(scenario, res):
    out = res.washout
    r_w = res.washout_position_m
    pose = res.pose
    lines = [f'scenario {scenario.name}: {scenario.description}',
             f'  {scenario.t.size} samples at {scenario.rate_hz:.0f} Hz, washout position '
             f'{np.array2string(r_w, precision=3)} m']
    for i, axis in enumerate('xyz'):
        k = int(np.argmax(np.abs(pose[:, i])))
        lines.append(f'  peak {axis} displacement {pose[k, i]:+.4f} m at {scenario.t[k]:.2f} s')
    for i, axis in ((3, 'roll'), (4, 'pitch'), (5, 'yaw')):
        k = int(np.argmax(np.abs(pose[:, i])))
        lines.append(f'  peak {axis:5s} {np.degrees(pose[k, i]):+.3f} deg '
                     f'at {scenario.t[k]:.2f} s')
    tilt_rate = np.degrees(np.max(np.abs(np.diff(out.tilt, axis=0)) /
                                  np.diff(scenario.t)[:, None]))
    lines.append(f'  peak tilt-coordination rate {tilt_rate:.3f} deg/s')
    end = pose[-1]
    lines.append(f'  final pose: {np.abs(end[:3]).max() * 1000:.2f} mm, '
                 f'{np.degrees(np.abs(end[3:]).max()):.3f} deg from neutral')
    lines.append(f'  actuator usage sum|l_i - l_neutral|: mean {res.mean_actuator_usage_m:.4f} m, '
                 f'peak {res.actuator_usage_m.max():.4f} m; limits cut '
                 f'{100 * res.limited_fraction:.1f} % of samples')
    lines.append('  fidelity (perceived, vehicle vs simulator, beside the platform standing '
                 'still; MSE per unit time):')
    lines += [f'    {line}' for line in res.summary()]
    return '\n'.join(lines)


def _plot(path, scenario, out):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t = scenario.t
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    ax[0].plot(t, out.acceleration[:, 0], label='platform x acceleration (high-passed)')
    ax[0].plot(t, scenario.specific_force[:, 0], '--', label='vehicle specific force x')
    ax[0].set_ylabel('m/s$^2$')
    ax[1].plot(t, out.pose[:, 0] * 1000, label='x')
    ax[1].plot(t, out.pose[:, 2] * 1000, label='z')
    ax[1].set_ylabel('displacement, mm')
    ax[2].plot(t, np.degrees(out.pose[:, 4]), label='pitch')
    ax[2].plot(t, np.degrees(out.tilt[:, 1]), ':', label='pitch from tilt coordination')
    ax[2].set_ylabel('deg')
    ax[3].plot(t, np.degrees(scenario.angular_velocity[:, 1]), label='vehicle pitch rate')
    ax[3].plot(t, np.degrees(out.pose_rate[:, 4]), label='platform pitch rate')
    ax[3].set_ylabel('deg/s')
    ax[3].set_xlabel('time, s')
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc='upper right', fontsize=8)
    fig.suptitle(f'washout_ros: {scenario.name}, classical washout at the common position',
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(prog='washout_demo', description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', default='fig6', choices=scenario_names())
    parser.add_argument('--rate-hz', type=float, default=100.0)
    parser.add_argument('--duration-s', type=float, default=30.0)
    parser.add_argument('--params-file', default=None,
                        help='ROS 2 parameter file (default: the bundled config/washout.yaml)')
    parser.add_argument('--out', default='out', help='folder for the plot (default: out)')
    args = parser.parse_args(argv)
    try:
        config = load_config(args.params_file)
        scenario = make_scenario(args.scenario, args.rate_hz, args.duration_s)
        res = simulate(config, scenario.t, scenario.specific_force, scenario.angular_velocity)
    except WashoutError as exc:
        print(f'washout_demo: {exc}', file=sys.stderr)
        return 2
    print(_summary(scenario, res))
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, f'{scenario.name}_washout.png')
    _plot(path, scenario, res.washout)
    print(f'plot written to {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
