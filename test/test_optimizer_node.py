"""The optimizer executable: result files, and the push into a live washout_filter subprocess.

The washout_filter runs as a subprocess on a private ROS_DOMAIN_ID; the optimizer runs as
another (``ros2 run`` style ``--ros-args -p`` options). This test reads the filter's parameter
through its own parameter client before and after: it must have changed to the value in the
written YAML. Without a running target the optimizer says so, exits 3 and still writes.
"""

from contextlib import contextmanager
import json
import os
import signal
import subprocess
import sys
import tempfile

import numpy as np
from numpy.testing import assert_allclose
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter_client import AsyncParameterClient
import yaml

from washout_ros.core import config as cfg
from washout_ros.core.chain import load_config
from washout_ros.core.fitness import FitnessSettings
from washout_ros.make_bags import write_scenario_bag
from washout_ros.nodes.common import answered, make_executor
from washout_ros.nodes.processes import GraphProcesses, unique_domain_id
from washout_ros.replay import main as replay_main


@pytest.fixture(scope='module')
def bags():
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for name in ('fig6', 'lane_change'):
            paths.append(os.path.join(tmp, name))
            write_scenario_bag(paths[-1], name, 50.0, 12.0)
        yield paths


def _optimizer(domain, *ros_params, plain=(), timeout=90):
    cmd = [sys.executable, '-m', 'washout_ros.nodes.optimizer', *plain, '--ros-args']
    for p in ros_params:
        cmd += ['-p', p]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def _get(executor, client, names):
    # resent if the answer is lost to the reply path's late match (common.answered)
    future = answered(lambda: client.get_parameters(names),
                      lambda t: executor.spin_once(timeout_sec=t), 30.0)
    assert future is not None, f'washout_filter did not answer a get of {names}'
    return [list(v.double_array_value) for v in future.result().values]


def _read_position(executor, client):
    return _get(executor, client, ['washout_position'])[0]


@contextmanager
def _running_filter(domain, tmp_path):
    """A washout_filter subprocess on ``domain`` and this test's executor and parameter client
    for it; everything stopped afterwards."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('optimizer_test', context=ctx)
    executor = make_executor(ctx)
    executor.add_node(node)
    graph = GraphProcesses(domain, cfg.default_config_path(), executables=['washout_filter'],
                           log_dir=str(tmp_path))
    try:
        graph.start()
        client = AsyncParameterClient(node, 'washout_filter')
        assert client.wait_for_services(timeout_sec=20.0), graph.alive()
        yield executor, client
    finally:
        graph.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_optimizer_sets_the_running_filter(bags, tmp_path):
    domain = unique_domain_id(83)
    out, hist = tmp_path / 'best.yaml', tmp_path / 'history.json'
    with _running_filter(domain, tmp_path) as (executor, client):
        before = _read_position(executor, client)
        proc = _optimizer(domain, f'bag:=[{bags[0]}, {bags[1]}]', 'aggregate:=max',
                          'max_iter:=3', 'swarm_size:=6', f'output:={out}',
                          f'history:={hist}', 'target_node:=washout_filter')
        assert proc.returncode == 0, proc.stdout + proc.stderr
        after = _read_position(executor, client)
    written = yaml.safe_load(out.read_text())['/**']['ros__parameters']['washout_position']
    assert after == written
    assert after != before == cfg.load_parameters(cfg.default_config_path())['washout_position']
    assert 'iteration 3/3' in proc.stdout     # progress is shown
    doc = json.loads(hist.read_text())
    best = doc['history_best']
    assert len(best) == 4 and all(b >= a for a, b in zip(best[1:], best))
    assert doc['bags'] == bags and doc['aggregate'] == 'max'
    # inside the search box, which is the cabin (washout.yaml sets none)
    lower, upper = FitnessSettings().box(load_config())
    assert_allclose([doc['search_lower'][f'washout_position[{i}]'] for i in range(3)], lower,
                    atol=1e-12)
    assert np.all(np.array(written) >= lower) and np.all(np.array(written) <= upper)
    # settled: a sensitivity per coordinate, held ones at the common position, the optimum as
    # found beside the one written
    assert sorted(doc['sensitivity']) == ['x', 'y', 'z']
    common = doc['common_washout_position_m']
    for i, axis in enumerate('xyz'):
        held = axis in doc['held_at_reference']
        assert held == (doc['sensitivity'][axis] < 1e-3)
        if held:
            assert written[i] == common[i]
        else:
            assert written[i] == doc['optimum_as_found'][f'washout_position[{i}]']
    assert 'sensitivity' in out.read_text()           # the YAML says it too
    # the best point is no worse than the common position
    assert doc['fitness'] <= doc['fitness_at_common_position']


def test_cotuning_pushes_every_tuned_parameter_at_once(bags, tmp_path):
    # the washout position and the tilt gains, tuned together on the lane change; the push is
    # one atomic set, read back whole
    domain = unique_domain_id(86)
    out, hist = tmp_path / 'best.yaml', tmp_path / 'history.json'
    with _running_filter(domain, tmp_path) as (executor, client):
        proc = _optimizer(domain, f'bag:={bags[1]}', 'tune:=[washout_position, tilt.scale]',
                          'max_iter:=2', 'swarm_size:=6', f'output:={out}',
                          f'history:={hist}', 'target_node:=washout_filter')
        assert proc.returncode == 0, proc.stdout + proc.stderr
        got = _get(executor, client, ['washout_position', 'tilt.scale'])
    written = yaml.safe_load(out.read_text())['/**']['ros__parameters']
    assert got == [written['washout_position'], written['tilt']['scale']]
    doc = json.loads(hist.read_text())
    assert doc['tuned'] == ['washout_position[0]', 'washout_position[1]', 'washout_position[2]',
                            'tilt.scale[0]', 'tilt.scale[1]']
    assert doc['tuned_parameters']['tilt.scale'] == written['tilt']['scale']
    assert set(doc['constraints']['at_optimum'][bags[1]]) == {
        'tilt_rate_rad_s', 'limited_share', 'false_cue_share'}
    assert 'tilt.scale[1]' in doc['sensitivity']
    assert 'tilt.scale' in proc.stdout and 'read back' in proc.stdout


def test_a_search_that_finds_nothing_better_keeps_the_configuration(bags, tmp_path):
    # fig6 has no yaw: the yaw scale cannot change the fitness, so the search cannot beat the
    # configured value; it is written back unchanged, with a warning
    out = tmp_path / 'best.yaml'
    # (one axis: the plain option, or -p "tune:=['rotation.scale[2]']" quoted for YAML)
    proc = _optimizer(unique_domain_id(88), f'bag:={bags[0]}', "tune:=['rotation.scale[2]']",
                      'max_iter:=1', 'swarm_size:=4', 'push:=false', f'output:={out}',
                      f'history:={tmp_path / "h.json"}')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'WARNING the search found nothing better than the configured values' in proc.stdout
    written = yaml.safe_load(out.read_text())['/**']['ros__parameters']['rotation']['scale']
    assert written == cfg.load_parameters(cfg.default_config_path())['rotation.scale']


def test_replay_with_the_written_yaml(bags, tmp_path):
    out = tmp_path / 'best.yaml'
    proc = _optimizer(unique_domain_id(84), 'push:=false', f'output:={out}',
                      f'history:={tmp_path / "h.json"}',
                      plain=['--bag', bags[0], '--max-iter', '2', '--swarm-size', '5'])
    assert proc.returncode == 0, proc.stderr
    r = yaml.safe_load(out.read_text())['/**']['ros__parameters']['washout_position']
    assert replay_main([bags[0], '--params-file', cfg.default_config_path(), '--params-file',
                        str(out), '--out', str(tmp_path / 'replay')]) == 0
    metrics = json.loads((tmp_path / 'replay' / 'metrics.json').read_text())
    assert metrics['washout_position_m'] == r


def test_no_target_node_still_writes(bags, tmp_path):
    out = tmp_path / 'best.yaml'
    proc = _optimizer(unique_domain_id(85), f'bag:={bags[0]}', 'max_iter:=1', 'swarm_size:=4',
                      f'output:={out}', f'history:={tmp_path / "h.json"}',
                      'target_node:=no_such_filter', 'service_timeout_s:=0.5')
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert 'no node' in proc.stderr and 'no_such_filter' in proc.stderr
    assert len(yaml.safe_load(out.read_text())['/**']['ros__parameters']['washout_position']) \
        == 3


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_interrupt_writes_the_best_so_far(bags, tmp_path, sig):
    out, hist = tmp_path / 'best.yaml', tmp_path / 'h.json'
    cmd = [sys.executable, '-m', 'washout_ros.nodes.optimizer', '--bag', bags[0],
           '--max-iter', '100000', '--max-evals', '100000000', '--push', 'false', '--output',
           str(out), '--history', str(hist)]
    env = dict(os.environ, ROS_DOMAIN_ID=str(unique_domain_id(87 + int(sig))))
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    try:
        for line in proc.stdout:
            if 'iteration 2/' in line:
                break
        proc.send_signal(sig)
        code = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert code == 130
    doc = json.loads(hist.read_text())
    assert 'interrupt' in doc['message'].lower() and doc['nit'] >= 2
    assert yaml.safe_load(out.read_text())['/**']['ros__parameters']['washout_position'] == \
        doc['washout_position_m']


def test_missing_bag_is_one_line(tmp_path):
    proc = _optimizer(unique_domain_id(86), f'bag:={tmp_path / "none"}',
                      f'output:={tmp_path / "x.yaml"}')
    assert proc.returncode == 1
    assert proc.stderr.count('\n') == 1 and 'Traceback' not in proc.stderr
    assert 'none' in proc.stderr
    assert not (tmp_path / 'x.yaml').exists()


def test_a_sqlite3_bag_replays_and_tunes_like_its_mcap(bags, tmp_path):
    # Humble's and Iron's default storage: the same messages, written by rosbags into a
    # sqlite3 bag (the copy bench/replay_speed.py makes), give the same replay and the same
    # optimum as the MCAP bag
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'bench'))
    from replay_speed import copy_to_sqlite3

    sqlite = tmp_path / 'lane_change_sqlite3'
    copy_to_sqlite3(bags[1], sqlite)
    assert list(sqlite.glob('*.db3')) and not list(sqlite.glob('*.mcap'))
    metrics = []
    for name, path in (('mcap', bags[1]), ('sqlite3', str(sqlite))):
        assert replay_main([path, '--out', str(tmp_path / name)]) == 0
        metrics.append(json.loads((tmp_path / name / 'metrics.json').read_text()))
    for m in metrics:
        m.pop('bag')                   # the path read: all else the same
    assert metrics[0] == metrics[1] and metrics[0]['samples'] > 500
    optima = []
    for name, path in (('mcap', bags[1]), ('sqlite3', str(sqlite))):
        proc = _optimizer(unique_domain_id(86), 'push:=false',
                          f'output:={tmp_path / (name + ".yaml")}',
                          f'history:={tmp_path / (name + ".json")}',
                          plain=['--bag', path, '--max-iter', '2', '--swarm-size', '5'])
        assert proc.returncode == 0, proc.stderr
        optima.append(yaml.safe_load((tmp_path / (name + '.yaml')).read_text()))
    assert optima[0] == optima[1]
