"""Co-tuning (core/tuning.py): the washout position and cueing parameters together.

Checked against an independent path: the candidate's configuration built by hand
(``dataclasses.replace`` of the parsed WashoutParameters, not the ROS-parameter route the
fitness takes), one ``simulate()``, and eq. 9 written out (``hand_fitness.by_hand``).
"""

import dataclasses

from hand_fitness import by_hand
import numpy as np
from numpy.testing import assert_allclose
import pytest

from washout_ros.core import config as cfg
from washout_ros.core.chain import config_from_parameters, simulate
from washout_ros.core.errors import ConfigError
from washout_ros.core.fitness import fitness_settings
from washout_ros.core.optimize import settle
from washout_ros.core.scenarios import make_scenario
from washout_ros.core.tuning import TuningFitness


@pytest.fixture(scope='module')
def params():
    return cfg.load_parameters(cfg.default_config_path())


@pytest.fixture(scope='module')
def lane():
    s = make_scenario('lane_change', 50.0)
    return s.t, s.specific_force, s.angular_velocity


def _fitness(params, traj, *tune, **changes):
    s = fitness_settings(params).replace(tune=tune, **changes)
    return TuningFitness(params, [traj], settings=s)


def test_a_cotuned_candidate_is_the_chain_with_those_parameters(params, lane):
    fit = _fitness(params, lane, 'washout_position', 'tilt.scale', 'translation.cutoff_rad_s[1]')
    assert fit.labels == ['washout_position[0]', 'washout_position[1]', 'washout_position[2]',
                          'tilt.scale[0]', 'tilt.scale[1]', 'translation.cutoff_rad_s[1]']
    x = np.array([0.4, 0.1, -0.2, 0.3, 0.25, 2.5])
    overrides, r = fit.candidate(x)
    assert overrides['tilt.scale'] == [0.3, 0.25]
    assert overrides['translation.cutoff_rad_s'] == [
        params['translation.cutoff_rad_s'][0], 2.5, params['translation.cutoff_rad_s'][2]]
    config = config_from_parameters(params)
    washout = config.washout
    tuned = dataclasses.replace(config, washout=dataclasses.replace(
        washout, tilt_scale=np.array([0.3, 0.25]),
        translation_cutoff_rad_s=np.array([washout.translation_cutoff_rad_s[0], 2.5,
                                           washout.translation_cutoff_rad_s[2]])))
    assert_allclose(fit(x[None])[0], by_hand(config, lane, r, 'driver', tuned_config=tuned),
                    rtol=1e-10)
    # at the configured values and the common position: the position-only fitness there
    ref = fit.reference_point
    assert_allclose(ref[:3], config.platform_centre_m)
    assert_allclose(ref[3:], [*washout.tilt_scale, washout.translation_cutoff_rad_s[1]])
    position = _fitness(params, lane, 'washout_position')
    assert position.position_only and not fit.position_only
    assert_allclose(fit(ref[None])[0], position(position.reference_point[None])[0],
                    rtol=1e-9)


def test_constraints_make_a_candidate_infeasible(params, lane):
    # tilt fast and far (scale 1, rate up to 4 deg/s), against a 3.6 deg/s threshold (the
    # configured tuning tilts at 3.2 deg/s here, scale 1 at its 4 deg/s rate limit)
    fit = _fitness(params, lane, 'tilt.scale', max_tilt_rate_rad_s=np.radians(3.6))
    f, figures = fit.evaluate(np.array([[1.0, 1.0], fit.reference_point]))
    tilt = [fig[0]['tilt_rate_rad_s'] for fig in figures]
    assert tilt[0] > np.radians(3.6) > tilt[1]
    assert f[0] >= fit.settings.penalty_infeasible
    # graded: the value grows with the relative excess
    assert f[0] == pytest.approx(
        fit.settings.penalty_infeasible * (tilt[0] / np.radians(3.6)), rel=1e-12)
    assert f[1] < 10.0
    # a limited-share threshold of 0 makes any cut infeasible; none is cut here
    assert figures[1][0]['limited_share'] == 0.0


def test_the_false_cue_constraint_runs_on_the_swarm_kernel_as_the_chain_counts_it(params):
    # the rough slalom's false cues depend on the tilt and sway gains; with the constraint on,
    # the filter's parameters still go to the compiled kernel, whose false-cue share of each
    # row is the chain's (constraint_values of simulate()), and a row above the limit scores
    # the graded penalty
    s = make_scenario('slalom_rough', 50.0)
    slalom = (s.t, s.specific_force, s.angular_velocity)
    fit = _fitness(params, slalom, 'tilt.scale', 'translation.scale[1]',
                   max_false_cue_share=0.2)
    assert fit.swarm
    X = np.array([fit.reference_point, [0.6, 0.7, 0.9], [0.1, 0.05, 0.2]])
    f, figures = fit.evaluate(X)
    ours = [fig[0]['false_cue_share'] for fig in figures]
    chain = [fit.figures(x)[0]['false_cue_share'] for x in X]
    assert_allclose(ours, chain, rtol=0, atol=1.0 / s.t.size)
    assert len(set(np.round(ours, 3))) == 3                  # the rows differ
    for value, share in zip(f, ours):
        if share > 0.2:
            assert value == pytest.approx(fit.settings.penalty_infeasible * share / 0.2,
                                          rel=1e-12)
        else:
            assert value < 10.0
    assert max(ours) > 0.2 > min(ours)                       # both cases are there


def test_a_parameter_the_motion_does_not_excite_is_held_at_its_configured_value(params, lane):
    # the lane change has no surge to speak of: the pitch tilt's gain (tilt.scale[0], fed by
    # the surge force) changes the fitness by almost nothing, the roll tilt's by a lot
    fit = _fitness(params, lane, 'tilt.scale')
    x = np.array([0.9, 0.3])
    st = settle(fit, x, fit.lower, fit.upper, fit.reference_point, 1e-3)
    assert st.held.tolist() == [True, False]
    assert st.x.tolist() == [params['tilt.scale'][0], 0.3]


def test_bad_tuning_requests_say_what_to_change(params, lane):
    with pytest.raises(ConfigError, match='close: tilt.scale'):
        _fitness(params, lane, 'tilt.scal')
    with pytest.raises(ConfigError, match='has 2 axes'):
        _fitness(params, lane, 'tilt.scale[2]')
    with pytest.raises(ConfigError, match='outside its tuning bounds'):
        _fitness(params, lane, 'tilt.scale', upper={'tilt.scale': [0.1, 0.1]})
    with pytest.raises(ConfigError, match='no lower bound for mpc.horizon_s'):
        _fitness(params, lane, 'mpc.horizon_s')
    with pytest.raises(ConfigError, match='twice'):
        _fitness(params, lane, 'tilt.scale', 'tilt.scale[0]')
    # bounds from the parameter file's optimizer.lower / optimizer.upper groups
    s = fitness_settings({**params, 'optimizer.tune': ['mpc.horizon_s'],
                          'optimizer.lower.mpc.horizon_s': 0.6,
                          'optimizer.upper.mpc.horizon_s': 2.0})
    assert s.lower == {'mpc.horizon_s': 0.6} and s.upper == {'mpc.horizon_s': 2.0}
    fit = TuningFitness(params, [lane], settings=s)
    assert fit.labels == ['mpc.horizon_s'] and fit.lower.tolist() == [0.6]
    assert fit.candidate([1.5])[0] == {'mpc.horizon_s': 1.5}


def test_two_dask_workers_give_the_in_process_result_exactly(params, lane):
    # the same seed, the same swarm, the same chain: only where it runs differs
    pytest.importorskip('distributed')
    from washout_ros.cluster import open_evaluator
    from washout_ros.core.optimize import minimize

    short = tuple(a[:600] for a in lane)      # 12 s at 50 Hz
    s = fitness_settings(params).replace(tune=('washout_position[2]', 'tilt.scale[1]'))
    # both paths: the compiled kernel (a task per bag) and the chain (a task per candidate
    # and bag, the path of the MPC's parameters)
    for swarm in (True, False):
        results = []
        for workers in (1, 2):
            with open_evaluator(workers) as evaluator:
                assert evaluator.workers == workers
                fit = TuningFitness(params, [short, lane], settings=s, evaluator=evaluator)
                assert fit.swarm
                fit.swarm = swarm
                r = minimize(fit, fit.lower, fit.upper, swarm_size=6, max_iter=3,
                             max_evals=30, seed=3)
                results.append((r.x.copy(), r.fun, r.history_best.copy()))
        assert np.array_equal(results[0][0], results[1][0])
        assert results[0][1] == results[1][1]
        assert np.array_equal(results[0][2], results[1][2])


def test_open_evaluator_refuses_what_cannot_run():
    from washout_ros.cluster import open_evaluator

    with pytest.raises(ConfigError, match='workers must be an integer >= 1'):
        with open_evaluator(0):
            pass


@pytest.mark.parametrize('config_file, mode', [('washout.yaml', 'single'),
                                               ('spaag.yaml', 'multi')])
def test_the_compiled_kernel_scores_a_cotuning_as_the_chain_does(config_file, mode, lane):
    # The classical filter's per-axis parameters go to the compiled kernel, each row its own
    # (TuningFitness.swarm); it must give what one simulate() per candidate gives, terms,
    # constraint figures and penalties, on several bags, soft limits included.
    params = cfg.load_parameters(cfg.default_config_path().replace('washout.yaml',
                                                                   config_file))
    fig6 = make_scenario('fig6', 50.0)
    s = fitness_settings(params).replace(tune=(
        'washout_position', 'translation.scale', 'tilt.scale', 'tilt.max_rate_rad_s',
        'rotation.cutoff_rad_s[2]', 'translation.limit_m_s2'))
    fit = TuningFitness(params, [lane, (fig6.t, fig6.specific_force, fig6.angular_velocity)],
                        mode=mode, settings=s)
    assert fit.swarm and len(fit.labels) == 14
    X = np.random.default_rng(2).uniform(fit.lower, fit.upper, (9, fit.lower.size))
    X[0] = fit.reference_point
    fast, fast_figures = fit.evaluate(X)
    fit.swarm = False
    slow, slow_figures = fit.evaluate(X)
    assert_allclose(fast, slow, rtol=1e-9)
    assert np.sum(slow > s.penalty_infeasible) >= 1       # a constraint bound somewhere
    for a, b in zip(fast_figures, slow_figures):
        for fa, fb in zip(a, b):
            assert_allclose(fa['tilt_rate_rad_s'], fb['tilt_rate_rad_s'], rtol=1e-9)
            assert fa['limited_share'] == fb['limited_share']


def test_a_filter_the_bounds_cannot_build_is_refused(params, lane):
    with pytest.raises(ConfigError, match='lower tuning bounds make an invalid filter'):
        _fitness(params, lane, 'tilt.cutoff_rad_s',
                 **{'lower': {'tilt.cutoff_rad_s': [0.0, 0.0]}})


def test_the_mpc_cotuning_file_tunes_the_mpc_through_the_chain(params, lane):
    # config/cotune_mpc.yaml on the cabin: the method is the MPC, the tuned coordinates its
    # washout position and MPC parameters, and a candidate scores as eq. 9 written out from
    # simulate() with those MPC parameters put in by hand (the paper's weights and barrier:
    # cotune.yaml not layered here, the file's barrier put back)
    mpc_params = {**params, **cfg.load_parameters(cfg.default_config_path('cotune_mpc.yaml'))}
    s = fitness_settings(mpc_params)
    assert s.penalty_actuator == 0.0
    s = s.replace(penalty_actuator=fitness_settings(params).penalty_actuator)
    short = tuple(a[:700] for a in lane)       # 14 s at 50 Hz, the lane change inside
    fit = TuningFitness(mpc_params, [short], settings=s)
    assert fit.labels == ['washout_position[0]', 'washout_position[1]', 'washout_position[2]',
                          'mpc.prediction_decay_s', 'mpc.weight.position[0]',
                          'mpc.weight.position[1]', 'mpc.terminal_weight']
    assert not fit.swarm                         # the MPC runs the chain
    x = np.array([0.4, 0.1, -0.2, 1.2, 0.5, 2.0, 1.0])
    config = config_from_parameters(mpc_params)
    assert config.method == 'mpc'
    tuned = dataclasses.replace(config, mpc=config.mpc.replace(
        prediction_decay_s=1.2, terminal_weight=1.0,
        weight_position=np.array([0.5, 2.0, *config.mpc.weight_position[2:]])))
    assert_allclose(fit(x[None])[0], by_hand(config, short, x[:3], 'driver',
                                             tuned_config=tuned), rtol=1e-9)


def test_the_specific_force_cotuning_file_scores_the_worst_felt_ratio_alone(params, lane):
    # config/cotune_specific_force.yaml on cotune.yaml: the fitness of a candidate over two bags
    # (worst case) is the larger of the driver's specific-force MSE ratios to standing still
    # that simulate() reports for those parameters, and nothing else (no correlation, angular
    # velocity, usage or barrier term)
    files = {**params, **cfg.load_parameters(cfg.default_config_path('cotune.yaml')),
             **cfg.load_parameters(cfg.default_config_path('cotune_specific_force.yaml'))}
    s = make_scenario('launch_brake', 50.0)
    bags = [lane, (s.t, s.specific_force, s.angular_velocity)]
    fit = TuningFitness(files, bags, aggregate='worst', settings=fitness_settings(files))
    assert len(fit.labels) == 26 and fit.swarm
    x = fit.reference_point.copy()
    x[:3] = [0.5, -0.1, -0.4]                                   # the washout position
    x[fit.labels.index('translation.scale[1]')] = 0.4
    x[fit.labels.index('tilt.scale[0]')] = 0.35
    x[fit.labels.index('rotation.cutoff_rad_s[0]')] = 0.3
    overrides, _ = fit.candidate(x)
    config = config_from_parameters({**files, **overrides})
    ratios = [simulate(config, *bag).fidelity['driver'].ratio_specific_force for bag in bags]
    assert 0.3 < min(ratios) < max(ratios) < 1.0                 # feasible, both bags differ
    assert_allclose(fit(x[None])[0], max(ratios), rtol=1e-9)
