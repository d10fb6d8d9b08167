"""Fidelity measures against closed-form cases: still-platform baseline, delay, false cues."""

import dataclasses

import numpy as np
from numpy.testing import assert_allclose
import pytest

from washout_ros.core.chain import load_config, simulate
from washout_ros.core.fidelity import (
    FidelityAccumulator,
    PERCEPTION_THRESHOLDS,
    still_perception,
    warnings_for,
)
from washout_ros.core.scenarios import make_scenario

G = 9.80665
STILL = still_perception(G)


def accumulate(t, a, b, blocks=None, **kwargs):
    acc = FidelityAccumulator(still=STILL, **kwargs)
    dt = np.diff(t, prepend=t[0])
    edges = [0, t.size] if blocks is None else blocks
    for lo, hi in zip(edges[:-1], edges[1:]):
        acc.update(dt[lo:hi], a[lo:hi], b[lo:hi])
    return acc.result()


def signals(n=2001, rate=100.0):
    t = np.arange(n) / rate
    a = np.tile(STILL, (n, 1))
    return t, a, a.copy()


@pytest.mark.parametrize('delay_s', [0.12, -0.3, 0.0])
def test_delay_is_the_lag_of_a_shifted_copy(delay_s):
    t, a, b = signals()
    om = 2 * np.pi * 0.4
    a[:, 1] = np.sin(om * t)
    b[:, 1] = 0.5 * np.sin(om * (t - delay_s))
    a[:, 5] = 0.1 * np.cos(om * t)
    b[:, 5] = 0.1 * np.cos(om * (t - delay_s))
    fid = accumulate(t, a, b)
    assert fid.delay_s[1] == pytest.approx(delay_s, abs=0.011)
    assert fid.delay_specific_force_s == pytest.approx(delay_s, abs=0.011)
    assert fid.delay_angular_velocity_s == pytest.approx(delay_s, abs=0.011)


def test_streaming_in_blocks_equals_one_batch():
    rng = np.random.default_rng(1)
    t, a, b = signals(1500)
    a[:, :] += rng.normal(0, 0.5, a.shape)
    b[:, :] = 0.6 * np.roll(a, 7, axis=0) + rng.normal(0, 0.1, a.shape)
    whole = accumulate(t, a, b)
    edges = np.unique(np.r_[0, 1, 2, np.sort(rng.integers(3, 1499, 40)), 1500])
    parts = accumulate(t, a, b, blocks=list(edges))
    for key, value in whole.as_dict().items():
        other = parts.as_dict()[key]
        if isinstance(value, dict):
            for k in value:
                assert_allclose(other[k], value[k], rtol=1e-9, atol=1e-12, err_msg=key + k)
        else:
            assert_allclose(other, value, rtol=1e-9, atol=1e-12, err_msg=key)
    assert whole.delay_s[0] == pytest.approx(0.07, abs=1e-9)


def test_still_mse_is_the_vehicle_deviation_and_the_ratio_divides():
    t, a, b = signals()
    a[:, 0] = 2.0 * np.sin(t)
    b[:, 0] = 1.0 * np.sin(t)
    fid = accumulate(t, a, b)
    w = np.diff(t)
    still = np.sum(w * (2.0 * np.sin(t[1:])) ** 2) / w.sum()
    assert fid.still_mse_specific_force == pytest.approx(still, rel=1e-12)
    assert fid.mse_specific_force == pytest.approx(still / 4.0, rel=1e-12)
    assert fid.ratio_specific_force == pytest.approx(0.25, rel=1e-12)
    assert fid.as_dict()['still']['correlation_specific_force'] == 0.0


@pytest.mark.parametrize('vehicle, simulator, false', [
    (1.0, -0.5, True),      # wrong sign, above threshold
    (1.0, -0.1, False),     # wrong sign, below threshold: not felt
    (1.0, 1.5, True),       # exceeds the vehicle's by more than the threshold
    (1.0, 1.1, False),      # exceeds by less
    (0.0, 0.3, True),       # a cue where there is none
    (-0.8, -0.6, False),    # right sign, weaker
])
def test_false_cue_share_on_one_axis(vehicle, simulator, false):
    t, a, b = signals(1001)
    half = t > 5.0
    a[half, 0] += vehicle
    b[half, 0] += simulator
    fid = accumulate(t, a, b)
    expected = 0.5 if false else 0.0
    assert fid.false_cue_share[0] == pytest.approx(expected, abs=0.011)
    assert fid.false_cue_share_specific_force == pytest.approx(expected, abs=0.011)
    assert fid.false_cue_share[1:].max() == 0.0
    assert PERCEPTION_THRESHOLDS[0] == 0.17


def test_a_platform_that_does_not_move_scores_exactly_standing_still():
    config = load_config()
    off = config.washout.replace(translation_scale=[0.0] * 3, tilt_scale=[0.0] * 2,
                                 rotation_scale=[0.0] * 3)
    config = dataclasses.replace(config, washout=off)
    s = make_scenario('lane_change', 100.0)
    res = simulate(config, s.t, s.specific_force, s.angular_velocity)
    assert np.abs(res.pose).max() == 0.0
    fid = res.fidelity['driver']
    assert fid.ratio_specific_force == pytest.approx(1.0, rel=1e-9)
    assert fid.ratio_angular_velocity == pytest.approx(1.0, rel=1e-9)
    assert fid.false_cue_share_specific_force == 0.0


def test_reports_warn_when_worse_than_standing_still_or_limited():
    t, a, b = signals()
    a[:, 1] = np.sin(t)
    b[:, 1] = -np.sin(t)
    fid = accumulate(t, a, b)
    assert fid.ratio_specific_force == pytest.approx(4.0, rel=1e-9)
    text = ' '.join(warnings_for({'driver': fid}, 0.08))
    assert 'WORSE THAN STANDING STILL: driver' in text
    assert '8.0 %' in text
    assert warnings_for({'driver': accumulate(t, a, a)}, 0.01) == []
