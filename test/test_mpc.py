"""Model predictive cueing (:mod:`washout_ros.core.mpc`), against analytic results.

- with the limits far away, a long horizon and the future known, the MPC renders a surge the
  platform can reproduce exactly: the platform follows the vehicle's own displacement;
- whatever it is fed (the fuzzed streams of the safety tests), its commanded pose stays inside
  the actuator limits by its own constraints, before any limiter, and finite;
- a solver failure falls back without a jump and is counted;
- the tilt rate stays within the classical filter's threshold of the vehicle's rotation;
- knowing the future (preview) is never worse than the constant prediction on the bundled
  realistic bags;
- the batch and streaming paths agree, and the chain (simulate) runs it.
"""

import math
import os

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from numpy.testing import assert_allclose
import osqp
import pytest

from washout_ros.bag import read_imu
from washout_ros.core.chain import load_config, make_cueing, simulate
from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.mpc import horizon_steps_s, MpcCueing, MpcParameters, tilt_rate_excess
from washout_ros.core.platform import leg_lengths, PlatformGeometry
from washout_ros.core.washout import STANDARD_GRAVITY, WashoutFilter, WashoutParameters

G = STANDARD_GRAVITY
BAGS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'bags')
GEOMETRY = PlatformGeometry.default()


def _rest(n):
    return np.tile([0.0, 0.0, G], (n, 1)), np.zeros((n, 3))


def test_an_exactly_renderable_surge_is_rendered():
    # vehicle displacement X (1 - cos wt) / 2: 5 cm at 0.4 Hz, inside the stroke; its
    # acceleration X w^2 / 2 cos wt is what the platform can reproduce by moving the same way
    rate, x_amp, freq = 100.0, 0.05, 0.4
    t = np.arange(0.0, 10.0, 1.0 / rate)
    wt = 2 * np.pi * freq * t
    f, w = _rest(t.size)
    f[:, 0] = x_amp * (2 * np.pi * freq) ** 2 / 2 * np.cos(wt)
    mpc = MpcParameters(weight_position=1e-3, weight_velocity=1e-3, weight_acceleration=1e-3,
                        weight_jerk=1e-4, horizon_s=3.0, split_hz=0.0)   # the MPC alone
    cue = MpcCueing(WashoutParameters(), mpc, GEOMETRY)
    out = cue.run(t, f, w, preview=True)
    # after the first second (the vestibular model's and the input's start-up), the
    # simulator's specific force, translation less the gravity of the pitch, is the vehicle's
    keep = t > 1.0
    rendered = out.acceleration[keep, 0] - G * np.sin(out.pose[keep, 4])
    amplitude = f[:, 0].max()
    assert np.sqrt(np.mean((rendered - f[keep, 0]) ** 2)) < 0.02 * amplitude
    # by moving, not tilting (a tilt would be felt as rotation), and well inside its stroke
    # (an offset or a slow drift of x changes no cue; the tiny home pull allows it)
    assert np.abs(out.pose[:, 4]).max() < 2e-3
    assert np.abs(out.pose[:, [1, 2, 3, 5]]).max() < 1e-3
    assert np.abs(out.pose[:, 0]).max() < 2 * x_amp
    assert cue.fallbacks == {}


def test_streaming_equals_batch_and_the_chain_runs_it():
    config = load_config()
    t = np.arange(0.0, 3.0, 0.01)
    f, w = _rest(t.size)
    f[:, 1] = 2.0 * np.sin(2 * np.pi * 0.3 * t)
    w[:, 2] = 0.2 * np.sin(2 * np.pi * 0.3 * t)
    stamps = np.rint(t * 1e9).astype(np.int64)
    batch = MpcCueing(config.washout, config.mpc, config.platform,
                      config.washout_position_m, config.platform_centre_m)
    rows = batch.run(stamps, f, w)
    stream = MpcCueing(config.washout, config.mpc, config.platform,
                       config.washout_position_m, config.platform_centre_m)
    got = np.array([stream.step(s, a, b) for s, a, b in zip(stamps, f, w)])
    assert_allclose(got[:, :6], rows.pose, rtol=0, atol=1e-12)
    res = simulate(config, t, f, w, method='mpc')
    assert_allclose(res.commanded_pose, rows.pose, rtol=0, atol=1e-12)


_signal = st.one_of(st.floats(-30.0, 30.0), st.sampled_from([1e4, -1e4, 300.0, math.nan]))
_gap_ns = st.one_of(st.sampled_from([10_000_000, 10_000_000, 0, 30 * 10**9]),
                    st.integers(1, 50_000_000))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(_gap_ns, st.lists(_signal, min_size=6, max_size=6)),
                min_size=1, max_size=60))
def test_the_commanded_pose_stays_inside_the_limits_whatever_it_is_fed(samples):
    # the MPC alone (split_hz 0): the classical filter's part above a split is not under the
    # MPC's constraints (the limiter after it is)
    cue = MpcCueing(WashoutParameters(), MpcParameters(split_hz=0.0), GEOMETRY,
                    (0.3, 0.0, -0.4), (0.0, 0.0, 0.0))
    stamp = 10**12
    last = None
    for gap_ns, v in samples:
        stamp += gap_ns
        f, w = [v[0], v[1], v[2] + G], v[3:]
        if not all(math.isfinite(x) for x in v) or (last is not None and stamp <= last):
            with pytest.raises(InputError):
                cue.step(stamp, f, w)
            continue
        row = cue.step(stamp, f, w)
        last = stamp
        assert np.all(np.isfinite(row))
        lengths = leg_lengths(GEOMETRY, row[:6])
        # its own constraints keep it inside, before any limiter (the linearisation error
        # stays inside the 5 mm margin)
        assert np.all(lengths >= GEOMETRY.min_length_m) and \
            np.all(lengths <= GEOMETRY.max_length_m), (lengths, row[:6])


def test_a_failed_solve_falls_back_without_a_jump_and_is_counted(monkeypatch):
    t = np.arange(0.0, 4.0, 0.01)
    f, w = _rest(t.size)
    f[:, 0] = 1.5 * np.sin(2 * np.pi * 0.5 * t)
    cue = MpcCueing(WashoutParameters(), MpcParameters(), GEOMETRY)   # no budget: no timing
    ref = MpcCueing(WashoutParameters(), MpcParameters(), GEOMETRY).run(t, f, w)
    solve = cue._qp.solver.solve
    calls = {'n': 0}

    class Failed:
        def __init__(self, result):
            self.x = result.x
            self.info = type('Info', (), {'status_val': osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
                                          'prim_res': 1.0})()

    def flaky(raise_error=None):
        calls['n'] += 1
        result = solve(raise_error=False)
        return Failed(result) if 50 <= calls['n'] < 60 else result

    monkeypatch.setattr(cue._qp.solver, 'solve', flaky)
    out = np.array([cue.step(int(round(s * 1e9)), a, b) for s, a, b in zip(t, f, w)])
    assert cue.fallbacks == {'solver_failed': 10}
    # the pose and its rate stay continuous: no sample moves further than the reference's
    # largest step (plus the rate change one held acceleration allows)
    step = np.abs(np.diff(out[:, :6], axis=0)).max(axis=0)
    assert np.all(step <= 1.5 * np.abs(np.diff(ref.pose, axis=0)).max(axis=0) + 1e-6)
    # the plan carries the platform while the solver fails (solves 50-59, 0.98-1.18 s):
    # close to the solved run until the next solve (after it the two runs re-plan from
    # states a few millimetres apart, and part as slowly as the home pull brings them back)
    during = t < 1.2
    assert np.abs(out[during, 0] - ref.pose[during, 0]).max() < 0.005
    assert np.abs(out[:, 0] - ref.pose[:, 0]).max() < 0.05


def test_tilt_rate_stays_within_the_threshold_of_the_vehicle_rotation():
    # a sustained surge asks for a large tilt; the platform turns at most 3 deg/s while the
    # vehicle does not rotate
    t = np.arange(0.0, 6.0, 0.01)
    f, w = _rest(t.size)
    f[t > 0.5, 0] = 3.0
    params = WashoutParameters()
    out = MpcCueing(params, MpcParameters(), GEOMETRY).run(t, f, w)
    excess = tilt_rate_excess(out.pose_rate, w)
    assert excess.max() <= params.tilt_max_rate_rad_s.max()
    assert out.pose[-1, 4] < -0.05            # it did tilt (nose up) to render the surge
    # its reported tilt rate is that rotation: the vehicle does not turn, so all of it
    assert_allclose(np.abs(out.tilt_rate[:, ::-1]), excess, atol=1e-12)
    assert np.abs(out.tilt_rate).max() > 0.5 * params.tilt_max_rate_rad_s.max()
    # the same check by hand on a rotating vehicle: inside [min(0, w), max(0, w)] +- threshold
    rate = np.array([[0, 0, 0, 0.1, 0.0, 0], [0, 0, 0, -0.02, 0.3, 0]], dtype=float)
    omega = np.array([[0.05, 0.0, 0.0], [0.05, 0.0, 0.0]])
    assert_allclose(tilt_rate_excess(rate, omega), [[0.0, 0.05], [0.3, 0.02]])


@pytest.mark.parametrize('name', ['lane_change', 'launch_brake', 'slalom_rough'])
def test_preview_is_never_worse_than_the_constant_prediction(name):
    config = load_config()
    series = read_imu(os.path.join(BAGS, name))
    keep = series.stamp_ns <= series.stamp_ns[0] + 15 * 10**9    # 15 s of each bag
    args = (series.stamp_ns[keep], series.specific_force[keep], series.angular_velocity[keep])
    constant = simulate(config, *args, method='mpc')
    preview = simulate(config, *args, method='mpc', preview=True)
    for occupant in constant.fidelity:
        assert preview.fidelity[occupant].mse_specific_force <= \
            constant.fidelity[occupant].mse_specific_force


def test_parameters_are_checked():
    assert_allclose(horizon_steps_s(MpcParameters()).sum(), MpcParameters().horizon_s)
    assert_allclose(horizon_steps_s(MpcParameters())[:5], 0.02)
    with pytest.raises(ConfigError, match='fine_steps'):
        MpcParameters(fine_steps=30)
    with pytest.raises(ConfigError, match='weight_position'):
        MpcParameters(weight_position=[1.0, -1.0, 0, 0, 0, 0])
    with pytest.raises(ConfigError, match='horizon_steps'):
        MpcParameters(horizon_steps=2.5)
    with pytest.raises(ConfigError, match='rate_margin'):
        MpcParameters(rate_margin=1.0)
    with pytest.raises(ConfigError, match='prediction_persistence_share'):
        MpcParameters(prediction_persistence_share=1.5)
    with pytest.raises(ConfigError, match='prediction_persistence_s'):
        MpcParameters(prediction_persistence_s=-1.0)


def test_the_optimal_bound_is_below_the_mpc_and_inside_the_limits():
    # a 12 s lane change: with the whole motion known, one QP over it; the package's own
    # perception after the exact limiter rates it, and it beats the MPC that sees 1.5 s ahead
    config = load_config()
    series = read_imu(os.path.join(BAGS, 'lane_change'))
    keep = series.stamp_ns <= series.stamp_ns[0] + 12 * 10**9
    args = (series.stamp_ns[keep], series.specific_force[keep], series.angular_velocity[keep])
    bound = simulate(config, *args, method='optimal')
    preview = simulate(config, *args, method='mpc', preview=True)
    assert bound.limited_share == 0.0            # the linearisation held: nothing to cut
    for occupant in bound.fidelity:
        assert bound.fidelity[occupant].mse_specific_force < \
            preview.fidelity[occupant].mse_specific_force
    # its own rotation (the platform's less the classical filter's part above the split, the
    # vehicle's rotation high-passed) keeps within the threshold of the vehicle's rotation
    # it renders (below the split)
    from washout_ros.core.mpc import _inputs, _split_block, split_system
    probe = WashoutFilter(config.washout, config.washout_position_m,
                          config.platform_centre_m).run(*args)
    ref, motion = _inputs(probe, args[2], config.washout.gravity_m_s2)
    split = _split_block(split_system(config.mpc.split_hz), args[0], ref, motion)
    own = bound.washout.pose_rate - split[:, 12:18]
    excess = tilt_rate_excess(own, split[:, 3:6])
    assert excess.max() <= 1.05 * config.washout.tilt_max_rate_rad_s.max()
    assert tilt_rate_excess(bound.washout.pose_rate, args[2]).max() > excess.max()
    # which is what it reports as its tilt rate (tuning.tilt_rate, the bench's tilt column),
    # and so does the MPC
    assert_allclose(np.abs(bound.washout.tilt_rate[:, ::-1]), excess, atol=1e-9)
    own = preview.washout.pose_rate - split[:, 12:18]
    assert_allclose(np.abs(preview.washout.tilt_rate[:, ::-1]),
                    tilt_rate_excess(own, split[:, 3:6]), atol=1e-9)
    with pytest.raises(ConfigError, match='offline'):
        make_cueing(config, method='optimal').step(0, (0.0, 0.0, G), (0.0, 0.0, 0.0))


def test_the_fitness_evaluates_the_mpc_through_the_chain():
    import dataclasses

    from washout_ros.core.fitness import reference_metrics, WashoutFitness
    config = dataclasses.replace(load_config(), method='mpc')
    t = np.arange(0.0, 12.0, 0.02)
    f, w = _rest(t.size)
    f[:, 0] = 1.5 * np.sin(2 * np.pi * 0.3 * t)
    w[:, 1] = 0.05 * np.sin(2 * np.pi * 0.3 * t)
    fit = WashoutFitness(config, (t, f, w))
    X = np.array([config.common_washout_position_m, config.common_washout_position_m + 0.3])
    got = fit(X)
    # at the common position every term is 1 (the barrier apart): the common values are the
    # MPC's too
    terms = fit.terms(X[:1])[1]
    assert_allclose([terms['usage'][0], terms['correlation'][0], terms['mse'][0]], 1.0,
                    rtol=1e-12)
    # and each value is the chain's: simulate with method mpc at that position
    for x, value in zip(X, got):
        assert_allclose(value, fit.reference(x), rtol=1e-12)
    mpc_run = simulate(config, t, f, w, X[1])
    assert reference_metrics(mpc_run, ['driver'], config.platform)['usage'] != \
        reference_metrics(simulate(config, t, f, w, X[1], method='classical'), ['driver'],
                          config.platform)['usage']


def test_the_bundled_mpc_block_is_the_code_default():
    # washout.yaml shows the MPC's parameters; they must be the tuned defaults the code has
    config = load_config()
    default = MpcParameters()
    for name in default.__dataclass_fields__:
        assert np.array_equal(getattr(config.mpc, name), getattr(default, name)), name


def test_the_split_hands_the_motion_above_it_to_the_classical_filter():
    from washout_ros.core.lti import ContinuousSystem
    from washout_ros.core.mpc import split_system
    # the two halves sum to one at every frequency (what the MPC leaves, the classical renders)
    system = split_system(1.0)
    for freq in (0.01, 0.3, 1.0, 3.0, 30.0):
        s0 = 2j * np.pi * freq
        h = system.C @ np.linalg.solve(s0 * np.eye(system.n_states) - system.A, system.B) + \
            system.D
        assert abs(h[0, 0] + h[6, 6] - 1.0) < 1e-12
    assert isinstance(system, ContinuousSystem)
    # per axis [x, y, z, roll, pitch, yaw]: each axis's reference (low-pass) and its pose and
    # rate (high-pass) share that axis's corner, and still sum to one
    per_axis = split_system([1.0, 1.0, 0.05, 1.0, 1.0, 0.2])
    s0 = 2j * np.pi * 1.0
    h = per_axis.C @ np.linalg.solve(s0 * np.eye(per_axis.n_states) - per_axis.A,
                                     per_axis.B) + per_axis.D
    for axis, corner in ((0, 1.0), (2, 0.05), (3, 1.0), (5, 0.2)):
        high = (1.0 / corner) ** 2 / ((1.0 / corner) ** 2 - 1.0 - 1.4142j / corner)
        for out in (6 + axis, 12 + axis):        # the pose and its rate
            assert abs(h[out, out] - high) < 1e-3, (axis, out)
        assert abs(h[axis, axis] + high - 1.0) < 1e-3
    assert np.count_nonzero(np.abs(h) > 1e-12) == 18          # no axis leaks into another
    with pytest.raises(ConfigError, match='every axis'):
        MpcParameters(split_hz=[1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
    # road noise alone (4 Hz heave): with the split the platform's 4 Hz heave is nearer the
    # classical filter's, which renders it without a control period's hold, than the MPC's
    # alone (the low-pass still lets 37 % of it through to the MPC)
    t = np.arange(0.0, 6.0, 0.01)
    f, w = _rest(t.size)
    f[:, 2] += 0.5 * np.sin(2 * np.pi * 4.0 * t)
    params = WashoutParameters()
    out = MpcCueing(params, MpcParameters(split_hz=1.0), GEOMETRY).run(t, f, w)
    alone = MpcCueing(params, MpcParameters(split_hz=0.0), GEOMETRY).run(t, f, w)
    classical = WashoutFilter(params).run(t, f, w)
    keep = t > 2.0
    basis = np.column_stack([np.sin(2 * np.pi * 4.0 * t[keep]), np.cos(2 * np.pi * 4.0 * t[keep]),
                             np.ones(keep.sum()), t[keep]])

    def at_4hz(z):
        c = np.linalg.lstsq(basis, z[keep], rcond=None)[0]
        return c[0] + 1j * c[1]

    want = at_4hz(classical.pose[:, 2])
    assert abs(at_4hz(out.pose[:, 2]) - want) < 0.5 * abs(at_4hz(alone.pose[:, 2]) - want)
    finite = MpcCueing(params, MpcParameters(), GEOMETRY).run(t, f * 50.0, w)
    assert np.all(np.isfinite(finite.pose))


def test_a_noisy_first_sample_is_not_rendered_as_a_sustained_cue():
    # the vehicle at rest but for its first sample (a rough road's first heave and roll rate
    # noise). The split's low-pass starts from rest, so the MPC, the preview and the bound do
    # not hold that sample as a motion below the split (0.06 Hz in heave) to render: their
    # heave stays within the classical filter's own start-up excursion (settled on the first
    # sample, it sees the sample's end as a step). Settled on the first sample instead, the
    # split made them heave 10-21 cm and roll 2-4 mrad.
    config = load_config()
    t = np.arange(0.0, 12.0, 0.01)
    f, w = _rest(t.size)
    f[0, 2] += 1.0
    w[0, 0] = 0.03
    classical = make_cueing(config, method='classical').run(t, f, w)
    heave = np.abs(classical.pose[:, 2]).max()
    assert 0.01 < heave < 0.05
    for method, preview in (('mpc', False), ('mpc', True), ('optimal', True)):
        out = make_cueing(config, method=method).run(t, f, w, preview=preview)
        assert np.abs(out.pose[:, 2]).max() < heave, (method, preview)
        assert np.abs(out.pose[:, 3]).max() < 1e-3, (method, preview)


def _references(mpc, f, w, t):
    """The constant prediction each solve of ``mpc`` is given, (solves, N, 6), and the stamps."""
    cue = MpcCueing(WashoutParameters(), mpc, GEOMETRY)
    refs, stamps = [], []
    solve = cue._solve

    def recording(x0, ref):
        refs.append(ref.copy())
        return solve(x0, ref)

    cue._solve = recording
    for k in range(t.size):
        cue.step(round(t[k] * 1e9), f[k], w[k])
        stamps += [t[k]] * (len(refs) - len(stamps))
    return np.array(refs), np.array(stamps)


def test_a_motion_that_has_lasted_is_predicted_to_last_and_one_that_reverses_is_not():
    # the live prediction holds the low-passed motion, decaying over prediction_decay_s; with
    # prediction_persistence_s the part that kept its sign over that window, its least
    # magnitude there (or prediction_persistence_share of it), is held undecayed (module doc,
    # *Prediction*)
    t = np.arange(0.0, 16.0, 0.01)
    mpc = MpcParameters(prediction_persistence_s=2.5, prediction_persistence_share=1.0,
                        prediction_age_gain=0.0)
    off = mpc.replace(prediction_persistence_s=0.0)
    h = horizon_steps_s(mpc)
    edges = np.concatenate([[0.0], np.cumsum(h)])
    tau = mpc.prediction_decay_s
    hold = (np.exp(-edges[:-1] / tau) - np.exp(-edges[1:] / tau)) * tau / h
    lag = 1.0 / (2 * np.pi * mpc.prediction_cutoff_hz) + 1.0 / (2 * np.pi * mpc.split_hz[1])

    # a curve: 1 m/s^2 of sway held 16 s. Predicted to last the horizon, not to fade to a
    # tenth of it by its end
    f, w = _rest(t.size)
    f[:, 1] = 1.0
    refs, stamps = _references(mpc, f, w, t)
    refs_off = _references(off, f, w, t)[0]
    assert_allclose(refs[-1][:, 1], 1.0, rtol=0.01)
    assert refs_off[-1][-1, 1] < 0.15
    # not before it has lasted that long (without the split, whose low-pass starts from rest,
    # the prediction's low-pass starts at the first sample)
    refs, stamps = _references(mpc.replace(split_hz=0.0), f, w, t)
    refs_off = _references(off.replace(split_hz=0.0), f, w, t)[0]
    early = stamps < 2.49
    assert early.sum() > 100
    assert_allclose(refs[early], refs_off[early], atol=1e-12)
    assert_allclose(refs[-1][:, 1], 1.0, rtol=0.01)

    # a slow ramp, 0.1 m/s^3: what lasted is its least magnitude over the window, the
    # low-passed ramp 2.5 s ago; the rest decays as without persistence
    f[:, 1] = 0.1 * t
    refs, stamps = _references(mpc, f, w, t)
    refs_off = _references(off, f, w, t)[0]
    now = stamps[-1]
    lasted = 0.1 * (now - 2.5 - lag)
    assert_allclose((refs[-1] - refs_off[-1])[:, 1], lasted * (1.0 - hold), rtol=0.02)
    # held in part: the share of it
    half = _references(mpc.replace(prediction_persistence_share=0.5), f, w, t)[0]
    assert_allclose((half[-1] - refs_off[-1])[:, 1], 0.5 * lasted * (1.0 - hold), rtol=0.02)

    # a slalom, 0.4 Hz: its sign changes within every 2.5 s, so nothing has lasted; the
    # prediction is the decaying one
    f[:, 1] = 2.0 * np.sin(2 * np.pi * 0.4 * t)
    assert_allclose(_references(mpc, f, w, t)[0], _references(off, f, w, t)[0], atol=1e-12)


def _hold(edges, tau):
    """The mean of exp(-t / tau) over each horizon step (the fading prediction)."""
    return (np.exp(-edges[:-1] / tau) - np.exp(-edges[1:] / tau)) * tau / np.diff(edges)


def test_the_fade_of_a_motion_that_keeps_its_sign_lengthens_with_its_age():
    # with prediction_age_gain the decay's time constant is prediction_decay_s + gain x (how
    # long the low-passed motion has kept its sign without easing - the onset), per axis
    # (module doc, *Prediction*). Against the analytic fade: a curve held 12 s, and a launch
    # that turns into a braking
    t = np.arange(0.0, 12.0, 0.01)
    gain, onset = np.array([0.5, 1.0, 0, 0, 0, 0]), np.array([0.0, 2.5, 0, 0, 0, 0])
    mpc = MpcParameters(prediction_persistence_s=0.0, split_hz=0.0, prediction_age_gain=gain,
                        prediction_age_onset_s=onset)
    fixed = mpc.replace(prediction_age_gain=0.0)
    edges = np.concatenate([[0.0], np.cumsum(horizon_steps_s(mpc))])
    tau0 = mpc.prediction_decay_s

    # the curve, 1 m/s^2 of sway from the first sample: the low-pass holds it exactly, so the
    # prediction is the fade alone; fixed until the onset, then ever longer
    f, w = _rest(t.size)
    f[:, 1] = 1.0
    refs, stamps = _references(mpc, f, w, t)
    for k in np.searchsorted(stamps, [1.0, 2.5, 4.0, 8.0, 11.9]):
        tau = tau0 + gain[1] * max(0.0, stamps[k] - onset[1])
        assert_allclose(refs[k][:, 1], _hold(edges, tau), rtol=1e-9, atol=1e-12)
    assert refs[-1][-1, 1] > 0.8 and _hold(edges, tau0)[-1] < 0.05

    # surge +2 m/s^2 for 3 s, then -4 (a launch, then a braking): the age restarts when the
    # present surge falls below its low-pass (the launch eases, at 3 s) and is held at 0 until
    # the low-passed surge has turned, then runs again while the braking holds
    f[:, 1] = 0.0
    f[:, 0] = np.where(t < 3.0, 2.0, -4.0)
    refs, stamps = _references(mpc, f, w, t)
    refs_fixed = _references(fixed, f, w, t)[0]
    a = math.exp(-2 * math.pi * mpc.prediction_cutoff_hz * 0.01)
    lp = np.zeros(t.size)
    lp[0] = f[0, 0]
    for k in range(1, t.size):
        lp[k] = a * lp[k - 1] + (1 - a) * f[k, 0]
    # the first solves (every control period) to see the surge ease, and its low-pass turn
    k_ease = np.searchsorted(stamps, 3.0 - 1e-9)
    k_turn = np.searchsorted(stamps, t[np.argmax(lp < 0.0)] - 1e-9)
    assert k_turn - k_ease >= 10
    assert_allclose(refs[k_ease:k_turn + 1], refs_fixed[k_ease:k_turn + 1], atol=1e-12)
    for k in (k_ease - 1, k_turn + 40, k_turn + 200):
        i = np.searchsorted(t, stamps[k] - 1e-9)
        age = stamps[k] - (stamps[k_turn] if k >= k_turn else 0.0)
        extra = _hold(edges, tau0 + gain[0] * age) - _hold(edges, tau0)
        assert np.abs(extra * lp[i]).max() > 0.1
        assert_allclose(refs[k][:, 0] - refs_fixed[k][:, 0], extra * lp[i], rtol=1e-9,
                        atol=1e-12)


def test_the_model_feels_the_head_move_through_its_lever_arm():
    # the model's specific force at the head (its error, less the vehicle's) against the
    # package's perception of the simulator head (the head's position p + R r differentiated
    # twice, the exact kinematics): small rotations about the washout point at the centre,
    # each with its own frequency, move a head off every axis through alpha x r
    from washout_ros.core.mpc import _Model, _N_PLATFORM
    from washout_ros.core.perception import Occupant, Perception
    head = np.array([0.3, -0.2, 0.85])
    t = np.arange(0.0, 6.0, 1e-3)
    amp, freq = np.array([4e-3, 5e-3, 6e-3]), np.array([0.7, 0.5, 0.9])
    wt = 2 * np.pi * freq[None, :] * t[:, None]
    w2 = (2 * np.pi * freq) ** 2
    pose = np.zeros((t.size, 6))
    pose[:, 3:6] = amp * np.sin(wt)
    rate = amp * 2 * np.pi * freq * np.cos(wt)
    alpha = -w2 * pose[:, 3:6]
    f, w = _rest(t.size)
    perception = Perception([Occupant('driver', 'driver', head)], np.zeros(3), G,
                            derivative_cutoff_hz=200.0)
    felt = perception.run(t, f, w, pose).head['driver'][2]
    model = _Model(G)
    model.set_lever(head)
    x = np.concatenate([pose, np.zeros((t.size, 3)), rate], axis=1)
    u = np.concatenate([np.zeros((t.size, 3)), alpha], axis=1)
    modelled = x @ model.ce[0:3, :_N_PLATFORM].T + u @ model.de[0:3].T + [0.0, 0.0, G]
    lever = np.cross(alpha, head)
    keep = t > 1.0                        # the derivative filters' start-up
    for i in range(3):
        err = np.sqrt(np.mean((modelled[keep, i] - felt[keep, i]) ** 2))
        assert err < 0.05 * np.sqrt(np.mean(lever[keep, i] ** 2)), i


def test_a_washout_position_set_later_gives_the_cue_of_one_built_there():
    # the lever arm from the washout point to the head is updated in place (a ramp at
    # runtime); without the terminal cost (built with the first lever arm) it is the cue of
    # an MPC built at the new position
    t = np.arange(0.0, 4.0, 0.01)
    f, w = _rest(t.size)
    f[:, 0] += 2.0 * np.sin(2 * np.pi * 0.4 * t)
    w[:, 1] = 0.1 * np.sin(2 * np.pi * 0.6 * t)
    mpc = MpcParameters(terminal_weight=0.0)
    r = (0.0, 0.0, 0.6)
    later = MpcCueing(WashoutParameters(), mpc, GEOMETRY)
    later.washout_position = r
    built = MpcCueing(WashoutParameters(), mpc, GEOMETRY, washout_position=r,
                      platform_centre=(0.0, 0.0, 0.0))
    pose = later.run(t, f, w).pose
    assert_allclose(pose, built.run(t, f, w).pose, atol=1e-9)
    assert_allclose(later._model.lever, [0.0, 0.0, 0.25])
    # and the lever arm matters: at the centre (0.85 m below the head) the cue differs
    assert np.abs(pose - MpcCueing(WashoutParameters(), mpc, GEOMETRY).run(t, f, w).pose
                  ).max() > 1e-3
