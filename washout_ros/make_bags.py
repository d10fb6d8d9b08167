"""``washout_make_bags``: write the bundled bags of ``bags/`` reproducibly.

``washout_make_bags [--out bags] [--rate-hz 100] [--scenario NAME ...]`` writes one rosbag2 bag
folder per scenario of :mod:`washout_ros.core.scenarios` (the paper's ``fig5`` and ``fig6``,
the realistic manoeuvres for tuning, :data:`~washout_ros.core.scenarios.REALISTIC`, and those held
out from it, :data:`~washout_ros.core.scenarios.HELD_OUT`), each holding ``vehicle/imu``
(``sensor_msgs/Imu``, frame ``base_link``) at ``--rate-hz``. Nothing depends on the clock or on
randomness: the stamps start at :data:`START_NS` and step by exactly ``1e9 / rate`` ns
(rounded), the log time equals the stamp, so running the command again gives the same bags
(byte for byte on one machine; on another CPU the floats may differ in the last bits).

Imu fields (REP-145): ``linear_acceleration`` is specific force (+9.81 on z at rest),
``angular_velocity`` rad/s, both at the CG in the body frame; no orientation is estimated, so
``orientation`` is the identity with ``orientation_covariance[0] = -1``; the other
covariances are 0 ("unknown").
"""

import argparse
import sys

import numpy as np
from sensor_msgs.msg import Imu

from washout_ros.bag import BagError, BagWriter
from washout_ros.core.errors import WashoutError
from washout_ros.core.scenarios import make_scenario, scenario_names

__all__ = ['START_NS', 'FRAME_ID', 'imu_message', 'write_imu_bag', 'write_scenario_bag',
           'main']

#: First stamp of every bundled bag: 2024-01-01T00:00:00Z, ns (a fixed, plausible epoch).
START_NS = 1_704_067_200 * 1_000_000_000
FRAME_ID = 'base_link'
_NS = 1_000_000_000


def imu_message(stamp_ns, specific_force, angular_velocity, frame_id=FRAME_ID):
    """A ``sensor_msgs/Imu`` of one sample (see the module docstring for the fields)."""
    msg = Imu()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), _NS)
    msg.header.frame_id = frame_id
    msg.orientation.w = 1.0
    msg.orientation_covariance[0] = -1.0
    a = msg.linear_acceleration
    a.x, a.y, a.z = (float(v) for v in specific_force)
    w = msg.angular_velocity
    w.x, w.y, w.z = (float(v) for v in angular_velocity)
    return msg


def write_imu_bag(path, stamp_ns, specific_force, angular_velocity, topic='vehicle/imu',
                  overwrite=False):
    """Write arrays as a bag of ``sensor_msgs/Imu``.

    Parameters
    ----------
    path : str or os.PathLike
        Bag folder to create.
    stamp_ns : array_like, shape (N,), int
        Stamps (also the log times), ns.
    specific_force : array_like, shape (N, 3)
        m/s^2, +g on z at rest.
    angular_velocity : array_like, shape (N, 3)
        rad/s.
    """
    stamps = np.asarray(stamp_ns, dtype=np.int64)
    with BagWriter(path, overwrite=overwrite) as bag:
        bag.add_topic(topic, Imu)
        for s, f, w in zip(stamps.tolist(), np.asarray(specific_force).tolist(),
                           np.asarray(angular_velocity).tolist()):
            bag.write(topic, imu_message(s, f, w), s)
    return path


def write_scenario_bag(path, name, rate_hz=100.0, duration_s=None, overwrite=False):
    """Write the scenario ``name`` as a bag; ``duration_s`` None keeps the scenario's default.
    """
    kwargs = {} if duration_s is None else {'duration_s': duration_s}
    scenario = make_scenario(name, rate_hz, **kwargs)
    step_ns = int(round(_NS / float(rate_hz)))
    stamps = START_NS + np.arange(scenario.t.size, dtype=np.int64) * step_ns
    return write_imu_bag(path, stamps, scenario.specific_force, scenario.angular_velocity,
                         overwrite=overwrite)


def main(argv=None):
    parser = argparse.ArgumentParser(prog='washout_make_bags', description=__doc__.split('\n')[0])
    parser.add_argument('--out', default='bags', help='folder for the bags (default: bags)')
    parser.add_argument('--rate-hz', type=float, default=100.0)
    parser.add_argument('--scenario', action='append', choices=scenario_names(),
                        help='scenario to write (repeat; default: all)')
    args = parser.parse_args(argv)
    try:
        for name in args.scenario or scenario_names():
            path = f'{args.out}/{name}'
            write_scenario_bag(path, name, args.rate_hz, overwrite=True)
            print(f'washout_make_bags: wrote {path}')
    except (BagError, WashoutError, OSError) as exc:
        print(f'washout_make_bags: error: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
