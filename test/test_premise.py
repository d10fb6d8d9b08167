"""Who sits at the washout position: the lever-arm law of the chain, and the paper's premise.

With the washout position ``W`` as the cabin's motion reference point (core/washout.py), an
occupant at ``X`` in a vehicle rotating with angular acceleration ``dw`` feels, to first order at
one frequency, the specific-force error

    e_X(W) = (1 - T) f_X + (T - R) (dw x (X - W)) + (tilt and gravity terms)

where ``T`` is the translational channel's response (scale times high-pass) and ``R`` the
rotational channel's (scale times high-pass of the rate, differentiated twice). The occupant at
``W`` gets the translational rendering of their own motion and no channel-mismatch term; an
occupant elsewhere adds the mismatch ``(T - R) dw x (X - W)``. Whether that makes the occupant at
``W`` the best reproduced depends on the tuning: for a pure rotation the best ``W`` for ``X`` is
``X (1 - R) / (T - R)``, which is ``X`` only when the translational channel is transparent
(``T = 1``) and the rotation centre when the rotational channel is (``R = 1``).

The first test checks the whole chain against that law, built here from the transfer functions
with ``scipy.signal.freqs`` (not the package's state-space code); the second checks the premise
where the law says it holds, in the three-occupant simulator and a scenario with rotation.
"""

from dataclasses import replace

import numpy as np
import pytest
import scipy.signal

from washout_ros.core.chain import load_config, simulate
from washout_ros.core.config import default_config_path
from washout_ros.core.scenarios import make_scenario
from washout_ros.core.washout import WashoutParameters

G = 9.80665


@pytest.fixture(scope='module')
def spaag():
    # the law and the premise are tested on the classical tuning (WashoutParameters()): the
    # shipped default's soft input limits make the chain non-linear
    return replace(load_config(default_config_path('spaag.yaml')), washout=WashoutParameters())


def _heads(cfg):
    return {o.name: cfg.platform_centre_m + o.head_position_m for o in cfg.occupants}


def _freq(num, den, w):
    return scipy.signal.freqs(num, den, [w])[1][0]


def _predicted_error(p, w0, omega, x, r_w):
    """Phasor of vehicle minus simulator head specific force at ``x`` (vehicle frame, from CG),
    for the vehicle angular-velocity phasor ``omega`` at ``w0`` rad/s, gravity-only specific
    force at the CG and the washout position ``r_w``; small-angle, linear (no limits)."""
    s = 1j * w0
    tau = 1.0 / (2 * np.pi * p.angular_acceleration_cutoff_hz)
    d1 = _freq([1.0], [tau, 1.0], w0)             # the washout's angular acceleration / true
    d2 = d1 * d1                                   # either side's head specific force / true
    trans = np.array([p.translation_scale[i] * _freq(
        [1.0, 0.0, 0.0, 0.0],
        np.polymul([1.0, 2 * p.translation_damping_ratio[i] * p.translation_cutoff_rad_s[i],
                    p.translation_cutoff_rad_s[i] ** 2], [1.0, p.translation_break_rad_s[i]]),
        w0) for i in range(3)])
    tilt = np.array([p.tilt_scale[i] * _freq(
        [p.tilt_cutoff_rad_s[i] ** 2],
        [1.0, 2 * p.tilt_damping_ratio[i] * p.tilt_cutoff_rad_s[i], p.tilt_cutoff_rad_s[i] ** 2],
        w0) for i in range(2)])
    angle = np.array([p.rotation_scale[i] * _freq(
        [1.0, 0.0],
        [1.0, 2 * p.rotation_damping_ratio[i] * p.rotation_cutoff_rad_s[i],
         p.rotation_cutoff_rad_s[i] ** 2], w0) for i in range(3)])
    dw = s * omega
    # the vehicle side carries the simulator side's lag (perception module doc)
    f_x = d2 * np.cross(dw, x)
    f_w = d1 * np.cross(dw, r_w)
    # platform angles: high-passed rotation plus tilt coordination (roll = f_y/g, pitch = -f_x/g)
    theta = angle * omega + np.array([tilt[1] * f_w[1] / G, -tilt[0] * f_w[0] / G, 0.0])
    # Reid & Nahon: the translational channel takes the force in the cabin's attitude,
    # R f = f + theta x [0, 0, g] to first order
    u = f_w + (G * np.array([theta[1], -theta[0], 0.0]) if p.gravity_mode == 'reid_nahon'
               else 0.0)
    # the platform moves W by the translational channel and rotates the cabin about W
    head_acc = d2 * (trans * u + s * s * np.cross(theta, x - r_w))
    f_sim = head_acc + d2 * G * np.array([-theta[1], theta[0], 0.0])
    return f_x - f_sim, f_x


def _oscillation(axis, amplitude, w0, duration_s=80.0, rate_hz=100.0):
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    w = np.zeros((t.size, 3))
    w[:, axis] = amplitude * np.sin(w0 * t)
    f = np.zeros((t.size, 3))
    f[:, 2] = G
    omega = np.zeros(3, dtype=complex)
    omega[axis] = -1j * amplitude          # a sin(w0 t) = Re(-j a exp(j w0 t))
    return t, f, w, omega


def _phasors(t, x, w0, settle_s=40.0):
    # least squares on the fundamental, with DC and the second harmonic (centripetal terms)
    k = t >= settle_s
    tk = t[k]
    basis = np.column_stack([np.cos(w0 * tk), np.sin(w0 * tk), np.ones(tk.size),
                             np.cos(2 * w0 * tk), np.sin(2 * w0 * tk)])
    c = np.linalg.lstsq(basis, x[k], rcond=None)[0]
    return c[0] - 1j * c[1]


def _linear(cfg, gravity_mode):
    # the law is first order: keep the tilt's acceleration limit out of reach
    return replace(cfg, washout=cfg.washout.replace(
        gravity_mode=gravity_mode, tilt_max_acceleration_rad_s2=np.array([1e3, 1e3])))


@pytest.mark.parametrize('gravity_mode', ['reid_nahon', 'paper'])
@pytest.mark.parametrize('axis', [0, 1, 2], ids=['roll', 'pitch', 'yaw'])
def test_chain_follows_the_lever_arm_law(spaag, axis, gravity_mode):
    spaag = _linear(spaag, gravity_mode)
    w0, amplitude = np.pi, 0.05              # 0.5 Hz, small: no limit, no tilt-rate limit
    t, f, w, omega = _oscillation(axis, amplitude, w0)
    heads = _heads(spaag)
    positions = dict(heads, centre=spaag.platform_centre_m, cg=np.zeros(3),
                     outside=np.array([-1.0, 0.8, 1.4]))
    p = spaag.washout
    for where, r_w in positions.items():
        r = simulate(spaag, t, f, w, r_w)
        assert r.limited_fraction == 0.0
        rate = np.abs(np.diff(r.washout.tilt, axis=0)) * 100.0
        assert np.all(rate < 0.9 * p.tilt_max_rate_rad_s[::-1]), 'tilt rate limit engaged'
        acc = np.abs(np.diff(r.washout.tilt, 2, axis=0)) * 1e4
        assert np.all(acc < 0.9 * p.tilt_max_acceleration_rad_s2[::-1]), 'tilt acc limit'

        for name, x in heads.items():
            vehicle_f, _, simulator_f, _ = r.head[name]
            measured = _phasors(t, vehicle_f - simulator_f, w0)
            predicted, f_x = _predicted_error(p, w0, omega, x, r_w)
            scale = max(np.linalg.norm(f_x), amplitude * w0 * 0.5)
            assert np.linalg.norm(measured - predicted) < 2e-3 * scale, (where, name)


def test_default_tuning_reproduces_a_yaw_cue_best_about_the_rotation_centre(spaag):
    # The law's consequence for the default tuning (rotational channel closer to 1 than the
    # translational at 0.5 Hz): the driver, 2.3 m off the yaw axis, is reproduced better with
    # the washout position on the axis than at the driver's own head.
    spaag = _linear(spaag, 'reid_nahon')
    w0 = np.pi
    t, f, w, omega = _oscillation(2, 0.05, w0)
    x = _heads(spaag)['driver']
    p = spaag.washout
    err = {}
    for where, r_w in (('head', x), ('cg', np.zeros(3))):
        r = simulate(spaag, t, f, w, r_w)
        vehicle_f, _, simulator_f, _ = r.head['driver']
        err[where] = np.linalg.norm(_phasors(t, vehicle_f - simulator_f, w0))
        assert err[where] == pytest.approx(
            np.linalg.norm(_predicted_error(p, w0, omega, x, r_w)[0]), rel=2e-3)
    assert err['cg'] < 0.7 * err['head']


def test_occupant_at_the_washout_position_is_reproduced_best_when_translation_carries_the_cue(
        spaag):
    # The paper's premise (section 2.2) holds where the law says it does: a translational
    # channel that passes the rocking band (unit scale, high-pass well below 1 Hz) and the
    # default rotational channel. Then each occupant is reproduced best with W at their own
    # head, and with W there they are the best reproduced of the crew.
    p = replace(spaag.washout, translation_scale=np.array([1.0, 1.0, 1.0]),
                translation_cutoff_rad_s=np.array([0.3, 0.3, 0.3]),
                translation_break_rad_s=np.array([0.05, 0.05, 0.05]))
    cfg = replace(spaag, washout=p)
    sc = make_scenario('hull_rocking', 100.0, 40.0)
    t, f, w = sc.t, sc.specific_force, sc.angular_velocity
    heads = _heads(cfg)
    places = dict(heads, centre=cfg.platform_centre_m)
    mse = {}
    for where, r_w in places.items():
        r = simulate(cfg, t, f, w, r_w)
        assert r.limited_fraction == 0.0
        mse[where] = {n: r.fidelity[n].mse_specific_force for n in heads}
    for name in heads:
        own = mse[name][name]
        others = {where: m[name] for where, m in mse.items() if where != name}
        assert own < 0.8 * min(others.values()), (name, own, others)
        crew = {n: v for n, v in mse[name].items() if n != name}
        assert own < 0.8 * min(crew.values()), (name, own, crew)
