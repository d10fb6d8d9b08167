"""washout_replay: equal to the live graph fed the bag's messages, outputs, and its errors.

The live graph (washout_filter, inverse_kinematics, sensation_evaluator as subprocesses on a
private ROS_DOMAIN_ID) receives the bag's own Imu messages from this test; its joint states and
the driver's perceived motion must equal the replay's ``timeseries.csv``. The metrics are
checked against numbers computed here from the CSV columns, and every error case must end with
a non-zero exit and one line on stderr.
"""

import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

from mcap.writer import Writer
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest
import rclpy
from rclpy.context import Context
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from washout_ros import conversions as cv
from washout_ros.bag import read_messages
from washout_ros.core import config as cfg
from washout_ros.core.platform import LEG_NAMES
from washout_ros.make_bags import write_imu_bag, write_scenario_bag
from washout_ros.nodes.common import make_executor
from washout_ros.nodes.processes import (
    DOWNSTREAM,
    DownstreamWatch,
    GraphProcesses,
    unique_domain_id,
)
from washout_ros.replay import main, timeseries_columns

DURATION_S = 4.0
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                  reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope='module')
def bag():
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, 'fig6')
        write_scenario_bag(path, 'fig6', 100.0, DURATION_S)
        yield path


def _read_csv(path):
    with open(path, newline='') as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    stamps = np.array([int(r[0]) for r in rows[1:]], dtype=np.int64)
    values = np.array([[float(v) for v in r[1:]] for r in rows[1:]])
    return header, stamps, values


def _replay(bag, out, *extra):
    assert main([bag, '--out', str(out), *extra]) == 0
    header, stamps, values = _read_csv(out / 'timeseries.csv')
    cols = {name: i - 1 for i, name in enumerate(header)}
    return header, stamps, values, cols


def _spin_until(executor, condition, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return condition()


def test_replay_equals_the_live_graph(bag, tmp_path):
    header, stamps, values, cols = _replay(bag, tmp_path)
    domain = unique_domain_id(61)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('replay_test', context=ctx)
    executor = make_executor(ctx)
    executor.add_node(node)
    messages = [msg for _, msg, _ in read_messages(bag, ['vehicle/imu'])]
    n = len(messages)
    try:
        # The source starts once every link of the chain is matched at both ends, as the
        # nodes themselves report it (DownstreamWatch): a sample sent before the far end has
        # matched is lost to a best-effort reader. Should the first sample still not come
        # through, the graph starts afresh (a lost sample cannot be sent again: the filter
        # has moved on).
        watch = DownstreamWatch(node)
        for attempt in range(3):
            joints, sim, veh, first = _run_downstream(node, executor, watch, domain, tmp_path,
                                                      messages, attempt)
            if first:
                break
        assert first, 'the first sample never came through the graph, three times'
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)

    assert n == len(stamps) == int(round(DURATION_S * 100)) + 1
    joints = joints[:n]
    assert_array_equal([cv.stamp_to_ns(m.header.stamp) for m in joints], stamps)
    lengths = np.array([m.position for m in joints])
    legs = [cols[f'{leg}_m'] for leg in LEG_NAMES]
    assert_allclose(values[:, legs], lengths, rtol=0, atol=1e-9)
    assert np.ptp(lengths) > 0.01
    # the evaluator works from forward kinematics of the lengths and differentiates the pose
    # twice (see test_graph_processes.py), hence a looser bound on the simulator side. The
    # vehicle side is the same samples through the same model: a joint state that comes before
    # the vehicle sample of its stamp waits for it (sensation_evaluator, *Pairing*).
    for got, where, atol in ((veh, 'vehicle', 1e-9), (sim, 'simulator', 1e-5)):
        f = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                       m.linear_acceleration.z] for m in got[:n]])
        w = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                      for m in got[:n]])
        names = ('fx_m_s2', 'fy_m_s2', 'fz_m_s2', 'wx_rad_s', 'wy_rad_s', 'wz_rad_s')
        csv_part = values[:, [cols[f'driver_{where}_{c}'] for c in names]]
        assert_allclose(csv_part, np.hstack([f, w]), rtol=0, atol=atol)


def _run_downstream(node, executor, watch, domain, tmp_path, messages, attempt):
    """One run of the downstream graph over ``messages`` in lockstep; returns the joint states,
    simulator and vehicle sensations, and whether the first sample came through."""
    joints, sim, veh = [], [], []
    log_dir = tmp_path / f'run{attempt}'
    log_dir.mkdir(exist_ok=True)
    # the inverse kinematics fades to neutral when its input stops (after the last sample):
    # not within this test's few seconds; the evaluator runs every sample at once
    graph = GraphProcesses(domain, cfg.default_config_path(),
                           {'inverse_kinematics': {'input_timeout_s': 30.0},
                            'sensation_evaluator': {'block_duration_s': 0.002}},
                           executables=DOWNSTREAM, log_dir=str(log_dir))
    pub = node.create_publisher(Imu, 'vehicle/imu', DEEP)
    subs = [node.create_subscription(JointState, 'platform/joint_states', joints.append, DEEP),
            node.create_subscription(Imu, 'sensation/driver/simulator', sim.append, DEEP),
            node.create_subscription(Imu, 'sensation/driver/vehicle', veh.append, DEEP)]
    watch.heard.clear()          # what an earlier run's nodes said
    try:
        graph.start()
        ready = _spin_until(executor, lambda: watch.ready(1, source_readers=True) and all(
            s.get_publisher_count() > 0 for s in subs) and pub.get_subscription_count() >= 2,
            20.0)
        assert ready, f'graph incomplete: {watch.missing(1, True)}; alive: {graph.alive()}'
        for i, msg in enumerate(messages):
            before = min(len(joints), len(sim), len(veh))
            pub.publish(msg)
            # lockstep: the next sample once this one has come through the whole chain (the
            # evaluator runs blocks of 2 ms here), so that no queue overflows on a loaded
            # machine (a best-effort reader drops what does not fit, and the evaluator would
            # pair a joint state with an older vehicle sample). Waiting for growth, a lost
            # sample costs one wait, not one per sample after it.
            through = _spin_until(
                executor, lambda: min(len(joints), len(sim), len(veh)) > before,
                10.0 if i == 0 else 2.0)
            if i == 0 and not through:
                return joints, sim, veh, False
        n = len(messages)
        done = _spin_until(executor, lambda: min(len(joints), len(sim), len(veh)) >= n, 10.0)
        assert done, (len(joints), len(sim), len(veh), n, graph.alive())
        return joints, sim, veh, True
    finally:
        graph.stop()
        for sub in subs:
            node.destroy_subscription(sub)
        node.destroy_publisher(pub)



def test_outputs_metrics_and_plots(bag, tmp_path):
    header, stamps, values, cols = _replay(bag, tmp_path, '--plots')
    assert header == timeseries_columns(['driver'])
    assert len(header) == 2 + 6 + 6 + 2 * 6
    # no temporary files left behind
    assert sorted(os.listdir(tmp_path)) == ['fig5_perception.png', 'fig7_pose.png',
                                            'fig8_actuators.png', 'metrics.json',
                                            'timeseries.csv']
    for name in ('fig5_perception.png', 'fig7_pose.png', 'fig8_actuators.png'):
        with open(tmp_path / name, 'rb') as fh:
            assert fh.read(8) == b'\x89PNG\r\n\x1a\n'
    doc = json.loads((tmp_path / 'metrics.json').read_text())
    params = cfg.load_parameters(cfg.default_config_path())
    assert doc['washout_position_m'] == pytest.approx(params['washout_position'])
    assert doc['samples'] == len(stamps)
    assert_allclose(values[:, cols['time_s']], (stamps - stamps[0]) * 1e-9, atol=1e-12)
    # actuator usage from the CSV lengths and the geometry's neutral lengths
    neutral = cfg.platform_geometry(params).neutral_lengths_m
    legs = values[:, [cols[f'{leg}_m'] for leg in LEG_NAMES]]
    assert_allclose(legs[0], neutral, atol=1e-12)   # the bag starts at rest
    usage = np.abs(legs - neutral).sum(axis=1)
    assert doc['actuator_usage']['mean_m'] == pytest.approx(usage.mean(), rel=1e-9)
    assert doc['actuator_usage']['max_m'] == pytest.approx(usage.max(), rel=1e-9)
    # MSE and correlation of the perceived surge specific force, from the CSV columns (the
    # fidelity integrates over the sample intervals; on an even grid that is within a sample of
    # the plain mean)
    vx = values[:, cols['driver_vehicle_fx_m_s2']]
    sx = values[:, cols['driver_simulator_fx_m_s2']]
    fid = doc['fidelity']['driver']
    assert fid['mse'][0] == pytest.approx(np.mean((vx - sx) ** 2), rel=0.02)
    assert fid['correlation'][0] == pytest.approx(np.corrcoef(vx, sx)[0, 1], abs=0.02)
    assert 0 <= doc['limit_cuts']['limited_fraction'] <= 1
    # beside the platform standing still: the vehicle's own perceived deviation from 1 g
    still_x = np.mean(vx[1:] ** 2)
    assert fid['still']['mse'][0] == pytest.approx(still_x, rel=0.02)
    assert fid['ratio_to_still_specific_force'] == pytest.approx(
        fid['mse_specific_force'] / fid['still']['mse_specific_force'], rel=1e-12)


def test_summary_warns_when_worse_than_standing_still(tmp_path, capsys):
    # the rotation channel alone at 2.5 times the vehicle's rocking: every cue (2.5 - 1)^2 of
    # the vehicle's own perceived deviation in error, over twice what standing still gets
    path = tmp_path / 'hull_rocking'
    write_scenario_bag(str(path), 'hull_rocking', 100.0, 10.0)
    params = tmp_path / 'overdone.yaml'
    params.write_text('/**:\n  ros__parameters:\n    translation:\n      scale: [0.0, 0.0, 0.0]\n'
                      '    tilt:\n      scale: [0.0, 0.0]\n    rotation:\n'
                      '      scale: [2.5, 2.5, 2.5]\n      cutoff_rad_s: [0.2, 0.2, 0.2]\n')
    assert main([str(path), '--out', str(tmp_path / 'out'), '--params-file',
                 cfg.default_config_path(), '--params-file', str(params)]) == 0
    out, err = capsys.readouterr()
    doc = json.loads((tmp_path / 'out' / 'metrics.json').read_text())
    assert doc['fidelity']['driver']['ratio_to_still_specific_force'] > 2.0
    assert 'standing still (ratio' in out
    assert 'WORSE THAN STANDING STILL: driver' in err
    assert any('WORSE THAN STANDING STILL' in w for w in doc['warnings'])
    # and a sane cueing of the same bag says nothing of the kind
    assert main([str(path), '--out', str(tmp_path / 'sane')]) == 0
    assert 'WORSE THAN STANDING STILL' not in capsys.readouterr().err


def test_washout_position_option_and_layered_params_files(bag, tmp_path):
    result = tmp_path / 'position.yaml'
    result.write_text('/**:\n  ros__parameters:\n    washout_position: [0.5, 0.0, 0.2]\n')
    _, _, by_file, cols = _replay(bag, tmp_path / 'a', '--params-file',
                                  cfg.default_config_path(), '--params-file', str(result))
    _, _, by_option, _ = _replay(bag, tmp_path / 'b', '--washout-position', '0.5', '0', '0.2')
    _, _, common, _ = _replay(bag, tmp_path / 'c')
    assert_array_equal(by_file, by_option)
    legs = [cols[f'{leg}_m'] for leg in LEG_NAMES]
    # with pitch motion in the bag, moving the washout point changes the platform's motion
    assert np.max(np.abs(by_file[:, legs] - common[:, legs])) > 1e-3
    doc = json.loads((tmp_path / 'a' / 'metrics.json').read_text())
    assert doc['washout_position_m'] == [0.5, 0.0, 0.2]


def test_stamp_gaps_are_reported_where_live_and_replay_part(tmp_path, capsys):
    # 2 s at 100 Hz, then nothing for 0.6 s (a publisher that went away), then 1 s more
    stamps = np.concatenate([np.arange(201), 260 + np.arange(100)]).astype(np.int64) * 10_000_000
    f = np.zeros((stamps.size, 3))
    f[:, 2] = 9.80665
    f[:, 0] = 0.5
    path = str(tmp_path / 'gap')
    write_imu_bag(path, stamps + 1_700_000_000_000_000_000, f, np.zeros((stamps.size, 3)))
    assert main([path, '--out', str(tmp_path / 'out')]) == 0
    err = capsys.readouterr().err
    assert 'warning: 1 stamp gap(s) longer than 0.25 s' in err and 'first at 2.000 s' in err
    gaps = json.loads((tmp_path / 'out' / 'metrics.json').read_text())['stamp_gaps']
    assert gaps == {'threshold_s': 0.25, 'count': 1, 'largest_s': pytest.approx(0.6),
                    'first_starts_s': [pytest.approx(2.0)]}
    # the threshold is the washout_filter's parameter of the parameter files
    loose = tmp_path / 'loose.yaml'
    loose.write_text('washout_filter:\n  ros__parameters:\n    max_gap_s: 1.0\n')
    assert main([path, '--out', str(tmp_path / 'out2'), '--params-file',
                 cfg.default_config_path(), '--params-file', str(loose)]) == 0
    assert 'warning' not in capsys.readouterr().err
    doc = json.loads((tmp_path / 'out2' / 'metrics.json').read_text())
    assert doc['stamp_gaps']['count'] == 0 and doc['stamp_gaps']['threshold_s'] == 1.0


def _unknown_type_bag(path):
    os.makedirs(path)
    with open(os.path.join(path, 'x.mcap'), 'wb') as fh:
        writer = Writer(fh)
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema('nobody_msgs/msg/Thing', 'ros2msg', b'float64 x\n')
        channel = writer.register_channel('/vehicle/imu', 'cdr', schema)
        writer.add_message(channel, 1, b'\x00\x01\x00\x00' + bytes(8), 1)
        writer.finish()


def _damaged(bag, tmp_path, how):
    path = tmp_path / how
    shutil.copytree(bag, path)
    mcap = path / 'fig6_0.mcap'
    data = bytearray(mcap.read_bytes())
    if how == 'truncated':
        data = data[:len(data) // 2]
    else:   # overwrite the middle of the first chunk
        data[2000:2400] = b'\xff' * 400
    mcap.write_bytes(bytes(data))
    return str(path)


@pytest.mark.parametrize('case', ['missing', 'no_topic', 'truncated', 'corrupt', 'unknown_type',
                                  'bad_yaml'])
def test_errors_are_one_line_and_non_zero(bag, tmp_path, capsys, case):
    argv = [bag, '--out', str(tmp_path / 'out')]
    if case == 'missing':
        argv[0] = str(tmp_path / 'no_such_bag')
    elif case == 'no_topic':
        argv += ['--topic', 'vehicle/gps']
    elif case in ('truncated', 'corrupt'):
        argv[0] = _damaged(bag, tmp_path, case)
    elif case == 'unknown_type':
        argv[0] = str(tmp_path / 'unknown')
        _unknown_type_bag(argv[0])
    elif case == 'bad_yaml':
        bad = tmp_path / 'bad.yaml'
        bad.write_text('/**:\n  ros__parameters:\n    washout_position: [0.1, 0.2\n')
        argv += ['--params-file', str(bad)]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 1
    assert err.count('\n') == 1 and err.startswith('washout_replay: error: ')
    assert 'Traceback' not in err
    expected = {'missing': 'no_such_bag', 'no_topic': 'vehicle/gps', 'truncated': 'fig6',
                'corrupt': 'fig6', 'unknown_type': 'nobody_msgs/msg/Thing',
                'bad_yaml': 'YAML'}[case]
    assert expected in err
    assert not (tmp_path / 'out' / 'timeseries.csv').exists()


def test_console_script_error_without_traceback(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'washout_ros.replay', str(tmp_path / 'none'),
                           '--out', str(tmp_path / 'o')], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 1
    assert proc.stderr.count('\n') == 1 and 'Traceback' not in proc.stderr


BAGS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'bags')


#: Floats of a bag written on another CPU may differ in the last bits (numpy's and numba's
#: vectorised kernels are chosen per CPU: 1-4 ULP on an AVX-512 machine): relative tolerance, and
#: an absolute one scaled to each signal's peak for samples that cross zero.
FLOAT_RTOL = 1e-9
FLOAT_ATOL_OF_PEAK = 1e-12


def _read_bag_with_rosbags(path, typestore):
    """Everything in a bag, decoded by the independent ``rosbags`` reader."""
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        topics = sorted((c.topic, c.msgtype, c.msgcount) for c in reader.connections)
        rows = [(c.topic, log_ns, typestore.deserialize_cdr(raw, c.msgtype))
                for c, log_ns, raw in reader.messages()]
    return topics, rows


def _imu_arrays(rows):
    msgs = [m for _, _, m in rows]
    return {
        'log_ns': np.array([log_ns for _, log_ns, _ in rows], dtype=np.int64),
        'stamp_ns': np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                              for m in msgs], dtype=np.int64),
        'frame_id': [m.header.frame_id for m in msgs],
        'orientation': np.array([[m.orientation.x, m.orientation.y, m.orientation.z,
                                  m.orientation.w] for m in msgs]),
        'covariance': np.array([np.concatenate([m.orientation_covariance,
                                                m.angular_velocity_covariance,
                                                m.linear_acceleration_covariance])
                                for m in msgs]),
        'specific_force': np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                                     m.linear_acceleration.z] for m in msgs]),
        'angular_velocity': np.array([[m.angular_velocity.x, m.angular_velocity.y,
                                       m.angular_velocity.z] for m in msgs]),
    }


def _assert_close_floats(got, want, where):
    atol = FLOAT_ATOL_OF_PEAK * max(float(np.max(np.abs(want))), 1.0)
    assert_allclose(got, want, rtol=FLOAT_RTOL, atol=atol,
                    err_msg=f'{where} is stale: run washout_make_bags --out bags')


def test_bundled_bags_are_what_make_bags_writes(tmp_path):
    # Decoded values, not bytes: integers (stamps, log times, counts) and strings exactly, the
    # constant fields exactly (copies of literals), the computed floats to FLOAT_RTOL.
    from rosbags.typesys import get_typestore, Stores
    import yaml

    from washout_ros.core.scenarios import make_scenario, scenario_names
    from washout_ros.make_bags import main as make_bags_main

    assert make_bags_main(['--out', str(tmp_path)]) == 0
    names = sorted(os.listdir(tmp_path))
    assert names == scenario_names()
    bundled = sorted(n for n in os.listdir(BAGS) if os.path.isdir(os.path.join(BAGS, n)))
    assert bundled == names, 'bags/ lacks a scenario or has an extra one: run make_bags'
    typestore = get_typestore(Stores.ROS2_JAZZY)
    for name in names:
        assert sorted(os.listdir(os.path.join(BAGS, name))) == \
            sorted(os.listdir(tmp_path / name)) == sorted(['metadata.yaml', f'{name}_0.mcap'])
        # metadata.yaml holds integers and strings only: equal as parsed YAML
        with open(os.path.join(BAGS, name, 'metadata.yaml')) as a, \
                open(tmp_path / name / 'metadata.yaml') as b:
            assert yaml.safe_load(a) == yaml.safe_load(b), f'bags/{name}/metadata.yaml is stale'
        topics, rows = _read_bag_with_rosbags(os.path.join(BAGS, name), typestore)
        fresh_topics, fresh_rows = _read_bag_with_rosbags(tmp_path / name, typestore)
        assert topics == fresh_topics == [('/vehicle/imu', 'sensor_msgs/msg/Imu', len(rows))]
        ours, fresh = _imu_arrays(rows), _imu_arrays(fresh_rows)
        for key in ('log_ns', 'stamp_ns', 'frame_id', 'orientation', 'covariance'):
            assert np.array_equal(ours[key], fresh[key]), f'bags/{name}: {key} differs'
        for key in ('specific_force', 'angular_velocity'):
            _assert_close_floats(ours[key], fresh[key], f'bags/{name} {key}')
        # the independent reader sees the scenario's samples at exactly 100 Hz
        scenario = make_scenario(name, 100.0)
        assert len(rows) == scenario.t.size
        assert np.all(np.diff(ours['stamp_ns']) == 10**7)
        assert np.array_equal(ours['log_ns'], ours['stamp_ns'])
        assert set(ours['frame_id']) == {'base_link'}
        _assert_close_floats(ours['specific_force'], scenario.specific_force, f'bags/{name}')
        _assert_close_floats(ours['angular_velocity'], scenario.angular_velocity,
                             f'bags/{name}')
