"""The live graph as four processes: messages lost and end-to-end latency at 100-1,000 Hz.

For each rate, ``vehicle_model`` (the ``fig6`` scenario, played once), ``washout_filter``,
``inverse_kinematics`` and ``sensation_evaluator`` run as separate processes on a private
``ROS_DOMAIN_ID`` with the bundled ``config/washout.yaml``. This process subscribes to
``platform/joint_states`` (reliable, deep history, so the instrument itself loses nothing), to
``vehicle/imu`` (the stamps sent) and to ``diagnostics`` (for the number of samples
``vehicle_model`` published). Latency is the time of receipt here minus the ``vehicle/imu``
stamp the joint state carries (stamps are the vehicle model's clock, the system clock without
``use_sim_time``): three middleware hops and three Python callbacks (washout, inverse
kinematics, this subscriber).

Only joint states that answer a vehicle sample (whose stamp is one of the ``vehicle/imu``
stamps) count as received and enter the latency. Once the scenario has ended,
``inverse_kinematics`` sees no input for ``input_timeout_s`` and fades the platform to neutral
(a fault, by design), publishing joint states with stamps of its own that continue from the
last one; those are counted apart as ``fade`` (their "latency" would be the timeout, about
500 ms, and they answered nothing).

Printed per rate: samples sent (published by ``vehicle_model``), joint states that answer one
(received), lost, fade samples, latency p50 / p99 / max, and each process's CPU use over the
run. The last line is one summary of ``name=value`` pairs.

Run: ``python bench/live_graph.py`` (about 75 s: 20 s per rate plus start-up);
``--duration-s 5 --rates 1000`` for a quick look; ``--method mpc`` runs ``washout_filter`` with
the model predictive cueing.
"""

import argparse
import os
import sys
import tempfile
import threading
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
import rclpy  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402

from washout_ros.conversions import imu_from_bytes  # noqa: E402
from washout_ros.core.config import default_config_path  # noqa: E402
from washout_ros.nodes.common import make_executor  # noqa: E402
from washout_ros.nodes.processes import (  # noqa: E402
    DOWNSTREAM,
    DownstreamWatch,
    GraphProcesses,
    unique_domain_id,
)

RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                        reliability=ReliabilityPolicy.RELIABLE)


class Recorder:
    """Joint-state stamps and receipt times, vehicle stamps; the vehicle model's count."""

    def __init__(self, node):
        self.stamps = []
        self.receipt_ns = []
        self.vehicle_stamps = set()
        self.published = None
        self.finished = False
        self.node_samples = {}
        node.create_subscription(JointState, 'platform/joint_states', self._on_joints,
                                 RECORD_QOS)
        node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diag, RECORD_QOS)
        node.create_subscription(Imu, 'vehicle/imu', self._on_imu, RECORD_QOS, raw=True)

    def _on_imu(self, data):
        self.vehicle_stamps.add(imu_from_bytes(data)[0])

    def _on_joints(self, msg):
        self.receipt_ns.append(time.time_ns())
        self.stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def _on_diag(self, msg):
        for st in msg.status:
            kv = {v.key: v.value for v in st.values}
            if 'samples' in kv:
                self.node_samples[st.name.split(':')[0]] = int(kv['samples'])
            if st.name.endswith('vehicle motion'):
                kv = {v.key: v.value for v in st.values}
                self.published = int(kv['samples_published'])
                self.finished = kv['finished'] == 'True'


def run_rate(rate_hz, duration_s, domain_id, log_dir, method='classical'):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node('live_graph_bench', context=ctx)
    rec = Recorder(node)
    watch = DownstreamWatch(node)
    executor = make_executor(ctx)
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    params = {'*': {'rate_hz': float(rate_hz)},
              # readers of vehicle/imu: the washout filter, the evaluator and this bench (which
              # counts the samples sent from what it hears: a sample it missed is "lost")
              'vehicle_model': {'scenario': 'fig6', 'scenario_duration_s': float(duration_s),
                                'start_after_subscribers': 3, 'start_delay_s': 0.5},
              'washout_filter': {'method': method}}
    config = default_config_path()
    downstream = GraphProcesses(domain_id, config, params, executables=DOWNSTREAM,
                                log_dir=log_dir)
    source = GraphProcesses(domain_id, config, params, executables=['vehicle_model'],
                            log_dir=log_dir)
    cpu0 = cpu1 = None
    try:
        downstream.start()
        deadline = time.monotonic() + 30.0
        while not watch.ready(1) and time.monotonic() < deadline:
            time.sleep(0.05)
        if not watch.ready(1):
            raise RuntimeError(f'the downstream graph never connected: {watch.missing(1)} '
                               f'(logs in {log_dir})')
        source.start()
        deadline = time.monotonic() + duration_s + 30.0
        while not rec.finished and time.monotonic() < deadline:
            time.sleep(0.1)
            if cpu0 is None and rec.stamps:
                cpu0, t_cpu0 = {**source.cpu_seconds(), **downstream.cpu_seconds()}, \
                    time.monotonic()
            if len(source.alive()) + len(downstream.alive()) < 4:
                raise RuntimeError(f'a process died (logs in {log_dir})')
        time.sleep(1.0)      # stragglers
        cpu1, t_cpu1 = {**source.cpu_seconds(), **downstream.cpu_seconds()}, time.monotonic()
    finally:
        source.stop()
        downstream.stop()
        stop.set()
        thread.join()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    stamps = np.array(rec.stamps, dtype=np.int64)
    answers = np.isin(stamps, np.fromiter(rec.vehicle_stamps, dtype=np.int64,
                                          count=len(rec.vehicle_stamps)))
    fade = int(np.unique(stamps[~answers]).size)
    latency_ms = (np.array(rec.receipt_ns, dtype=np.int64)[answers] - stamps[answers]) * 1e-6
    received = int(np.unique(stamps[answers]).size)
    sent = rec.published if rec.published is not None else -1
    cpu = {}
    if cpu0 and cpu1:
        span = t_cpu1 - t_cpu0
        cpu = {n: 100.0 * (cpu1.get(n, 0.0) - cpu0.get(n, 0.0)) / span for n in cpu0}
    return {'sent': sent, 'received': received, 'lost': sent - received, 'fade': fade,
            'vehicle_seen': len(rec.vehicle_stamps),
            'p50_ms': float(np.percentile(latency_ms, 50)) if received else float('nan'),
            'p99_ms': float(np.percentile(latency_ms, 99)) if received else float('nan'),
            'max_ms': float(latency_ms.max()) if received else float('nan'), 'cpu': cpu,
            'node_samples': rec.node_samples, 'stamps': stamps, 'latency_ms': latency_ms}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[100.0, 500.0, 1000.0])
    parser.add_argument('--duration-s', type=float, default=20.0)
    parser.add_argument('--method', choices=('classical', 'mpc'), default='classical',
                        help="washout_filter's cueing method")
    args = parser.parse_args(argv)
    print(f'live graph: 4 processes, fig6 scenario for {args.duration_s:g} s per rate, '
          f'method {args.method}, {os.cpu_count()} CPUs')
    results = {}
    with tempfile.TemporaryDirectory() as log_dir:
        for i, rate in enumerate(args.rates):
            r = run_rate(rate, args.duration_s, unique_domain_id(i), log_dir, args.method)
            results[rate] = r
            cpu = ', '.join(f'{n} {c:.0f} %' for n, c in r['cpu'].items())
            print(f'{rate:6.0f} Hz: sent {r["sent"]}, received {r["received"]}, lost '
                  f'{r["lost"]}, fade after the end {r["fade"]}; latency p50 '
                  f'{r["p50_ms"]:.2f} ms, p99 {r["p99_ms"]:.2f} ms, max {r["max_ms"]:.2f} ms; '
                  f'CPU {cpu}', flush=True)
    pairs = []
    for rate, r in results.items():
        tag = f'{rate:.0f}hz'
        pairs += [f'sent_{tag}={r["sent"]}', f'received_{tag}={r["received"]}',
                  f'lost_{tag}={r["lost"]}', f'fade_{tag}={r["fade"]}',
                  f'p50_ms_{tag}={r["p50_ms"]:.2f}',
                  f'p99_ms_{tag}={r["p99_ms"]:.2f}']
    print('live_graph ' + ' '.join(pairs))
    return 0


if __name__ == '__main__':
    sys.exit(main())
