"""The four executables as separate processes on a private ROS_DOMAIN_ID, fed a scenario.

The joint states they produce are compared sample for sample with the offline core on the same
input (``WashoutFilter.run`` then ``PoseLimiter.run``, the objects the offline tools use), the
driver's perceived motion in the simulator with the offline chain (``chain.simulate``), and the
parameter service of the running ``washout_filter`` takes a valid set and refuses an invalid one
with its reason. The processes are always stopped (a fixture with SIGTERM, then SIGKILL), and
each must exit cleanly on SIGTERM.
"""

import tempfile
import time

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from washout_ros import conversions as cv
from washout_ros.core import config as cfg
from washout_ros.core.chain import config_from_parameters, simulate
from washout_ros.core.platform import LEG_NAMES, PoseLimiter
from washout_ros.core.washout import WashoutFilter
from washout_ros.nodes.common import answered, make_executor
from washout_ros.nodes.processes import (
    DOWNSTREAM,
    DownstreamWatch,
    EXECUTABLES,
    GraphProcesses,
    unique_domain_id,
)

RATE_HZ = 100.0
DURATION_S = 4.0
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                  reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def graph():
    domain = unique_domain_id(23)
    params = {'*': {'rate_hz': RATE_HZ},
              'vehicle_model': {'scenario': 'fig6', 'scenario_duration_s': DURATION_S,
                                # washout filter, sensation evaluator and this test
                                'start_after_subscribers': 3, 'start_delay_s': 0.5},
              # no fault fade once the scenario ends: the test counts exactly n joint states
              'inverse_kinematics': {'input_timeout_s': 30.0}}
    with tempfile.TemporaryDirectory() as logs:
        downstream = GraphProcesses(domain, cfg.default_config_path(), params,
                                    executables=DOWNSTREAM, log_dir=logs)
        source = GraphProcesses(domain, cfg.default_config_path(), params,
                                executables=['vehicle_model'], log_dir=logs)
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = rclpy.create_node('graph_test', context=ctx)
        # the nodes' own executor: the test's subscriber must keep up with three streams (a
        # reliable writer keeps 100 samples for a slow reader, then drops them for it)
        executor = make_executor(ctx)
        executor.add_node(node)
        try:
            downstream.start()
            yield downstream, source, node, executor, logs
        finally:
            source.stop()
            downstream.stop()
            executor.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)


def _spin_until(executor, condition, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return condition()


def _logs(logs):
    out = []
    for name in EXECUTABLES:
        with open(f'{logs}/{name}.log') as fh:
            out.append(f'--- {name}\n{fh.read()[-2000:]}')
    return '\n'.join(out)


def test_four_processes_equal_the_offline_core(graph):
    downstream, source, node, executor, logs = graph
    imu, joints, sim = [], [], []
    subs = [node.create_subscription(Imu, 'vehicle/imu', imu.append, DEEP),
            node.create_subscription(JointState, 'platform/joint_states', joints.append, DEEP),
            node.create_subscription(Imu, 'sensation/driver/simulator', sim.append, DEEP)]
    watch = DownstreamWatch(node)
    ready = _spin_until(executor, lambda: watch.ready(1) and all(
        s.get_publisher_count() > 0 for s in subs[1:]), 20.0)
    assert ready, (f'downstream graph incomplete: {watch.missing(1)}; '
                   f'alive: {downstream.alive()}\n{_logs(logs)}')
    source.start()
    n = int(round(DURATION_S * RATE_HZ)) + 1
    done = _spin_until(executor, lambda: len(joints) >= n and len(sim) >= n,
                       DURATION_S + 60.0)   # a hang guard, generous for a loaded machine
    assert done, (f'{len(imu)} imu, {len(joints)} joint states, {len(sim)} sensations of {n}; '
                  f'alive: {downstream.alive() + source.alive()}\n{_logs(logs)}')
    assert len(imu) == n and len(joints) == n

    stamps = np.array([cv.stamp_to_ns(m.header.stamp) for m in imu], dtype=np.int64)
    f = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                  for m in imu])
    w = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                  for m in imu])
    assert_array_equal([cv.stamp_to_ns(m.header.stamp) for m in joints], stamps)
    assert all(list(m.name) == list(LEG_NAMES) for m in joints)

    # offline, from the same file and the same samples
    params = cfg.load_parameters(cfg.default_config_path())
    filt = WashoutFilter(cfg.washout_parameters(params), cfg.washout_position(params),
                         cfg.platform_centre(params))
    pose = filt.run(stamps, f, w).pose
    dt_s = np.diff(stamps, prepend=stamps[0] - int(round(1e9 / RATE_HZ))) * 1e-9
    ref = PoseLimiter(cfg.platform_geometry(params)).run(pose, dt_s)
    lengths = np.array([m.position for m in joints])
    rates = np.array([m.velocity for m in joints])
    assert_allclose(lengths, ref.lengths_m, rtol=0, atol=1e-9)
    assert_allclose(rates, ref.rates_m_s, rtol=0, atol=1e-9)
    assert np.ptp(lengths) > 0.01        # the platform did move

    # the occupant's perception equals the offline chain's; the evaluator's pose comes from
    # forward kinematics of the lengths (to 1e-10 m), the chain's is the limited pose itself,
    # and the simulator side differentiates the pose twice (a gain of about 1e4 at 20 Hz)
    result = simulate(config_from_parameters(params), stamps, f, w)
    got = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                    for m in sim[:n]])
    assert_allclose(got, result.perceived['driver'][2], rtol=0, atol=1e-5)

    # the running washout filter's parameter service
    client = AsyncParameterClient(node, 'washout_filter')
    assert client.wait_for_services(timeout_sec=30.0)
    for value, ok in (([0.1, 0.2], False), ([0.4, 0.0, -0.3], True)):
        future = answered(lambda: client.set_parameters([Parameter('washout_position',
                                                                   value=value)]),
                          lambda t: executor.spin_once(timeout_sec=t), 30.0)
        assert future is not None
        result = future.result().results[0]
        assert result.successful is ok, result.reason
        if not ok:
            assert 'washout_position' in result.reason
    future = answered(lambda: client.get_parameters(['washout_position']),
                      lambda t: executor.spin_once(timeout_sec=t), 30.0)
    assert future is not None
    assert list(future.result().values[0].double_array_value) == [0.4, 0.0, -0.3]

    # SIGTERM stops every process cleanly
    codes = {**source.stop(), **downstream.stop()}
    assert all(code == 0 for code in codes.values()), (codes, _logs(logs))
