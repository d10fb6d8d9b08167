"""Soak: the live graph at 1 kHz on a fuzzed ``vehicle/imu`` for minutes; limits never left.

Four processes on a private ``ROS_DOMAIN_ID``: ``washout_filter``, ``inverse_kinematics`` and
``sensation_evaluator`` (:class:`washout_ros.nodes.processes.GraphProcesses`) and, in place of
``vehicle_model``, a fuzzing publisher of ``vehicle/imu`` (this script with ``--fuzzer``). The
fuzzer sends a plausible vehicle motion on a 1 kHz grid of node-clock stamps and, at random
about every ``--event-period-s``, one of: NaN, Inf, 1e6 m/s^2 (or rad/s), a repeated stamp, a
stamp back by a few ms, a jump of the time base forward or back by minutes, a burst (up to 200
samples at once), dropped samples, and a publisher that goes away for a second and comes back.

This process listens to everything and counts: messages in (``vehicle/imu``) and out (poses,
joint states, sensations), the latency from an IMU sample to the joint state of the same stamp
(both as received here), limit violations on ``platform/joint_states`` (a length outside
``[l_min, l_max]``, a rate above ``max_rate``, a length step larger than ``max_rate`` times
the stamp interval, a stamp not after the previous one), any NaN/Inf on any output, the faults
``inverse_kinematics`` reported, and the resident memory of each process at the start (after
``--warmup-s``) and at the end. The last line is one summary of ``name=value`` pairs.

Latency is reported in two parts. *On schedule*: every sample but those that arrived within
``BURST_WINDOW_S`` (250 ms) after a burst; its maximum is the figure held against the target
(``TARGET_MS``, 10 ms). *Bursts*: up to 200 samples (200 ms of motion) arrive at once, and each
node takes them one message at a time (washout_filter about 0.08 ms and inverse_kinematics
0.05 ms of CPU a message on this machine, publishing included), so the last of them waits for
the rest: what counts there is how soon the graph is back on schedule
(``burst_recovery_max_ms``, from the burst to the last sample above the target).

Beside them runs a scheduling probe (this script with ``--probe``, at the control path's
priority): it sleeps to every millisecond and logs the wake-ups that come more than 2 ms late,
the machine's own stalls (the hypervisor's, the kernel's), which no process of that priority
could avoid. The worst latencies are shown with the probe's largest stall while the sample
was on its way, and the summary adds ``machine_max_stall_ms``.

With ``--realtime-priority N`` the control path (washout_filter, inverse_kinematics, the
fuzzing sensor and this monitor) runs under ``SCHED_FIFO`` at ``N`` (the nodes'
``realtime_priority`` parameter), as a platform's control computer would; the sensation
evaluator stays under the ordinary scheduler.

Usage: ``python bench/soak.py [--duration-s 600] [--rate-hz 1000] [--realtime-priority 50]``;
exit code 1 when a limit was violated, a NaN/Inf was published or a process died.
"""

import argparse
import gc
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from washout_ros import conversions as cv
from washout_ros.core import config as cfg
from washout_ros.nodes.common import (
    make_executor,
    renice_process,
    set_realtime_process,
    ShutdownSignals,
    spin_until_shutdown,
    STREAM_QOS,
    watch_garbage_collection,
)
from washout_ros.nodes.processes import DOWNSTREAM, GraphProcesses, unique_domain_id

__all__ = ['main']

G = 9.80665
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                  reliability=ReliabilityPolicy.RELIABLE)
#: The latency target of a sample on schedule, ms (bursts: their recovery time is reported).
TARGET_MS = 10.0
#: Samples that arrive this long after a burst count as the burst's, not as on schedule.
BURST_WINDOW_S = 0.25
EVENTS = ('nan', 'inf', 'huge', 'repeat', 'back', 'jump', 'jump_back', 'burst', 'drop',
          'vanish')
#: The scheduling probe wakes every PROBE_PERIOD_S and logs every wake-up later than
#: PROBE_REPORT_MS.
PROBE_PERIOD_S = 0.001
PROBE_REPORT_MS = 2.0


# ------------------------------------------------------------------------------------------
# the fuzzing publisher (its own process)
# ------------------------------------------------------------------------------------------

def fuzzer(rate_hz, event_period_s, seed):
    from sensor_msgs.msg import Imu

    stop = ShutdownSignals().install()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('imu_fuzzer')
    writer = cv.ImuWriter('base_link')
    rng = np.random.default_rng(seed)
    period_ns = int(round(1e9 / rate_hz))
    state = {'pub': node.create_publisher(Imu, 'vehicle/imu', STREAM_QOS), 'offset_ns': 0,
             'k': 0, 'next_event_ns': None, 'silent_until_ns': 0, 'sent': 0}
    t0 = node.get_clock().now().nanoseconds

    def sample(k):
        t = k / rate_hz
        f = [2.0 * math.sin(0.7 * t) + 0.3 * rng.normal(), 1.5 * math.sin(0.45 * t),
             G + 0.5 * math.sin(2.1 * t)]
        w = [0.1 * math.sin(0.9 * t), 0.08 * math.sin(1.3 * t), 0.2 * math.sin(0.3 * t)]
        return f, w

    def send(stamp_ns, f, w):
        state['pub'].publish(writer.pack(stamp_ns, f, w))
        state['sent'] += 1

    def tick():
        now = node.get_clock().now().nanoseconds
        if now < state['silent_until_ns']:
            return
        if state['pub'] is None:
            state['pub'] = node.create_publisher(Imu, 'vehicle/imu', STREAM_QOS)
        if state['next_event_ns'] is None:
            state['next_event_ns'] = now + int(rng.exponential(event_period_s) * 1e9)
        target = (now - t0) // period_ns
        if target - state['k'] > 1000:       # far behind (a stall): skip ahead, as a drop
            state['k'] = target - 1
        while state['k'] < target:
            state['k'] += 1
            k = state['k']
            stamp = t0 + k * period_ns + state['offset_ns']
            f, w = sample(k)
            if now >= state['next_event_ns']:
                state['next_event_ns'] = now + int(rng.exponential(event_period_s) * 1e9)
                event = EVENTS[int(rng.integers(len(EVENTS)))]
                # for the monitor's report of what came before the worst latencies
                size = int(rng.integers(10, 200)) if event == 'burst' else 0
                print(f'event {event} {time.monotonic():.6f} {size}', file=sys.stderr,
                      flush=True)
                if event == 'nan':
                    f[int(rng.integers(3))] = math.nan
                elif event == 'inf':
                    w[int(rng.integers(3))] = math.inf * rng.choice([-1, 1])
                elif event == 'huge':
                    f = list(rng.choice([-1e6, 1e6], 3))
                    w = list(rng.choice([-1e6, 1e6], 3))
                elif event == 'repeat':
                    send(stamp - period_ns, f, w)
                elif event == 'back':
                    send(stamp - int(rng.integers(2, 50)) * period_ns, f, w)
                elif event in ('jump', 'jump_back'):
                    sign = 1 if event == 'jump' else -1
                    state['offset_ns'] += sign * int(rng.integers(60, 600)) * 10**9
                    stamp = t0 + k * period_ns + state['offset_ns']
                elif event == 'burst':
                    for _ in range(size):
                        send(stamp, f, w)
                        state['k'] += 1
                        stamp = t0 + state['k'] * period_ns + state['offset_ns']
                elif event == 'drop':
                    state['k'] += int(rng.integers(2, 500))
                    continue
                elif event == 'vanish':
                    node.destroy_publisher(state['pub'])
                    state['pub'] = None
                    state['silent_until_ns'] = now + 10**9
                    state['k'] += rate_hz
                    return
            send(stamp, f, w)

    node.create_timer(1.0 / rate_hz, tick)
    ex = make_executor()
    ex.add_node(node)
    gc.collect()
    gc.freeze()
    try:
        spin_until_shutdown(ex, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        stop.ignore_from_now_on()
    return 0


# ------------------------------------------------------------------------------------------
# the scheduling probe (its own process)
# ------------------------------------------------------------------------------------------

def probe():
    """The machine's own scheduling latency beside the graph (what cyclictest measures): a
    loop that sleeps to the next millisecond and logs, on stderr, every wake-up later than
    PROBE_REPORT_MS as ``stall <monotonic s> <late ms>``, until SIGTERM. It runs at the
    control path's priority; a stall it sees is one no process of that priority could
    avoid (the hypervisor, the kernel), and the graph's latency cannot be below it."""
    import signal

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    nxt = time.monotonic() + PROBE_PERIOD_S
    while not stop:
        time.sleep(max(0.0, nxt - time.monotonic()))
        now = time.monotonic()
        late_ms = (now - nxt) * 1e3
        if late_ms > PROBE_REPORT_MS:
            print(f'stall {now:.6f} {late_ms:.2f}', file=sys.stderr, flush=True)
        nxt += PROBE_PERIOD_S
        if now > nxt:
            nxt = now + PROBE_PERIOD_S      # after a stall: on from now, no catching up
    return 0


def probe_stalls(probe_log):
    """The probe's stalls as ``(monotonic time at its end, ms)``."""
    out = []
    try:
        with open(probe_log, encoding='utf-8') as fh:
            for line in fh:
                parts = line.split()
                if len(parts) == 3 and parts[0] == 'stall':
                    out.append((float(parts[1]), float(parts[2])))
    except OSError:
        pass
    return out


# ------------------------------------------------------------------------------------------
# the monitor
# ------------------------------------------------------------------------------------------

def _rss_mb(pid):
    try:
        with open(f'/proc/{pid}/status') as fh:
            for line in fh:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


class Monitor:
    def __init__(self, node, geometry):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import Imu, JointState

        self.lmin, self.lmax = geometry.min_length_m, geometry.max_length_m
        self.rmax = geometry.max_rate_m_s
        self.counts = dict.fromkeys(('imu_in', 'poses_out', 'joint_states_out',
                                     'sensations_out'), 0)
        self.violations = 0
        self.violation_kinds = {}
        self.nonfinite = 0
        self.imu_arrival = {}
        self.latencies = []
        self.latency_times = []
        self.pose_arrival = {}
        self.pose_latencies = []     # imu -> pose of the same stamp, s (NaN: not seen)
        self.offset_ns = 0           # inverse_kinematics' stamp offset (after a time base
                                     # went back), from its diagnostics
        self.prev = None
        self.ik_values = {}
        self.ik_levels = set()
        node.create_subscription(Imu, 'vehicle/imu', self.on_imu, DEEP, raw=True)
        node.create_subscription(PoseStamped, 'platform/pose', self.on_pose, DEEP, raw=True)
        node.create_subscription(JointState, 'platform/joint_states', self.on_joints, DEEP,
                                 raw=True)
        node.create_subscription(Imu, 'sensation/driver/simulator', self.on_sensation, DEEP,
                                 raw=True)
        node.create_subscription(DiagnosticArray, 'diagnostics', self.on_diag, DEEP)

    def window(self, t_start, t_end):
        """Keep the latencies of vehicle samples that arrived in ``[t_start, t_end]``."""
        keep = [i for i, t in enumerate(self.latency_times) if t_start <= t <= t_end]
        self.latencies = [self.latencies[i] for i in keep]
        self.pose_latencies = [self.pose_latencies[i] for i in keep]
        self.latency_times = [self.latency_times[i] for i in keep]

    def violation(self, kind):
        self.violations += 1
        self.violation_kinds[kind] = self.violation_kinds.get(kind, 0) + 1

    def on_imu(self, data):
        stamp, _, _ = cv.imu_from_bytes(data)
        self.counts['imu_in'] += 1
        self.imu_arrival[stamp] = time.monotonic()
        if len(self.imu_arrival) > 20000:
            for k in list(self.imu_arrival)[:10000]:
                del self.imu_arrival[k]

    def on_pose(self, data):
        stamp, pose = cv.pose_from_bytes(data)
        self.counts['poses_out'] += 1
        self.pose_arrival[stamp] = time.monotonic()
        if len(self.pose_arrival) > 20000:
            for k in list(self.pose_arrival)[:10000]:
                del self.pose_arrival[k]
        if pose is None:
            self.nonfinite += 1

    def on_sensation(self, data):
        _, f, w = cv.imu_from_bytes(data)
        self.counts['sensations_out'] += 1
        if not cv.finite(*f, *w):
            self.nonfinite += 1

    def on_joints(self, data):
        now = time.monotonic()
        from washout_ros.core.platform import LEG_NAMES
        stamp, lengths, rates = cv.joint_state_from_bytes(data, LEG_NAMES)
        self.counts['joint_states_out'] += 1
        if lengths is None or not cv.finite(*lengths, *rates):
            self.nonfinite += 1
            return
        if min(lengths) < self.lmin or max(lengths) > self.lmax:
            self.violation('length')
        if max(abs(r) for r in rates) > self.rmax:
            self.violation('rate')
        if self.prev is not None:
            s0, l0 = self.prev
            if stamp <= s0:
                self.violation('stamp_order')
            else:
                bound = self.rmax * (stamp - s0) * 1e-9
                if max(abs(a - b) for a, b in zip(lengths, l0)) > bound * (1 + 1e-12) + 1e-15:
                    self.violation('rate_vs_stamps')
        self.prev = (stamp, list(lengths))
        # After a time base that went back, inverse_kinematics adds a constant offset to keep
        # its stamps increasing (stamp_offset_ns on diagnostics, sent as it resumes); fade
        # samples have stamps of their own and answer no vehicle sample.
        # The offset known here may be stale by one resume, and the other stamp may name a
        # sample of an older time base still in the table: the answer is the candidate that
        # arrived last.
        arrivals = [(t, k) for k in {stamp - self.offset_ns, stamp}
                    if (t := self.imu_arrival.get(k)) is not None]
        t_in, key = max(arrivals) if arrivals else (None, None)
        if t_in is not None:
            self.latencies.append(now - t_in)
            self.latency_times.append(t_in)
            t_pose = self.pose_arrival.get(key)
            self.pose_latencies.append(math.nan if t_pose is None else t_pose - t_in)

    def on_diag(self, msg):
        for st in msg.status:
            if st.name.endswith('actuator limits'):
                self.ik_levels.add(int.from_bytes(st.level, 'little')
                                   if isinstance(st.level, bytes) else int(st.level))
                self.ik_values = {v.key: v.value for v in st.values}
                if 'stamp_offset_ns' in self.ik_values:
                    self.offset_ns = int(self.ik_values['stamp_offset_ns'])


def fuzz_events(fuzzer_log):
    """The fuzzer's events as ``(monotonic time, name, size)``: ``size`` is a burst's count of
    samples sent at once (0 for the other events)."""
    events = []
    try:
        with open(fuzzer_log, encoding='utf-8') as fh:
            for line in fh:
                parts = line.split()
                if len(parts) >= 3 and parts[0] == 'event':
                    size = int(parts[3]) if len(parts) > 3 else 0
                    events.append((float(parts[2]), parts[1], size))
    except OSError:
        pass
    return events


def after_bursts(times, events, window_s):
    """Mask of the samples that arrived within ``window_s`` after a burst was sent: they wait
    behind it (up to 200 samples arrive at once and are processed one by one), so their
    latency is the burst's drain, not a stall."""
    mask = np.zeros(times.size, dtype=bool)
    for t, name, _ in events:
        if name == 'burst':
            mask |= (times >= t) & (times < t + window_s)
    return mask


def burst_recovery(times, lat_ms, events, window_s, target_ms):
    """Per burst ``(size, worst latency ms, recovery ms)``: recovery is the time from the burst
    to the arrival of the last sample within ``window_s`` whose latency was above
    ``target_ms`` (0: none was)."""
    out = []
    for t, name, size in events:
        if name != 'burst':
            continue
        sel = (times >= t) & (times < t + window_s)
        if not np.any(sel):
            continue
        late = times[sel][lat_ms[sel] > target_ms]
        out.append((size, float(np.max(lat_ms[sel])),
                    1e3 * float(late.max() - t) if late.size else 0.0))
    return out


def worst_latencies(mon, events, exclude=None, n=8, stalls=()):
    """The ``n`` largest latencies (of the samples not in ``exclude``), each with the fuzz event
    just before it (if within 1 s), what a stall follows tells what causes it, and the
    largest stall of the scheduling probe while that sample was on its way (``stalls``,
    :func:`probe_stalls`)."""
    if not mon.latencies:
        return 'none'
    lat = np.array(mon.latencies) * 1e3
    pose = np.array(mon.pose_latencies) * 1e3
    times = np.array(mon.latency_times)
    t0 = times[0]
    if exclude is not None:
        lat = np.where(exclude, -np.inf, lat)
    out = []
    taken = []
    for i in np.argsort(lat)[::-1]:
        if len(out) == n or not np.isfinite(lat[i]):
            break
        if any(abs(times[i] - t) < 0.5 for t in taken):
            continue                 # the same stall: its queued samples follow it
        taken.append(times[i])
        before = [(t, e) for t, e, _ in events if t <= times[i]]
        cause = ''
        if before and times[i] - before[-1][0] < 1.0:
            cause = f', {before[-1][1]} {1e3 * (times[i] - before[-1][0]):.0f} ms before'
        machine = [ms for t, ms in stalls
                   if times[i] - 0.005 <= t <= times[i] + lat[i] * 1e-3 + 0.005]
        if machine:
            cause += f', machine stall {max(machine):.1f} ms'
        out.append(f'{lat[i]:.1f} ms at {times[i] - t0:.1f} s (to platform/pose '
                   f'{pose[i]:.1f} ms{cause})')
    return '; '.join(out)


def _applied(apply, value):
    """``apply(value)`` (``renice_process`` or ``set_realtime_process``: every thread, the
    middleware's too); the value applied (0 when none or refused)."""
    if not value:
        return 0
    try:
        apply(value)
    except OSError:
        return 0
    return value


def _control_priority(nice, realtime_priority):
    """The control path's priority for this process: ``cpu_nice`` and ``realtime_priority``
    as the nodes apply them; the two values applied."""
    return _applied(renice_process, nice), _applied(set_realtime_process, realtime_priority)


def run_soak(duration_s, rate_hz, warmup_s, event_period_s, seed, control_nice,
             realtime_priority=0):
    domain = unique_domain_id(97)
    # The control path (the fuzzing sensor, washout_filter, inverse_kinematics) and this
    # monitor get a core first (cpu_nice, and SCHED_FIFO with realtime_priority); the
    # sensation evaluator keeps its default (+10).
    params = {'inverse_kinematics': {'rate_hz': rate_hz, 'cpu_nice': control_nice,
                                     'realtime_priority': realtime_priority},
              'washout_filter': {'cpu_nice': control_nice,
                                 'realtime_priority': realtime_priority}}
    config = cfg.default_config_path()
    geometry = cfg.platform_geometry(cfg.load_parameters(config))
    logs = tempfile.mkdtemp(prefix='soak_')
    graph = GraphProcesses(domain, config, params, executables=DOWNSTREAM, log_dir=logs)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('soak_monitor', context=ctx)
    ex = make_executor(ctx)
    ex.add_node(node)
    fuzz = prober = None
    try:
        graph.start()
        mon = Monitor(node, geometry)

        def spin(seconds, condition=None):
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline and not (condition and condition()):
                ex.spin_once(timeout_sec=0.01)

        spin(30.0, lambda: (node.count_subscribers('vehicle/imu') >= 3
                            and node.count_publishers('platform/joint_states') >= 1
                            and node.count_subscribers('platform/pose') >= 1))
        prober = subprocess.Popen([sys.executable, os.path.abspath(__file__), '--probe',
                                   '--control-nice', str(control_nice), '--realtime-priority',
                                   str(realtime_priority)], env=env, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL,
                                  stderr=open(os.path.join(logs, 'probe.log'), 'w'))
        fuzz = subprocess.Popen([sys.executable, os.path.abspath(__file__), '--fuzzer',
                                 '--rate-hz', str(rate_hz), '--event-period-s',
                                 str(event_period_s), '--seed', str(seed), '--control-nice',
                                 str(control_nice), '--realtime-priority',
                                 str(realtime_priority)], env=env,
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=open(os.path.join(logs, 'fuzzer.log'), 'w'))
        spin(20.0, lambda: node.count_publishers('vehicle/imu') >= 1)
        # The monitor is the instrument: a full collection of its heap (rclpy, numpy: about
        # 70 ms) between a vehicle sample and its joint state read as a 70 ms latency of the
        # graph. What start-up made stays; the counting allocates nothing cyclic.
        gc.collect()
        gc.freeze()
        watch_garbage_collection(float(os.environ.get('WASHOUT_ROS_GC_LOG_MS', '1e9')))
        reniced, realtime = _control_priority(control_nice, realtime_priority)
        pids = {**{n: p.pid for n, p in graph.processes.items()}, 'fuzzer': fuzz.pid}
        spin(min(warmup_s, duration_s / 2))
        rss0 = {n: _rss_mb(p) for n, p in pids.items()}
        load0 = os.getloadavg()[0]
        t_start = time.monotonic()
        spin(duration_s)
        t_end = time.monotonic()
        elapsed = t_end - t_start
        rss1 = {n: _rss_mb(p) for n, p in pids.items()}
        alive = len(graph.alive()) + (fuzz.poll() is None)
        fuzz.terminate()
        # spinning meanwhile: the answers to the last samples are counted when they come, not
        # after a wait in which this monitor read nothing
        spin(5.0, lambda: fuzz.poll() is not None)
        if fuzz.poll() is None:
            fuzz.kill()
            fuzz.wait()
        spin(0.5)
    finally:
        if fuzz is not None and fuzz.poll() is None:
            fuzz.kill()
            fuzz.wait()
        if prober is not None:
            prober.terminate()
            try:
                prober.wait(5.0)
            except subprocess.TimeoutExpired:
                prober.kill()
                prober.wait()
        codes = graph.stop()
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)

    # latency over the run: from the start, after the warm-up, to the end, before the fuzzer
    # is stopped (what is in flight then is the shutdown)
    mon.window(t_start, t_end)
    lat_all = np.array(mon.latencies) * 1e3 if mon.latencies else np.array([math.nan])
    times = np.array(mon.latency_times) if mon.latencies else np.array([math.nan])
    events = fuzz_events(os.path.join(logs, 'fuzzer.log'))
    burst = after_bursts(times, events, BURST_WINDOW_S)
    lat = lat_all[~burst] if np.any(~burst) else np.array([math.nan])
    recovery = burst_recovery(times, lat_all, events, BURST_WINDOW_S, TARGET_MS)
    stalls = [(t, ms) for t, ms in probe_stalls(os.path.join(logs, 'probe.log'))
              if t_start <= t <= t_end]
    faults = {k[len('faults_'):]: v for k, v in mon.ik_values.items() if k.startswith('faults_')}
    print(f'logs: {logs}; exit codes {codes}')
    print(f'messages in: {mon.counts["imu_in"]} vehicle/imu; out: {mon.counts["poses_out"]} '
          f'platform/pose, {mon.counts["joint_states_out"]} platform/joint_states, '
          f'{mon.counts["sensations_out"]} sensation/driver/simulator')
    print(f'latency imu -> joint state of the same stamp, samples on schedule: max '
          f'{np.max(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, median '
          f'{np.median(lat):.2f} ms ({lat.size} pairs; left out: {int(burst.sum())} that '
          f'arrived within {1e3 * BURST_WINDOW_S:.0f} ms after one of {len(recovery)} bursts)')
    print('worst on schedule, one per stall: ' + worst_latencies(mon, events, burst,
                                                                  stalls=stalls))
    print(f"scheduling probe (a process at the control path's priority waking every "
          f'{1e3 * PROBE_PERIOD_S:g} ms): {len(stalls)} wake-ups later than '
          f'{PROBE_REPORT_MS:g} ms, the latest {max((ms for _, ms in stalls), default=0):.1f} '
          f'ms')
    if recovery:
        sizes, worst, rec = (np.array(c) for c in zip(*recovery))
        i = int(np.argmax(rec))
        print(f'bursts (10-200 samples sent at once): worst latency {worst.max():.1f} ms; back '
              f'under {TARGET_MS:g} ms within {rec.max():.0f} ms of the burst at most (that '
              f'burst: {sizes[i]} samples), median {np.median(rec):.0f} ms; '
              f'{np.median(rec / np.maximum(sizes, 1)):.2f} ms per sample of the burst')
    print(f'limit violations: {mon.violations} {mon.violation_kinds}; NaN/Inf published: '
          f'{mon.nonfinite}; inverse_kinematics faults: {faults}')
    for n in pids:
        print(f'RSS {n}: {rss0[n]:.1f} MB -> {rss1[n]:.1f} MB ({rss1[n] - rss0[n]:+.1f} MB)')
    growth = max(rss1[n] - rss0[n] for n in pids)
    summary = {
        'duration_s': f'{elapsed:.0f}', 'rate_hz': f'{rate_hz:g}', 'control_nice': reniced,
        'realtime_priority': realtime,
        'load_avg_1min': f'{load0:.1f}->{os.getloadavg()[0]:.1f}',
        'imu_in': mon.counts['imu_in'], 'poses_out': mon.counts['poses_out'],
        'joint_states_out': mon.counts['joint_states_out'],
        'sensations_out': mon.counts['sensations_out'],
        'max_latency_ms': f'{np.max(lat):.2f}', 'p99_latency_ms': f'{np.percentile(lat, 99):.2f}',
        'bursts': len(recovery),
        'burst_max_latency_ms': f'{max((c[1] for c in recovery), default=math.nan):.1f}',
        'burst_recovery_max_ms': f'{max((c[2] for c in recovery), default=math.nan):.0f}',
        'machine_max_stall_ms': f'{max((ms for _, ms in stalls), default=0.0):.1f}',
        'violations': mon.violations, 'nonfinite': mon.nonfinite,
        'faults': sum(int(v) for v in faults.values()), 'alive': f'{alive}/4',
        **{f'rss_mb_{n}': f'{rss0[n]:.1f}->{rss1[n]:.1f}' for n in pids},
        'max_rss_growth_mb': f'{growth:.1f}',
    }
    print(' '.join(f'{k}={v}' for k, v in summary.items()))
    return 0 if mon.violations == 0 and mon.nonfinite == 0 and alive == 4 else 1


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration-s', type=float, default=600.0)
    ap.add_argument('--rate-hz', type=float, default=1000.0)
    ap.add_argument('--warmup-s', type=float, default=3.0,
                    help='time before the start RSS is taken, s')
    ap.add_argument('--event-period-s', type=float, default=2.0,
                    help='mean time between fuzz events, s')
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--control-nice', type=int, default=-10,
                    help='cpu_nice of washout_filter and inverse_kinematics, and the niceness of '
                         'the fuzzer and this monitor (0: ordinary priority; below 0 needs '
                         'root, else it is refused and reported as 0)')
    ap.add_argument('--realtime-priority', type=int, default=0,
                    help='realtime_priority (SCHED_FIFO) of washout_filter and '
                         'inverse_kinematics, and of the fuzzer and this monitor (0: the '
                         'ordinary scheduler; needs CAP_SYS_NICE or an rtprio limit, else it is '
                         'refused and reported as 0)')
    ap.add_argument('--fuzzer', action='store_true', help=argparse.SUPPRESS)
    ap.add_argument('--probe', action='store_true', help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.probe:
        _control_priority(a.control_nice, a.realtime_priority)
        return probe()
    if a.fuzzer:
        _control_priority(a.control_nice, a.realtime_priority)
        return fuzzer(int(a.rate_hz), a.event_period_s, a.seed)
    return run_soak(a.duration_s, a.rate_hz, a.warmup_s, a.event_period_s, a.seed,
                    a.control_nice, a.realtime_priority)


if __name__ == '__main__':
    raise SystemExit(main())
