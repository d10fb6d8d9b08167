"""The washout_filter node's ramp to a new washout position: smooth at both ends.

A new position enters the filters through eq. 5 and, with the platform centre apart from the
washout point, through the rigid offset of the commanded point, so a kink in the ramp (a linear
ramp's step in slope) is a step in the commanded velocity and an unbounded acceleration. The
smoothstep has zero slope at both ends and its second derivative is bounded by
``6 |end - start| / T^2``; these tests hold PositionRamp to that.
"""

import numpy as np
from numpy.testing import assert_allclose

from washout_ros.core.washout import WashoutFilter
from washout_ros.nodes.washout_filter import PositionRamp, smoothstep

START = np.array([0.2, 0.0, -0.3])
END = np.array([1.4, -0.6, 0.5])
DURATION_NS = 1_000_000_000
DT_NS = 1_000_000           # 1 kHz: N = 1000 samples over the ramp


def _ramp_values(start=START, end=END, duration_ns=DURATION_NS, dt_ns=DT_NS, t0_ns=5 * 10 ** 9):
    ramp = PositionRamp(start, end, duration_ns)
    stamps = t0_ns + np.arange(-3, duration_ns // dt_ns + 4) * dt_ns
    values, done = [], []
    for k, stamp in enumerate(stamps):
        # the ramp starts at the first stamp it is asked about: hold start before that
        if k < 3:
            values.append(list(start))
            done.append(False)
            continue
        v, d = ramp.value(int(stamp))
        values.append(v)
        done.append(d)
    return np.array(values), np.array(done)


def test_ramp_reaches_the_ends_exactly():
    values, done = _ramp_values()
    assert_allclose(values[3], START, rtol=0, atol=0)
    assert_allclose(values[-1], END, rtol=0, atol=0)
    assert not done[:-4].any() and done[-4:].all()


def test_ramp_slope_is_zero_at_both_ends():
    # The first and last steps of the ramp are O(1/N^2) of the change (smoothstep:
    # 3/N^2), not 1/N (a linear ramp), N the samples over the ramp.
    values, _ = _ramp_values()
    n = DURATION_NS // DT_NS
    change = np.abs(END - START)
    first = np.abs(values[4] - values[3])
    last = np.abs(values[-4] - values[-5])
    assert np.all(first <= 3.01 * change / n ** 2)
    assert np.all(last <= 3.01 * change / n ** 2)


def test_ramp_acceleration_is_bounded_everywhere():
    # Second difference over the whole stream, including the samples before and after the
    # ramp: at most the smoothstep's 6 |change| / N^2 (a linear ramp has |change| / N at its
    # two corners, 170 times more at N = 1000).
    values, _ = _ramp_values()
    n = DURATION_NS // DT_NS
    second = np.abs(np.diff(values, 2, axis=0))
    assert np.all(second <= 6.01 * np.abs(END - START) / n ** 2 + 1e-15)


def test_smoothstep_is_the_cubic_with_zero_slope_at_its_ends():
    u = np.linspace(0.0, 1.0, 101)
    s, ds = np.array([smoothstep(v) for v in u]).T
    assert_allclose(s, 3 * u ** 2 - 2 * u ** 3, rtol=0, atol=1e-15)
    assert_allclose(ds, np.gradient(s, u, edge_order=2), atol=1e-3)
    assert ds[0] == 0.0 and ds[-1] == 0.0
    assert smoothstep(-0.5) == (0.0, 0.0) and smoothstep(1.5) == (1.0, 0.0)


def test_commanded_pose_has_no_kink_when_the_position_ramps():
    # The filter fed the ramp one sample at a time, as the node does: the commanded position's
    # second difference stays within a few times that of the same run at a fixed position (the
    # washout point moves smoothly), at the start and at the end of the ramp alike.
    t = np.arange(0, 6000) * DT_NS
    ts = t * 1e-9
    f = np.column_stack([0.8 * np.sin(0.5 * ts), 0.4 * np.sin(0.7 * ts), 9.80665 + 0 * ts])
    w = np.column_stack([0.05 * np.sin(0.9 * ts), 0.08 * np.sin(0.6 * ts), 0.1 * np.cos(0.4 * ts)])
    centre = START
    fixed = WashoutFilter(washout_position=START, platform_centre=centre)
    ramped = WashoutFilter(washout_position=START, platform_centre=centre)
    ramp = PositionRamp(START, END, DURATION_NS)
    start_k = 2000
    pose_fixed, pose_ramped = [], []
    for k in range(t.size):
        if k >= start_k:
            ramped.washout_position = ramp.value(int(t[k]))[0]
        pose_fixed.append(fixed.step(int(t[k]), f[k], w[k])[:3])
        pose_ramped.append(ramped.step(int(t[k]), f[k], w[k])[:3])
    n = DURATION_NS // DT_NS
    acc = np.abs(np.diff(np.array(pose_ramped), 2, axis=0))
    ref = np.abs(np.diff(np.array(pose_fixed), 2, axis=0))[start_k - 5:start_k + n + 5].max()
    bound = 5.0 * ref + 6.0 * np.abs(END - START).max() / n ** 2
    for where, k in (('start', start_k), ('end', start_k + n)):
        assert acc[k - 5:k + 5].max() < bound, where
