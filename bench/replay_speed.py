"""Replay speed: a 60 s, 1 kHz bag through ``washout_replay``'s path, against real time.

Writes a bag of the ``slalom_rough`` manoeuvre (the ``fig6`` test signal where the core lacks
it) at 1 kHz for 60 s into a temporary folder, warms the numba kernels up on a short bag, then
times, best of ``--repeat`` runs: the bulk read of ``vehicle/imu`` (``read_imu``), the whole
chain (``simulate``) and the metrics; and, separately, writing ``timeseries.csv`` and
``metrics.json``. Then the read alone, of that bag and of the same messages in rosbag2's sqlite3
storage (Humble's and Iron's default; copied with ``rosbags``, which the development set-up
installs). Last, the baselines for ``bag.py``'s own MCAP chunk reader: the same topic's raw
payloads through the two well-kept MCAP readers, ``rosbags.rosbag2.Reader.messages`` and
``mcap``'s ``iter_messages`` (payloads only, no decode: a lower bound of what reading through
them would cost). Prints each phase and the ratio of bag time to wall time, and ends with one
summary line of ``name=value`` pairs. The requirement is ``ratio >= 100``.

    python bench/replay_speed.py [--repeat 3] [--duration-s 60] [--rate-hz 1000]
"""

import argparse
import os
import tempfile
import time

from washout_ros.bag import read_imu
from washout_ros.core.scenarios import scenario_names
from washout_ros.make_bags import write_scenario_bag
from washout_ros.replay import load_merged_config, metrics, replay, write_outputs


def copy_to_sqlite3(src, dst):
    """The messages of the bag ``src`` into a rosbag2 sqlite3 bag ``dst``, with rosbags."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores

    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(src) as reader, Writer(dst, version=9,
                                       storage_plugin=StoragePlugin.SQLITE3) as writer:
        out = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=typestore)
               for c in reader.connections}
        for c, t, raw in reader.messages():
            writer.write(out[c.id], t, raw)


def payloads_rosbags(path, topic='/vehicle/imu'):
    """Log times and raw CDR payloads of ``topic``, through rosbags' reader."""
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        wanted = [c for c in reader.connections if c.topic == topic]
        return [(t, raw) for _, t, raw in reader.messages(connections=wanted)]


def payloads_mcap(path, topic='/vehicle/imu'):
    """Log times and raw CDR payloads of ``topic``, through the mcap package's reader."""
    from mcap.reader import make_reader

    out = []
    for name in sorted(os.listdir(path)):
        if name.endswith('.mcap'):
            with open(os.path.join(path, name), 'rb') as fh:
                out += [(m.log_time, m.data) for _, _, m in
                        make_reader(fh).iter_messages(topics=[topic])]
    return out


def best_read(path, repeat, read=read_imu):
    """Best of ``repeat`` ``read(path)`` calls, s."""
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        read(path)
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--duration-s', type=float, default=60.0)
    parser.add_argument('--rate-hz', type=float, default=1000.0)
    args = parser.parse_args()
    scenario = 'slalom_rough' if 'slalom_rough' in scenario_names() else 'fig6'
    config = load_merged_config()
    with tempfile.TemporaryDirectory() as tmp:
        warm = os.path.join(tmp, 'warm')
        write_scenario_bag(warm, scenario, args.rate_hz, 1.0)
        metrics(replay(warm, config))
        bag = os.path.join(tmp, 'bag')
        t0 = time.perf_counter()
        write_scenario_bag(bag, scenario, args.rate_hz, args.duration_s)
        print(f'wrote a {args.duration_s:g} s, {args.rate_hz:g} Hz {scenario} bag in '
              f'{time.perf_counter() - t0:.1f} s')
        best_replay = best_out = float('inf')
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            result = replay(bag, config)
            metrics(result)
            t1 = time.perf_counter()
            write_outputs(result, os.path.join(tmp, 'out'))
            t2 = time.perf_counter()
            best_replay = min(best_replay, t1 - t0)
            best_out = min(best_out, t2 - t1)
        samples = len(result.stamp_ns)
        sqlite = os.path.join(tmp, 'bag_sqlite3')
        copy_to_sqlite3(bag, sqlite)
        read_mcap = best_read(bag, args.repeat)
        read_sqlite = best_read(sqlite, args.repeat)
        read_rosbags = best_read(bag, args.repeat, payloads_rosbags)
        read_mcap_lib = best_read(bag, args.repeat, payloads_mcap)
    bag_s = args.duration_s
    ratio = bag_s / best_replay
    ratio_all = bag_s / (best_replay + best_out)
    print(f'read + chain + metrics: {best_replay:.3f} s for {samples} samples '
          f'({best_replay / samples * 1e6:.2f} us a sample): {ratio:.0f}x real time')
    print(f'+ timeseries.csv and metrics.json: {best_out:.3f} s: {ratio_all:.0f}x real time '
          'in all')
    print(f'read_imu alone: MCAP {read_mcap:.3f} s ({bag_s / read_mcap:.0f}x real time), '
          f'sqlite3 {read_sqlite:.3f} s ({bag_s / read_sqlite:.0f}x real time)')
    print(f'the same payloads, undecoded, through rosbags: {read_rosbags:.3f} s '
          f'({read_rosbags / read_mcap:.1f}x read_imu), through mcap.iter_messages: '
          f'{read_mcap_lib:.3f} s ({read_mcap_lib / read_mcap:.1f}x); read through rosbags, the '
          f'replay would be about {bag_s / (best_replay - read_mcap + read_rosbags):.0f}x real '
          'time')
    print(f'replay_speed: samples={samples} bag_s={bag_s:g} replay_s={best_replay:.3f} '
          f'ratio={ratio:.0f} outputs_s={best_out:.3f} ratio_with_outputs={ratio_all:.0f} '
          f'read_mcap_ratio={bag_s / read_mcap:.0f} read_sqlite3_ratio={bag_s / read_sqlite:.0f} '
          f'read_rosbags_s={read_rosbags:.3f} read_mcap_library_s={read_mcap_lib:.3f} '
          f'required=100 ok={ratio >= 100}')


if __name__ == '__main__':
    main()
