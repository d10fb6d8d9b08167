"""Washout-position fitness, eqs. 7-13 (issue: optimal washout position)."""

import dataclasses

from hand_fitness import by_hand
import numpy as np
from numpy.testing import assert_allclose
import pytest

from washout_ros.core.chain import load_config as load_shipped_config
from washout_ros.core.chain import simulate
from washout_ros.core.config import default_config_path
from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.fitness import (
    _block_ss,
    _block_stacks,
    combine,
    FitnessSettings,
    load_fitness_settings,
    reference_metrics,
    WashoutFitness,
)
from washout_ros.core.lti import ContinuousSystem, DiscretizationCache, ss_run
from washout_ros.core.optimize import minimize, settle
from washout_ros.core.platform import leg_lengths
from washout_ros.core.scenarios import make_scenario
from washout_ros.core.vestibular import VestibularModel
from washout_ros.core.washout import (
    GRAVITY_MODES,
    PIVOT_MODES,
    translation_system,
    WashoutParameters,
)


def load_config(path=None):
    """A shipped config with the classical washout tuning (``WashoutParameters()``): the
    fitness's mechanics (limits reached, modes that differ) are tested on the tuning they were
    built around; the tuned defaults use soft limits that keep the platform off its limits."""
    config = load_shipped_config(path)
    return dataclasses.replace(config, washout=WashoutParameters())


@pytest.fixture(scope='module')
def fig6():
    s = make_scenario('fig6', 100.0, 12.0)
    return s.t, s.specific_force, s.angular_velocity


@pytest.fixture(scope='module')
def single(fig6):
    return WashoutFitness(load_config(), [fig6])


@pytest.fixture(scope='module')
def spaag():
    return load_config(default_config_path('spaag.yaml'))


@pytest.fixture(scope='module')
def multi(spaag, fig6):
    return WashoutFitness(spaag, [fig6], mode='multi', task='drive')


def test_fitness_equals_hand_computation_from_simulate(single, fig6):
    config = single.config
    x = config.platform_centre_m + np.array([0.3, 0.1, -0.2])
    assert_allclose(single(x[None])[0], by_hand(config, fig6, x, 'driver'), rtol=1e-10)
    assert_allclose(single.reference(x), by_hand(config, fig6, x, 'driver'), rtol=1e-12)


def test_common_position_scores_sum_of_weights_plus_barrier(single):
    f, terms = single.terms(single.common_position_m[None])
    assert_allclose([terms['usage'][0], terms['correlation'][0], terms['mse'][0]], 1.0,
                    rtol=1e-10)
    assert_allclose(f[0], 3.0 + terms['barrier'][0], rtol=1e-12)
    assert 0.0 < terms['barrier'][0] < 0.1


def test_angular_term_runs_the_canals_and_matches_simulate(spaag, fig6):
    # With angular_weight 0 the kernel leaves the body rates and canals out (mse_w is NaN);
    # with a weight it computes them, and both agree with the simulate() path.
    x = spaag.platform_centre_m + np.array([0.4, -0.2, 0.3])
    plain = WashoutFitness(spaag, [fig6], mode='multi', task='fire')
    assert np.isnan(plain.raw_metrics(x[None])['gunner']['mse_w'][0])
    angular = WashoutFitness(spaag, [fig6], mode='multi', task='fire', angular_weight=2.0)
    raw = angular.raw_metrics(x[None])
    res = simulate(spaag, *fig6, x)
    for name in ('driver', 'commander', 'gunner'):
        assert_allclose(raw[name]['mse_w'][0], res.fidelity[name].mse_angular_velocity,
                        rtol=1e-10)
        assert abs(raw[name]['false_f'][0]
                   - res.fidelity[name].false_cue_share_specific_force) <= 1.0 / res.t.size
        assert_allclose(raw[name]['mse_f'][0], res.fidelity[name].mse_specific_force,
                        rtol=1e-10)
    assert_allclose(angular(x[None])[0], angular.reference(x), rtol=1e-10)
    assert not np.isclose(angular(x[None])[0], plain(x[None])[0], rtol=1e-6)


def test_swarm_equals_particle_by_particle(multi):
    rng = np.random.default_rng(3)
    X = rng.uniform(multi.lower, multi.upper, (7, 3))
    together = multi(X)
    alone = np.array([multi(x[None])[0] for x in X])
    assert_allclose(together, alone, rtol=0, atol=0)
    for x, v in zip(X[:2], together[:2]):
        assert_allclose(v, multi.reference(x), rtol=1e-10)


def _translation_displacement():
    # the washout's translational channel with its displacement outputs only: the system the
    # fitness kernel runs per particle under gravity_mode 'reid_nahon'
    t = translation_system(load_config().washout)
    return ContinuousSystem(t.A, t.B, t.C[:3], t.D[:3], t.method), DiscretizationCache(t)


@pytest.mark.parametrize('which', ['vestibular', 'translation'])
def test_block_foh_equals_full_ss_run(which):
    if which == 'vestibular':
        vest = VestibularModel()
        system, cache, n_blocks = vest.system, vest._filter.cache, 6   # otolith, canal per axis
    else:
        (system, cache), n_blocks = _translation_displacement(), 3     # one block per axis
    rng = np.random.default_rng(0)
    m = system.n_inputs
    u = rng.normal(size=(300, m))
    dt = np.full(300, 10_000_000, dtype=np.int64)
    dt[150:] = 1_000_000
    x0 = rng.normal(size=system.n_states)
    phi, p, q, index = cache.stacks(dt)
    full = ss_run(phi, p, q, system.C, system.D, index, u, x0.copy(), np.zeros(m), False)
    blocks = _block_stacks(system, cache, dt)
    assert blocks[0].shape[0] == n_blocks
    for copies in (1, 3):        # one particle, and a swarm sharing the coefficients
        y = _block_ss(blocks, u, x0.copy(), copies)
        for c in range(copies):
            assert_allclose(y[:, :, c], full, rtol=0, atol=0)


def test_barrier_finite_inside_grows_to_limit_huge_outside(single):
    s = single.settings
    common = single.trajectories[0].common
    margins = [1.0, 0.5, 0.1, 0.01, 1e-6, 0.0, -0.05, -0.5]
    raw = {'usage': np.full(len(margins), common['usage']),
           'margins': np.array([[m] + [1.0] * 11 for m in margins]),
           'driver': {k: np.full(len(margins), v) for k, v in common['driver'].items()}}
    _, terms = combine(raw, common, s, 'single', ('driver',), 'driver', 0.45)
    b = terms['barrier']
    assert b[0] == 0.0
    assert np.all(np.isfinite(b[:5])) and np.all(np.diff(b[:5]) > 0)
    assert_allclose(b[1], s.penalty_actuator * (1 / 0.5 - 1))
    assert b[4] > 1e3
    assert np.all(b[5:] >= s.penalty_infeasible)
    assert b[7] > b[6]                  # graded outside


def test_far_washout_position_drives_commands_outside_and_scores_huge(single):
    # 6 m below the CG: the lever arm of the pitch motion asks for more surge than the stroke
    x = single.common_position_m + np.array([0.0, 0.0, -6.0])
    f, terms = single.terms(x[None])
    assert terms['barrier'][0] >= single.settings.penalty_infeasible
    assert f[0] > 1e6


def test_multi_constraints_use_q_and_common_mse(multi):
    s = multi.settings
    common = multi.trajectories[0].common
    names = multi.names

    def value(scale_by_name):
        raw = {'usage': np.array([common['usage']]), 'margins': np.ones((1, 12))}
        for nm in names:
            raw[nm] = {k: np.array([v]) for k, v in common[nm].items()}
            raw[nm]['mse_f'] = raw[nm]['mse_f'] * scale_by_name.get(nm, 1.0)
        return combine(raw, common, s, 'multi', names, multi.master, 0.45)[1]

    assert_allclose(value({})['sensation_barrier'], 0.0, atol=1e-12)
    other = names[1]
    inside = value({other: (1 - 1e-3) / s.q_other})['sensation_barrier'][0]
    outside = value({other: (1 + 1e-3) / s.q_other})['sensation_barrier'][0]
    assert_allclose(inside, s.penalty_sensation * (1 / 1e-3 - 1 / (1 - s.q_other)), rtol=1e-6)
    assert outside >= s.penalty_infeasible
    # the master's bound is f_common / 0.85, tighter than the others' / 0.75
    master = multi.master
    assert value({master: 1.0 / s.q_master + 1e-3})['sensation_barrier'][0] >= 1e6
    assert value({other: 1.0 / s.q_master + 1e-3})['sensation_barrier'][0] < 1e6
    # the MSE term is the master's only, against its common-position MSE
    assert_allclose(value({master: 1.1})['mse'][0], 1.1, rtol=1e-12)
    assert_allclose(value({other: 1.1})['mse'][0], 1.0, rtol=1e-12)


@pytest.mark.parametrize('task, master', [('drive', 'driver'), ('command', 'commander'),
                                          ('fire', 'gunner')])
def test_master_follows_the_task(spaag, fig6, task, master):
    f = WashoutFitness(spaag, [fig6], mode='multi', task=task)
    assert f.master == master and f.names[0] == master
    assert set(f.names) == {'driver', 'commander', 'gunner'}


def test_sum_and_worst_over_trajectories(fig6):
    config = load_config()
    other = make_scenario('fig5', 100.0, 12.0)
    trajs = [fig6, (other.t, other.specific_force, other.angular_velocity)]
    x = np.array([[0.5, 0.0, -0.5], [0.0, 0.0, 0.0]])
    each = [WashoutFitness(config, [tr])(x) for tr in trajs]
    assert_allclose(WashoutFitness(config, trajs)(x), each[0] + each[1], rtol=1e-12)
    assert_allclose(WashoutFitness(config, trajs, aggregate='worst')(x),
                    np.maximum(*each), rtol=1e-12)


def test_config_group_is_read(spaag):
    s = load_fitness_settings(default_config_path('spaag.yaml'))
    assert s.mode == 'multi' and s.q_master == 0.85 and s.q_other == 0.75
    assert s.search_lower_m is None and s.search_upper_m is None    # the cabin


def test_default_search_box_is_the_cabin(spaag):
    # the crew's heads in the vehicle frame (centre + head) and the centre, grown by the
    # platform radius of the configured geometry (from_radii: 0.7 m), written out by hand
    heads = np.array([[0.8, 0.0, 0.0], [2.2, 0.5, 0.75], [-0.2, -0.45, 1.35],
                      [0.2, 0.45, 1.15]])
    lower, upper = FitnessSettings().box(spaag)
    assert_allclose(lower, heads.min(0) - 0.7, atol=1e-12)
    assert_allclose(upper, heads.max(0) + 0.7, atol=1e-12)
    lower, upper = FitnessSettings().box(load_config())
    assert_allclose(lower, [-0.5, -0.7, -1.0], atol=1e-12)
    assert_allclose(upper, [0.9, 0.7, 1.25], atol=1e-12)
    # a box in the config wins
    lower, upper = FitnessSettings(search_lower_m=[-1, -1, -1], search_upper_m=[1, 1, 1]).box(
        spaag)
    assert_allclose(lower, -1.0)
    assert_allclose(upper, 1.0)


def test_correlation_term_is_smooth_and_falls_with_the_correlation():
    # combine() on hand-made raw metrics: R = (2 - r) / (2 - r_common), across r = 0.05 (where
    # the old guarded 1 / max(r, 0.05) had its cliff) and below 0 (where it was flat)
    s = FitnessSettings()
    r = np.linspace(-0.6, 0.95, 32)
    n = r.size
    raw = {'usage': np.ones(n), 'margins': np.full((n, 12), 0.5),
           'driver': {'mse_f': np.ones(n), 'mse_w': np.ones(n), 'corr_f': r}}
    common = {'usage': 1.0, 'margins': np.full(12, 0.5),
              'driver': {'mse_f': 1.0, 'mse_w': 1.0, 'corr_f': -0.12}}
    _, terms = combine(raw, common, s, 'single', ('driver',), 'driver', 0.45)
    assert_allclose(terms['correlation'], (2.0 - r) / 2.12, rtol=1e-12)
    assert np.all(np.diff(terms['correlation']) < 0.0)
    # near r = 1 it is the paper's 1 / r to first order: value and slope
    common['driver']['corr_f'] = 0.96
    raw['driver']['corr_f'] = np.array([0.96, 0.97])
    _, terms = combine({**raw, 'usage': np.ones(2), 'margins': np.full((2, 12), 0.5),
                        'driver': {**raw['driver'], 'mse_f': np.ones(2)}}, common, s, 'single',
                       ('driver',), 'driver', 0.45)
    paper = (1.0 / 0.97) / (1.0 / 0.96)
    assert terms['correlation'][0] == 1.0
    assert abs(terms['correlation'][1] - paper) < 0.1 * (1.0 - paper)    # second order: 7 %


def test_bad_inputs_raise(spaag, fig6):
    with pytest.raises(ConfigError, match='empty or inverted on x'):
        WashoutFitness(spaag, [fig6], search_lower_m=[1.0, -1, -1], search_upper_m=[0.5, 1, 1])
    with pytest.raises(ConfigError, match='at least 1'):
        FitnessSettings(max_evals=0)
    with pytest.raises(ConfigError, match='lacks the master'):
        WashoutFitness(spaag, [fig6], mode='multi', task='drive',
                       occupant=['commander', 'gunner'])
    with pytest.raises(ConfigError, match='unknown task'):
        WashoutFitness(spaag, [fig6], task='swim')
    t, f, w = fig6
    with pytest.raises(InputError, match='too short for the filters'):
        WashoutFitness(spaag, [(t[:200], f[:200], w[:200])])
    with pytest.raises(InputError, match='at least one trajectory'):
        WashoutFitness(spaag, [])
    with pytest.raises(ConfigError, match='unknown fitness setting'):
        WashoutFitness(spaag, [fig6], weight_fun=1.0)
    with pytest.raises(InputError, match=r'shape \(n, 3\)'):
        WashoutFitness(spaag, [fig6])(np.zeros((2, 2)))


def test_experiments_command_writes_table_and_figures(tmp_path):
    from washout_ros.experiments import main
    assert main(['--out', str(tmp_path), '--runs', '1', '--iterations', '1', '--swarm',
                 '4']) == 0
    table = (tmp_path / 'table1.md').read_text()
    assert 'single occupant' in table and 'multi-occupant (drive task)' in table
    assert "ACPSO at PSO's evaluations" in table
    for name in ('fig7_sensation.png', 'fig8_actuator_usage.png', 'fig9_convergence.png'):
        assert (tmp_path / name).stat().st_size > 1000


# -- the completed washout (gravity and pivot modes, tilt acceleration limit) ------------------

def _surge_and_sway(rate_hz=100.0, duration_s=12.0):
    """Surge and sway together, sustained and oscillating, with roll, pitch and yaw rates:
    both tilt axes are busy (the sustained parts ask for more than the tilt angle limits)."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    ramp = np.minimum(t / 2.0, 1.0)

    def hold(t0, t1):
        u = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
        return u * u * (3.0 - 2.0 * u)

    f = np.column_stack([1.5 * hold(1.0, 3.0) + 2.0 * ramp * np.sin(2 * np.pi * 0.8 * t),
                         -1.8 * hold(3.0, 5.0) + 1.5 * ramp * np.sin(2 * np.pi * 1.1 * t + 0.5),
                         9.80665 + 0.3 * np.sin(2 * np.pi * 0.4 * t)])
    w = np.column_stack([0.05 * np.sin(2 * np.pi * 0.3 * t),
                         0.04 * np.sin(2 * np.pi * 0.2 * t + 1),
                         0.1 * np.sin(2 * np.pi * 0.1 * t)])
    return t, f, w


# Unequal per-axis tilt settings, (pitch, roll) order, all binding on _surge_and_sway: a fitness
# that read one axis's limit for the other would not follow simulate().
_TILT = dict(tilt_scale=[0.5, 0.7], tilt_max_rate_rad_s=[0.03, 0.05],
             tilt_max_acceleration_rad_s2=[0.08, 0.2], tilt_max_angle_rad=[0.06, 0.09])


def _with_washout(config, **changes):
    return dataclasses.replace(config, washout=config.washout.replace(**changes))


@pytest.fixture(scope='module')
def surge_and_sway():
    return _surge_and_sway()


def test_tilt_limits_bind_on_both_axes_of_the_mode_test_case(surge_and_sway):
    # the case of the mode test below reaches every tilt limit (else it could not tell them)
    config = _with_washout(load_config(), **_TILT)
    res = simulate(config, *surge_and_sway)
    tilt = res.washout.tilt                        # [roll, pitch]
    rate = np.diff(tilt, axis=0) / 0.01
    acc = np.diff(rate, axis=0) / 0.01
    for axis, limit in ((1, 0), (0, 1)):          # tilt column, limit index (pitch, roll)
        # (the acceleration-limited approach overshoots the clipped target by about
        # rate * dt / 2: 0.3 % here)
        assert_allclose(np.abs(tilt[:, axis]).max(), _TILT['tilt_max_angle_rad'][limit],
                        rtol=0.01)
        assert_allclose(np.abs(rate[:, axis]).max(), _TILT['tilt_max_rate_rad_s'][limit],
                        rtol=1e-6)
        assert_allclose(np.abs(acc[:, axis]).max(), _TILT['tilt_max_acceleration_rad_s2'][limit],
                        rtol=1e-6)


# Soft input limits that bind on _surge_and_sway, unequal per axis
_SOFT = dict(translation_limit=[1.2, 0.9, 0.2], rotation_limit=[0.03, 0.02, 0.05])


@pytest.mark.parametrize('soft', [False, True], ids=['linear', 'soft_limits'])
@pytest.mark.parametrize('gravity_mode', GRAVITY_MODES)
@pytest.mark.parametrize('pivot_mode', PIVOT_MODES)
def test_fitness_equals_simulate_in_every_mode(surge_and_sway, gravity_mode, pivot_mode, soft):
    config = _with_washout(load_config(), gravity_mode=gravity_mode, pivot_mode=pivot_mode,
                           **_TILT, **(_SOFT if soft else {}))
    fit = WashoutFitness(config, [surge_and_sway])
    X = config.platform_centre_m + np.array([[0.6, -0.4, -0.5], [-0.5, 0.3, 0.6]])
    values = fit(X)
    for x, v in zip(X, values):
        assert_allclose(v, by_hand(config, surge_and_sway, x, 'driver'), rtol=1e-9)
    assert_allclose(values, [fit.reference(x) for x in X], rtol=1e-9)


def test_modes_change_the_fitness(surge_and_sway):
    # each mode is felt (so the equality above is not that of four identical chains)
    x = load_config().platform_centre_m + np.array([[0.6, -0.4, -0.5]])
    values = {}
    for gm in GRAVITY_MODES:
        for pm in PIVOT_MODES:
            config = _with_washout(load_config(), gravity_mode=gm, pivot_mode=pm, **_TILT)
            values[gm, pm] = WashoutFitness(config, [surge_and_sway])(x)[0]
    v = np.array(list(values.values()))
    assert np.min(np.abs(v[:, None] - v[None, :]) + np.eye(4)) > 1e-3


# -- the limits cut at the common position ------------------------------------------------------

def _limited_case(kind):
    """A config and trajectory that the limits cut at the common position, angles included.

    ``rate``: fig6 twice as strong on a platform with 0.05 m/s actuators (the commanded
    lengths stay inside, the rate limit scales whole steps, angles too). ``stroke``: fig6 on a
    platform of +-0.02 m stroke (translation cut to zero, angles scaled).
    """
    config = load_config()
    geo = config.platform
    s = make_scenario('fig6', 100.0, 12.0)
    f, w = s.specific_force.copy(), s.angular_velocity.copy()
    if kind == 'rate':
        f[:, :2] *= 2.0
        f[:, 2] = 9.80665 + 2.0 * (f[:, 2] - 9.80665)
        w *= 2.0
        geo = dataclasses.replace(geo, max_rate_m_s=0.05)
    else:
        neutral = float(geo.neutral_lengths_m[0])
        geo = dataclasses.replace(geo, min_length_m=neutral - 0.02, max_length_m=neutral + 0.02)
    return dataclasses.replace(config, platform=geo), (s.t, f, w)


@pytest.mark.parametrize('kind', ['rate', 'stroke'])
def test_terms_follow_simulate_where_the_limits_cut(kind):
    # Usage comes from the limited lengths, and the head moves with the limited pose (its
    # rotation, not the commanded one): both differ from the commanded here, so a kernel that
    # took either from the commanded pose would not match simulate().
    config, traj = _limited_case(kind)
    x = config.platform_centre_m + np.array([0.3, 0.1, -0.2])
    res = simulate(config, *traj, x)
    assert res.limited_fraction > 0.05
    assert np.abs(res.pose[:, 3:] - res.commanded_pose[:, 3:]).max() > 1e-3
    commanded = leg_lengths(config.platform, res.commanded_pose)
    neutral = config.platform.neutral_lengths_m
    usage_commanded = np.mean(np.abs(commanded - neutral).sum(1))
    assert abs(usage_commanded - res.mean_actuator_usage_m) > 1e-3 * res.mean_actuator_usage_m
    fit = WashoutFitness(config, [traj], angular_weight=1.0)
    raw = fit.raw_metrics(x[None])
    ref = reference_metrics(res, ('driver',), config.platform)
    assert_allclose(raw['usage'][0], np.mean(np.abs(res.lengths_m - neutral).sum(1)), rtol=1e-9)
    assert_allclose(raw['margins'][0], ref['margins'], rtol=1e-9, atol=1e-12)
    for key in ('mse_f', 'mse_w', 'corr_f'):
        assert_allclose(raw['driver'][key][0], ref['driver'][key], rtol=1e-9, err_msg=key)
    # the false-cue share: a count of samples, equal but where a sample sits within rounding
    # of a threshold (one sample's weight)
    assert abs(raw['driver']['false_f'][0] - ref['driver']['false_f']) <= 1.0 / res.t.size
    f, terms = fit.terms(x[None])
    assert_allclose(f[0], fit.reference(x), rtol=1e-9)
    if kind == 'rate':      # commanded lengths inside: a finite fitness to compare in full
        assert terms['barrier'][0] < 1.0


def test_settled_optimum_holds_what_the_motion_cannot_determine_and_is_not_the_box():
    # fig6 is pure surge and pitch: with w = (0, w_y, 0), eq. 5's w x r, w x (w x r) and
    # dw/dt x r have no term in r_y, so the fitness is flat in y (exactly) and y must come back
    # at the common position, whatever the swarm ended at. On the lane change, with the
    # shipped tuning, the optimum lies a few cm behind the cabin's rear wall (x = -0.5 m): in
    # the cabin box it is reported on that wall, and in boxes grown by 1 and 3 m it is the same
    # interior point. (With the classical code defaults the fitness keeps falling forward:
    # test_a_fitness_that_runs_to_the_wall_is_reported_there.)
    config = load_shipped_config()
    s = load_fitness_settings()
    for name in ('fig6', 'lane_change'):
        sc = make_scenario(name, 50.0)
        fit = WashoutFitness(config, [(sc.t, sc.specific_force, sc.angular_velocity)],
                             settings=s)
        found = []
        for grow in (0.0, 1.0, 3.0):
            lo, hi = fit.lower - grow, fit.upper + grow
            r = minimize(fit, lo, hi, swarm_size=20, max_iter=30, max_evals=600, seed=1)
            st = settle(fit, r.x, lo, hi, fit.common_position_m, s.flat_tolerance,
                        s.sensitivity_step)
            found.append(st)
            assert st.fun < fit(fit.common_position_m[None])[0]
        if name == 'fig6':
            assert all(st.held.tolist() == [False, True, False] for st in found)
            assert all(st.x[1] == fit.common_position_m[1] for st in found)
            assert all(st.sensitivity[1] < 1e-12 for st in found)
        else:
            assert found[0].on_bound == ['lower', '', ''] and found[0].x[0] == fit.lower[0]
            for st in found[1:]:
                assert st.on_bound == ['', '', ''] and not st.held.any()
            # x is shallow there (sensitivity about 1.3e-3): the same point within 5 cm
            assert_allclose(found[1].x, found[2].x, atol=0.05)
            assert -0.7 < found[1].x[0] < fit.lower[0]


def test_a_fitness_that_runs_to_the_wall_is_reported_there():
    # The lane change with the classical code defaults (r = -0.35 at the common position): the
    # fitness falls as the washout position moves forward, out of any box (the cabin's front
    # wall at x = 0.9 m, and 1.9 m for the cabin grown by 1 m), under the paper's guarded 1/r
    # and under 2 - r alike. The optimum is where the box stopped it, and says so.
    config = load_config()
    s = load_fitness_settings()
    sc = make_scenario('lane_change', 50.0)
    fit = WashoutFitness(config, [(sc.t, sc.specific_force, sc.angular_velocity)], settings=s)
    for grow in (0.0, 1.0):
        lo, hi = fit.lower - grow, fit.upper + grow
        r = minimize(fit, lo, hi, swarm_size=20, max_iter=30, max_evals=600, seed=1)
        st = settle(fit, r.x, lo, hi, fit.common_position_m, s.flat_tolerance,
                    s.sensitivity_step)
        assert st.on_bound[0] == 'upper' and st.x[0] == hi[0]
        assert st.on_bound[1:] == ['', '']


def test_task_led_optima_differ_where_the_stations_feel_different_motion():
    # firing_halt: the hull rocking after a stop, turret slews and bursts reach the driver
    # (2.2 m ahead of the CG) and the commander (1.35 m above the platform centre) through
    # different lever arms. The drive and command tasks then give optima some 0.3 m apart, and
    # the driver and the commander are each served best (lowest perceived specific-force MSE,
    # from simulate(), the independent chain) by their own task's optimum. (The gunner sits
    # 0.45 m from the commander: the fire optimum serves the gunner 0.3 % worse than the
    # command optimum does; README, "Task-led optima".)
    spaag = load_shipped_config(default_config_path('spaag.yaml'))
    s = load_fitness_settings(default_config_path('spaag.yaml'))
    sc = make_scenario('firing_halt', 50.0)
    traj = (sc.t, sc.specific_force, sc.angular_velocity)
    optimum = {}
    for task in ('drive', 'command'):
        fit = WashoutFitness(spaag, [traj], 'multi', task, settings=s)
        r = minimize(fit, fit.lower, fit.upper, swarm_size=20, max_iter=40, max_evals=800,
                     seed=1)
        optimum[task] = settle(fit, r.x, fit.lower, fit.upper, fit.common_position_m,
                               s.flat_tolerance, s.sensitivity_step).x
    assert np.linalg.norm(optimum['drive'] - optimum['command']) > 0.15
    mse = {task: {n: simulate(spaag, *traj, x).fidelity[n].mse_specific_force
                  for n in ('driver', 'commander')} for task, x in optimum.items()}
    assert mse['drive']['driver'] < mse['command']['driver']
    assert mse['command']['commander'] < mse['drive']['commander']


def test_mse_reference_still_makes_the_mse_term_the_ratio_to_standing_still():
    raw = {'usage': np.ones(2), 'margins': np.full((2, 12), 0.5),
           'driver': {'mse_f': np.array([0.5, 2.0]), 'mse_w': np.array([0.01, 0.04]),
                      'corr_f': np.array([0.9, 0.9])}}
    common = {'usage': 1.0, 'margins': np.full(12, 0.5),
              'driver': {'mse_f': 1.0, 'mse_w': 0.02, 'corr_f': 0.9, 'still_f': 4.0,
                         'still_w': 0.05}}
    _, paper = combine(raw, common, FitnessSettings(), 'single', ('driver',), 'driver', 0.45)
    assert_allclose(paper['mse'], [0.5, 2.0])
    _, still = combine(raw, common, FitnessSettings(mse_reference='still'), 'single',
                       ('driver',), 'driver', 0.45)
    assert_allclose(still['mse'], [0.5 / 4.0, 2.0 / 4.0])
    s = FitnessSettings(mse_reference='still', angular_weight=10.0)
    _, both = combine(raw, common, s, 'single', ('driver',), 'driver', 0.45)
    assert_allclose(both['mse'], [(0.5 + 0.1) / 4.5, (2.0 + 0.4) / 4.5])
    with pytest.raises(ConfigError, match='mse_reference'):
        FitnessSettings(mse_reference='vehicle')
