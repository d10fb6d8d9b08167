"""Tests of washout_ros.core.optimize: PSO, ACPSO (default) and the paper's literal ACPSO."""

import numpy as np
import pytest

from washout_ros.core import optimize
from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.optimize import (
    adaptive_inertia,
    keep_if_not_better,
    logistic_map,
    minimize,
    settle,
)

METHODS = ['pso', 'acpso', 'acpso-paper']
LOWER = np.array([-1.0, -2.0, 0.0])
UPPER = np.array([1.0, 2.0, 1.0])
SHIFT = np.array([0.3, -1.2, 0.9])


def sphere(x):
    return np.sum((x - SHIFT) ** 2, axis=1)


class Recorder:
    """Fitness that keeps every batch it was given."""

    def __init__(self, f=sphere):
        self.f = f
        self.batches = []

    def __call__(self, x):
        self.batches.append(x.copy())
        return self.f(x)

    @property
    def rows(self):
        return sum(len(b) for b in self.batches)


@pytest.mark.parametrize('method', METHODS)
def test_finds_shifted_sphere_minimum(method):
    res = minimize(sphere, LOWER, UPPER, method=method, max_iter=100, seed=3)
    np.testing.assert_allclose(res.x, SHIFT, atol=2e-3)
    assert res.fun < 1e-5
    assert res.fun == pytest.approx(float(sphere(res.x[None])[0]), abs=0.0)
    assert res.method == method and res.seed == 3


@pytest.mark.parametrize('method', METHODS)
def test_minimum_on_a_face_of_the_box(method):
    # Optimum outside the box: the constrained minimum is on the face x0 = upper.
    target = np.array([1.3, 0.5, 0.5])
    res = minimize(lambda x: np.sum((x - target) ** 2, axis=1), LOWER, UPPER, method=method,
                   max_iter=80, seed=1)
    np.testing.assert_allclose(res.x, [1.0, 0.5, 0.5], atol=5e-3)


@pytest.mark.parametrize('method', METHODS)
def test_reproducible_with_seed_and_seeds_differ(method):
    a = minimize(sphere, LOWER, UPPER, method=method, max_iter=10, seed=7)
    b = minimize(sphere, LOWER, UPPER, method=method, max_iter=10, seed=7)
    c = minimize(sphere, LOWER, UPPER, method=method, max_iter=10, seed=8)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.history_best, b.history_best)
    assert a.nfev == b.nfev
    assert not np.array_equal(a.x, c.x)


def test_seed_none_reports_a_seed_that_reproduces_the_run():
    a = minimize(sphere, LOWER, UPPER, max_iter=5)
    assert isinstance(a.seed, int)
    b = minimize(sphere, LOWER, UPPER, max_iter=5, seed=a.seed)
    np.testing.assert_array_equal(a.x, b.x)


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('budget', [13, 14, 100, 257])
def test_budget_is_exact_and_never_exceeded(method, budget):
    rec = Recorder()
    res = minimize(rec, LOWER, UPPER, method=method, max_iter=10 ** 4, max_evals=budget, seed=0)
    assert rec.rows == res.nfev == budget
    assert all(len(b) > 0 for b in rec.batches)
    assert 'budget' in res.message
    # The reported optimum is one of the evaluated rows, with its fitness.
    rows = np.concatenate(rec.batches)
    assert res.fun == pytest.approx(sphere(rows).min(), abs=0.0)


@pytest.mark.parametrize('method', METHODS)
def test_positions_stay_in_the_box(method):
    # A bowl centred far outside the box pushes particles into the walls.
    rec = Recorder(lambda x: np.sum((x - [5.0, -5.0, 3.0]) ** 2, axis=1))
    minimize(rec, LOWER, UPPER, method=method, max_iter=40, seed=2)
    rows = np.concatenate(rec.batches)
    assert np.all(rows >= LOWER) and np.all(rows <= UPPER)


@pytest.mark.parametrize('method', METHODS)
def test_history_shapes_and_best_is_non_increasing(method):
    res = minimize(sphere, LOWER, UPPER, method=method, max_iter=25, seed=4)
    assert res.nit == 25
    assert res.history_best.shape == res.history_mean.shape == (26,)
    assert np.all(np.diff(res.history_best) <= 0.0)
    assert res.history_best[-1] == res.fun
    # The swarm mean is never below the best value seen.
    assert np.all(res.history_mean >= res.history_best)


def test_eq15_inertia_for_a_hand_made_swarm():
    # f_avg = 3, f_min = 1: rho = |f - 1| / 2 = 0, 0.5, 1, 2.5.
    f = [1.0, 2.0, 3.0, 6.0]
    w = adaptive_inertia(f, w_min=0.4, w_max=0.9)
    np.testing.assert_allclose(w, [0.4, 0.65, 0.9, 0.9])
    # Eq. 16 as printed adds to the previous inertia: 0.7 + 0.5 * 2.5.
    w_lit = adaptive_inertia(f, 0.4, 0.9, w_prev=[0.7, 0.7, 0.7, 0.7], literal=True)
    np.testing.assert_allclose(w_lit, [0.4, 0.65, 0.9, 1.95])


def test_inertia_guards_equal_and_infinite_fitness():
    # All equal: f_avg == f_min; no division by zero, the swarm keeps exploring (w_max).
    np.testing.assert_allclose(adaptive_inertia([2.0, 2.0, 2.0], 0.4, 0.9), [0.9] * 3)
    np.testing.assert_allclose(adaptive_inertia([np.inf] * 2, 0.4, 0.9), [0.9] * 2)
    # +inf counts as the worst finite value (3): f = 1, 3, 3 -> f_avg = 7/3, rho = 0, 1.5.
    w = adaptive_inertia([1.0, 3.0, np.inf], 0.4, 0.9, w_prev=[0.5, 0.5, 0.5], literal=True)
    np.testing.assert_allclose(w, [0.4, 0.5 + 0.5 * 1.5, 0.5 + 0.5 * 1.5])
    with pytest.raises(ConfigError, match='w_prev'):
        adaptive_inertia([1.0, 2.0], literal=True)


def test_logistic_map_values():
    z0 = np.array([0.1, 0.3, 0.75])
    z = logistic_map(z0, 3)
    z1 = 4.0 * z0 * (1.0 - z0)
    np.testing.assert_allclose(z[0], z1)
    np.testing.assert_allclose(z[1], 4.0 * z1 * (1.0 - z1))
    np.testing.assert_allclose(z[0], [0.36, 0.84, 0.75])  # 0.75 is the fixed point
    assert logistic_map(0.2, 5).shape == (5,)


def _inertia_seen(monkeypatch, method):
    seen = []
    real = optimize.adaptive_inertia

    def spy(*args, **kwargs):
        w = real(*args, **kwargs)
        seen.append(np.max(w))
        return w
    monkeypatch.setattr(optimize, 'adaptive_inertia', spy)

    def rastrigin(x):
        return np.sum(x ** 2 - 10.0 * np.cos(2 * np.pi * x) + 10.0, axis=1)
    minimize(rastrigin, [-5.0] * 3, [5.0] * 3, method=method, max_iter=30, seed=0)
    return np.array(seen)


def test_paper_mode_inertia_exceeds_w_max_while_default_never_does(monkeypatch):
    w_paper = _inertia_seen(monkeypatch, 'acpso-paper')
    assert w_paper.size == 30 and w_paper.max() > 0.9 + 0.1
    monkeypatch.undo()
    w_default = _inertia_seen(monkeypatch, 'acpso')
    assert w_default.size == 30 and w_default.max() <= 0.9


def test_nan_is_infeasible():
    # NaN where x0 > 0: the minimum of the sphere (x0 = 0.3) is excluded.
    def f(x):
        out = sphere(x)
        out[x[:, 0] > 0.0] = np.nan
        return out
    res = minimize(f, LOWER, UPPER, max_iter=60, seed=0)
    assert np.isfinite(res.fun) and res.x[0] <= 0.0
    np.testing.assert_allclose(res.x, [0.0, -1.2, 0.9], atol=1e-2)


def test_all_infeasible_returns_inf_without_crashing():
    res = minimize(lambda x: np.full(len(x), np.inf), LOWER, UPPER, max_iter=5, seed=0)
    assert res.fun == np.inf and res.x.shape == (3,)


def test_callback_progress_and_stop():
    calls = []

    def cb(k, x, f):
        calls.append((k, f))
        return k == 3
    res = minimize(sphere, LOWER, UPPER, max_iter=20, seed=0, callback=cb)
    assert [k for k, _ in calls] == [0, 1, 2, 3]
    assert res.nit == 3 and res.message == 'stopped by callback'
    assert calls[-1][1] == res.fun


def test_keyboard_interrupt_returns_best_so_far():
    state = {'calls': 0}

    def f(x):
        state['calls'] += 1
        if state['calls'] == 6:
            raise KeyboardInterrupt
        return sphere(x)
    res = minimize(f, LOWER, UPPER, method='pso', max_iter=50, seed=0)
    assert 'interrupted' in res.message
    assert res.nit == 4 and res.history_best.shape == (5,)
    assert np.isfinite(res.fun) and res.fun <= res.history_best[-1]


def test_keyboard_interrupt_before_any_evaluation_propagates():
    def f(x):
        raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        minimize(f, LOWER, UPPER, max_iter=5, seed=0)


@pytest.mark.parametrize('lower, upper, match', [
    ([0.0, 0.0], [1.0, 0.0], 'lower < upper'),
    ([0.0, 2.0], [1.0, 1.0], 'inverted'),
    ([0.0, -np.inf], [1.0, 1.0], 'finite'),
    ([0.0, np.nan], [1.0, 1.0], 'finite'),
    ([], [], 'D >= 1'),
    ([0.0, 0.0], [1.0, 1.0, 1.0], 'same length'),
    ([[0.0]], [[1.0]], '1-D'),
])
def test_bad_box(lower, upper, match):
    with pytest.raises(ConfigError, match=match):
        minimize(sphere, lower, upper)


@pytest.mark.parametrize('kwargs, match', [
    ({'swarm_size': 0}, 'swarm_size must be an integer >= 2'),
    ({'swarm_size': -5}, 'swarm_size'),
    ({'swarm_size': 10.0}, 'swarm_size'),
    ({'max_iter': 0}, 'max_iter must be an integer >= 1'),
    ({'max_evals': 0}, 'max_evals must be an integer >= 1'),
    ({'max_evals': -10}, 'max_evals'),
    ({'max_evals': 5, 'swarm_size': 10}, 'raise max_evals or lower swarm_size'),
    ({'method': 'ga'}, "unknown method 'ga'"),
    ({'method': 'pso', 'chaos_steps': 3}, r"unknown option\(s\) \['chaos_steps'\]"),
    ({'c1': -1.0}, 'c1 must be >= 0'),
    ({'v_max_frac': 0.0}, r'v_max_frac is a fraction'),
    ({'w_min': 0.95}, 'w_min <= w_max'),
    ({'coord_radius_min': 0.5}, 'coord_radius_min <= coord_radius'),
    ({'stall_sigma': 0.0}, 'stall_sigma is a fraction'),
    ({'chaos_steps': 0}, 'chaos_steps must be an integer >= 1'),
    ({'c2': float('nan')}, 'finite number'),
    ({'seed': -1}, 'seed must be'),
    ({'callback': 3}, 'callback must be callable'),
])
def test_bad_settings(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        minimize(sphere, LOWER, UPPER, **kwargs)


@pytest.mark.parametrize('fitness, match', [
    (lambda x: sphere(x)[:, None], r'must return shape \(13,\), got \(13, 1\)'),
    (lambda x: sphere(x)[:-1], 'must return shape'),
    (lambda x: float(sphere(x)[0]), 'must return shape'),
    (lambda x: np.full(len(x), -np.inf), '-inf'),
    (lambda x: ['a'] * len(x), 'must return numbers'),
])
def test_bad_fitness_output(fitness, match):
    with pytest.raises(InputError, match=match):
        minimize(fitness, LOWER, UPPER, seed=0)


def test_fitness_cannot_move_the_swarm_by_writing_into_its_argument():
    def vandal(x):
        out = sphere(x)
        x[:] = 1e9
        return out
    res = minimize(vandal, LOWER, UPPER, max_iter=20, seed=0)
    assert np.all(res.x >= LOWER) and np.all(res.x <= UPPER)


def test_default_swarm_size_is_spso2007():
    assert optimize.default_swarm_size(3) == 13
    assert optimize.default_swarm_size(1) == 12
    rec = Recorder()
    minimize(rec, LOWER, UPPER, method='pso', max_iter=1, seed=0)
    assert len(rec.batches[0]) == 13


def _best_before_each_batch(batches, f=sphere):
    """The best row evaluated before each batch (None before the first)."""
    best, best_f, out = None, np.inf, []
    for b in batches:
        out.append(best)
        fb = f(b)
        i = int(np.argmin(fb))
        if fb[i] < best_f:
            best, best_f = b[i].copy(), fb[i]
    return out


def test_default_local_search_steps_come_in_mirrored_pairs():
    # Wide box, central optimum: nothing is clipped, so each local round's two points lie
    # symmetrically about the best point known before the round.
    rec = Recorder()
    minimize(rec, [-10.0] * 3, [10.0] * 3, max_iter=30, seed=5, chaos_steps=2)
    pairs = [(b, m) for b, m in zip(rec.batches, _best_before_each_batch(rec.batches))
             if len(b) == 2]
    assert len(pairs) > 30
    for b, m in pairs:
        np.testing.assert_allclose(b.mean(axis=0), m, rtol=0.0, atol=1e-12)
        assert not np.array_equal(b[0], b[1])


@pytest.mark.parametrize('stall_sigma, grows', [(1.0, True), (1e-12, False)])
def test_a_converged_local_search_hands_its_rounds_to_coordinate_moves(stall_sigma, grows):
    # stall_sigma = 1 counts the local search as converged from the start (sigma <= 0.5), 1e-12
    # (sigma's floor) never. Swarm batches have 13 rows, local rounds 2, coordinate searches 5
    # plus, when stalled, the evaluations of all but 2 local rounds.
    rec = Recorder()
    minimize(rec, LOWER, UPPER, max_iter=40, seed=1, stall_sigma=stall_sigma)
    best = _best_before_each_batch(rec.batches)
    coord = [(b, m) for b, m in zip(rec.batches, best) if len(b) not in (2, 13)]
    sizes = {len(b) for b, _ in coord}
    assert (max(sizes) > 5) == grows and min(sizes) >= 5
    for b, m in coord:
        # Each coordinate move changes at most one variable of the best point known.
        assert np.all(np.sum(b != m, axis=1) <= 1)


@pytest.mark.parametrize('budget', [100, 257])
def test_budget_is_exact_with_a_stalled_local_search(budget):
    rec = Recorder()
    res = minimize(rec, LOWER, UPPER, max_iter=10 ** 4, max_evals=budget, seed=0,
                   stall_sigma=1.0)
    assert rec.rows == res.nfev == budget
    assert res.fun == pytest.approx(sphere(np.concatenate(rec.batches)).min(), abs=0.0)


def test_default_acpso_leaves_a_rastrigin_local_minimum_that_plain_chaos_search_keeps():
    # Shifted 3-D Rastrigin (as in bench/optimisers_synthetic.py): with the stall rule the
    # default reaches the global basin (f < 1e-3, the nearest local minimum is 0.995) on this
    # seed, and without it (stall_sigma at sigma's floor) the same seed stays at 0.995.
    shift = np.array([1.2, -2.3, 3.1])

    def rastrigin(x):
        y = x - shift
        return 30.0 + np.sum(y ** 2 - 10.0 * np.cos(2.0 * np.pi * y), axis=1)
    kw = dict(max_iter=10 ** 6, max_evals=1500)
    hits = [minimize(rastrigin, [-5.12] * 3, [5.12] * 3, seed=s, **kw).fun < 1e-3
            for s in range(1000, 1020)]
    misses = [minimize(rastrigin, [-5.12] * 3, [5.12] * 3, seed=s, stall_sigma=1e-12,
                       **kw).fun < 1e-3 for s in range(1000, 1020)]
    assert sum(hits) >= 19 and sum(misses) <= 17


def test_default_acpso_refined_point_becomes_a_personal_best(monkeypatch):
    # Step 3 of the default: the point the chaos search refined, m, becomes the personal best
    # of the particle holding the global best, so the next move (eq. 14's social term) is drawn
    # to it. Checked after every iteration of a run through minimize(); the local search must
    # have moved m away from every swarm position in most iterations, or this checks nothing.
    seen = []

    class Checked(optimize._ACPSO):
        def iterate(self, k):
            super().iterate(k)
            assert self.fm == self.budget.best_f          # m is the best point evaluated
            assert self.pbest_f[self.g] == self.fm and self.gbest_f == self.fm
            np.testing.assert_array_equal(self.pbest_x[self.g], self.m)
            np.testing.assert_array_equal(self.gbest_x, self.m)
            seen.append(not np.any(np.all(self.x == self.m, axis=1)))

    monkeypatch.setitem(optimize._CLASSES, 'acpso', Checked)
    res = minimize(sphere, LOWER, UPPER, max_iter=20, seed=3)
    assert len(seen) == 20 and np.mean(seen) > 0.5
    assert res.fun < 1e-4


def test_settle_holds_a_flat_coordinate_and_reports_a_wall():
    # F = 1 + (x0 - 0.3)^2 + 1e-6 x1 + (x2 - 5)^2 on [-1, 1]^3: x1 barely matters (1e-6 per
    # unit against F(0) = 26.09: below the 1e-3 tolerance), x2 wants to leave the box
    lo, hi = -np.ones(3), np.ones(3)
    calls = []

    def f(X):
        calls.append(len(X))
        return 1.0 + (X[:, 0] - 0.3) ** 2 + 1e-6 * X[:, 1] + (X[:, 2] - 5.0) ** 2

    x = np.array([0.3, 0.77, 1.0])
    got = settle(f, x, lo, hi, np.zeros(3), tolerance=1e-3, step=0.05)
    assert got.nfev == sum(calls) == 3 * 3 + 2 + 1
    assert got.held.tolist() == [False, True, False]
    assert got.x.tolist() == [0.3, 0.0, 1.0]
    assert got.on_bound == ['', '', 'upper']
    f0 = f(np.zeros((1, 3)))[0]
    # the largest change is at the reference probe: x0 0.3 away (0.09), x2 1 away (25 - 16)
    assert got.sensitivity[0] == pytest.approx(0.09 / f0, rel=1e-9)
    assert got.sensitivity[1] == pytest.approx(0.77e-6 / f0, rel=1e-6)
    assert got.sensitivity[2] == pytest.approx(9.0 / f0, rel=1e-9)   # at the reference x2 = 0
    assert got.fun == pytest.approx(f(got.x[None])[0]) and got.fun_before == f(x[None])[0]
    # nothing flat, nothing on a wall: the optimum is returned as found
    inner = settle(lambda X: ((X - 0.5) ** 2).sum(1), np.full(3, 0.5), lo, hi, np.zeros(3),
                   tolerance=1e-3)
    assert not inner.held.any() and inner.on_bound == ['', '', '']
    assert inner.x.tolist() == [0.5] * 3
    # an infeasible probe makes its coordinate sensitive, never held
    wall = settle(lambda X: np.where(X[:, 0] > 0.55, np.inf, 1.0), np.full(3, 0.5), lo, hi,
                  np.zeros(3), tolerance=1e-3)
    assert wall.held.tolist() == [False, True, True] and wall.sensitivity[0] == np.inf


def test_a_result_no_better_than_the_configured_values_is_not_taken():
    # F = |x - 0.9|^2 on [-1, 1]^2 with the configured values at 0.8 (F = 0.02): a search that
    # ended at 0 (F = 1.62, on no bound) is replaced by the configured values; one that ended
    # nearer is kept as it is
    lo, hi, ref = -np.ones(2), np.ones(2), np.full(2, 0.8)

    def f(X):
        return ((X - 0.9) ** 2).sum(1)

    f_ref = f(ref[None])[0]
    worse = settle(f, np.array([0.0, 1.0]), lo, hi, ref, tolerance=1e-3)
    assert worse.on_bound == ['', 'upper']
    got, kept = keep_if_not_better(worse, ref, f_ref)
    assert kept and got.x.tolist() == [0.8, 0.8] and got.fun == f_ref
    assert got.on_bound == ['', ''] and got.fun_before == worse.fun_before
    better = settle(f, np.array([0.9, 0.9]), lo, hi, ref, tolerance=1e-3)
    same, kept = keep_if_not_better(better, ref, f_ref)
    assert not kept and same is better
    # a tie keeps the configured values (nothing to gain from a change)
    assert keep_if_not_better(settle(f, ref.copy(), lo, hi, ref, 1e-3), ref, f_ref)[1]


def test_best_at_reads_a_run_at_equal_evaluations():
    # experiments.best_at: the best value a run had within a number of evaluations, from its
    # per-iteration history and the evaluations counted by the callback
    from washout_ros.experiments import best_at

    class Run:
        history_best = np.array([5.0, 4.0, 4.0, 1.0])
        evals = np.array([30, 60, 95, 130])

    assert best_at(Run, 29) == np.inf
    assert best_at(Run, 30) == 5.0 and best_at(Run, 94) == 4.0 and best_at(Run, 130) == 1.0


def test_coordinates_flat_alone_but_not_together_are_held_one_at_a_time():
    # F = (x2 - 0.3)^2, infeasible (1e6) where x0 and x1 are both below 0.5 and x2 above 0.2:
    # at the optimum (0.9, 0.9, 0.3) each of x0, x1 is flat alone (moving it to the reference
    # 0 leaves the other above 0.5), but holding both at 0 breaks the constraint. One is held,
    # the other kept, and the result keeps the optimum's value (the reference, (0, 0, 0), is
    # feasible: F 0.09)
    lo, hi, ref = np.zeros(3), np.ones(3), np.zeros(3)

    def f(X):
        broken = (X[:, 0] < 0.5) & (X[:, 1] < 0.5) & (X[:, 2] > 0.2)
        return np.where(broken, 1e6, (X[:, 2] - 0.3) ** 2)

    got = settle(f, np.array([0.9, 0.9, 0.3]), lo, hi, ref, tolerance=1e-3)
    assert got.held.tolist() in ([True, False, False], [False, True, False])
    assert got.fun == 0.0 and got.fun_before == 0.0
    assert sorted(got.x[:2].tolist()) == [0.0, 0.9] and got.x[2] == 0.3
    assert got.nfev == 3 * 3 + 2 + 1 + 2
