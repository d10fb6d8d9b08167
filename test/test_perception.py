"""Perception: a platform that reproduces the vehicle's motion exactly is perceived exactly.

The vehicle side and the simulator side go through the same derivative lag (issue: symmetric
perception). The references are the vehicle's motion in closed form; the simulator side sees
only the platform pose history, so the two sides share no code but the vestibular model.
"""

import numpy as np
import pytest

from washout_ros.core.perception import Occupant, Perception
from washout_ros.core.washout import STANDARD_GRAVITY

G = STANDARD_GRAVITY


def perceive(t, f, w, poses, heads=((0.0, 0.0, 0.85),), rate_hz=None):
    occupants = [Occupant(f'o{i}', 'crew', h) for i, h in enumerate(heads)]
    out = Perception(occupants, (0.0, 0.0, 0.0), G, 20.0).run(t, f, w, poses)
    return [out.perceived[o.name] for o in occupants]


def sine(rate_hz, freq_hz, duration_s=6.0):
    t = np.arange(int(duration_s * rate_hz) + 1) / rate_hz
    return t, 2.0 * np.pi * freq_hz


@pytest.mark.parametrize('rate_hz', [100.0, 1000.0])
def test_exact_surge_is_perceived_exactly(rate_hz):
    t, om = sine(rate_hz, 1.0)
    amp = 0.05
    poses = np.zeros((t.size, 6))
    sn, cs = np.sin(om * t), np.cos(om * t)
    poses[:, 0] = amp * sn ** 3        # starts at rest at neutral, with no acceleration
    f = np.zeros((t.size, 3))
    f[:, 0] = amp * om * om * (6.0 * sn * cs * cs - 3.0 * sn ** 3)
    f[:, 2] = G
    w = np.zeros((t.size, 3))
    (pvf, pvw, psf, psw), = perceive(t, f, w, poses)
    peak = np.abs(pvf[:, 0]).max()
    # one-sided, the 2 x 8 ms lag alone would be 2 * om * tau ~ 10 % of the peak at 1 Hz
    assert np.abs(pvf[:, 0] - psf[:, 0]).max() < 1e-2 * peak
    assert np.abs(pvf[:, 2] - psf[:, 2]).max() < 1e-6 * G


@pytest.mark.parametrize('rate_hz', [100.0, 1000.0])
def test_exact_pitch_with_lever_arms_is_perceived_exactly(rate_hz):
    # the vehicle pitches about its CG, which the platform centre stands for; heads off-centre
    # get the lever-arm terms of eq. 5 on the vehicle side and the head's path on the other
    t, om = sine(rate_hz, 0.8)
    amp = np.radians(4.0)
    theta = amp * (1.0 - np.cos(om * t))
    rate = amp * om * np.sin(om * t)
    poses = np.zeros((t.size, 6))
    poses[:, 4] = theta
    f = np.column_stack([-G * np.sin(theta), np.zeros(t.size), G * np.cos(theta)])
    w = np.column_stack([np.zeros(t.size), rate, np.zeros(t.size)])
    heads = ((0.0, 0.0, 0.85), (0.9, 0.3, 1.2))
    for pvf, pvw, psf, psw in perceive(t, f, w, poses, heads):
        span = np.abs(pvf[:, :2] - pvf[0, :2]).max()
        assert np.abs(pvf - psf).max() < 5e-3 * span
        assert np.abs(pvw - psw).max() < 3e-3 * np.abs(pvw).max()


def test_a_noisy_first_sample_does_not_bias_the_measures():
    # Road noise (zero mean) on heave and a platform standing still. Both occupants, and the
    # baseline, start from the state of the vehicle's first sample, so the error is the
    # vestibular model's response to the input difference alone: the MSE and the standing-
    # still MSE equal the response of a model at rest (zero state) to f - g. Primed at a noise
    # sample on one side only, the otoliths' slow adaptation (about 5 s) made a perceived
    # offset the platform cannot render (half of motorway_rough's heave MSE).
    from washout_ros.core.vestibular import VestibularModel
    t = np.arange(2001) / 100.0
    noise = np.random.default_rng(4).normal(0.0, 0.4, t.size)
    noise[0] = 0.8                          # a first sample well off the mean
    f = np.zeros((t.size, 3))
    f[:, 2] = G + noise
    w = np.zeros((t.size, 3))
    occupant = Occupant('o', 'crew', (0.0, 0.0, 0.0))
    perception = Perception([occupant], (0.0, 0.0, 0.0), G, 20.0)
    out = perception.run(t, f, w, np.zeros((t.size, 6)))
    fid = perception.fidelity['o'].result()
    vf = out.head['o'][0]
    rest = VestibularModel()
    rest.reset(specific_force0=[0.0, 0.0, 0.0])
    dt_ns = np.full(t.size, 10_000_000, dtype=np.int64)
    error, _ = rest.run(dt_ns, vf - (0.0, 0.0, G), w)
    expected = np.mean(error[1:, 2] ** 2)   # the first sample closes no interval
    assert fid.mse[2] == pytest.approx(expected, rel=1e-9)
    assert fid.still_mse[2] == pytest.approx(expected, rel=1e-9)
    # without the shared start the offset alone would be about as large as the noise's own
    assert abs(np.mean(error[:, 2])) < 0.02


def test_the_standing_still_baseline_starts_where_the_vehicle_occupant_does():
    # a bag that starts in a sustained curve: the occupant of a platform standing still
    # starts adapted to it (one initial state) and feels the loss of the lateral force as the
    # otolith's response to a step, which the measure's baseline is
    from washout_ros.core.vestibular import VestibularModel
    t = np.arange(1001) / 100.0
    f = np.tile([0.0, 3.0, G], (t.size, 1))
    w = np.zeros((t.size, 3))
    occupant = Occupant('o', 'crew', (0.0, 0.0, 0.0))
    perception = Perception([occupant], (0.0, 0.0, 0.0), G, 20.0)
    out = perception.run(t, f, w, np.zeros((t.size, 6)))
    still_f, still_w = out.still['o']
    model = VestibularModel()
    model.reset(specific_force0=[0.0, 3.0, G])
    dt_ns = np.full(t.size, 10_000_000, dtype=np.int64)
    expected, _ = model.run(dt_ns, np.tile([0.0, 0.0, G], (t.size, 1)), w)
    np.testing.assert_allclose(still_f, expected, rtol=0, atol=1e-12)
    assert still_f[0, 1] == pytest.approx(3.0)      # settled on the curve at the start
    # the loss is felt, past zero at first (the otolith's lead, 13.2 s, over its 5.33 s lag)
    assert still_f[-1, 1] < 0.0
    np.testing.assert_array_equal(still_w, 0.0)
    fid = perception.fidelity['o'].result()
    dt = np.full(t.size, 0.01)
    dt[0] = 0.0
    vf = out.perceived['o'][0]
    assert fid.still_mse[1] == pytest.approx(dt @ (vf[:, 1] - still_f[:, 1]) ** 2 / 10.0,
                                             rel=1e-9)
