"""What the occupants feel on realistic manoeuvres, against a platform standing still.

For every scenario (the tuning set ``fig6`` + ``scenarios.REALISTIC``, and the held-out
``scenarios.HELD_OUT``, which no tuning sees), with the one-occupant cabin
(``config/washout.yaml``) and the SPAAG cabin (``config/spaag.yaml``), per occupant, for:

``still``
    the platform standing still at neutral (the baseline every ratio is relative to);
``paper``
    the paper's classical washout as printed: gravity in the linear form, the platform rotating
    about its own centre (step 5), the tilt fed with the translation gain and only rate-limited,
    with the classical tuning this package shipped before (``CLASSICAL``);
``default``
    the shipped default (``config/*.yaml``): the complete classical washout, tuned by
    ``bench/tune_default.py`` on the tuning set only;
``mpc``
    the model predictive cueing (``method: mpc``, the config's ``mpc.*``) with the live
    prediction: the present motion held over the horizon (:mod:`washout_ros.core.mpc`);
``mpc_prev``
    the same MPC seeing the manoeuvre's future (``washout_replay --method mpc --preview``);
``optimal``
    the bound: one optimisation over the whole manoeuvre with the MPC's cost, thresholds and
    limits (``washout_replay --method optimal``, :class:`~washout_ros.core.mpc.OptimalCueing`).
    The column ``x bound`` is each method's specific-force MSE over the bound's.

Columns: specific-force MSE, (m/s^2)^2, and its ratio to standing still; specific-force
correlation; angular-velocity MSE, (rad/s)^2, and correlation; delay of the specific force (lag
of the best cross-covariance, ms, negative when the simulator leads); false-cue share of the
specific force (%); share of samples the limits cut (%); mean actuator usage (m).

A second table compares the two readings of step 5 at washout positions away from the platform
centre (the crew heads of the SPAAG): the cabin moving about the washout point (default) and
the platform rotating about its own centre (``pivot_mode: paper``).

The tilt-rate column (deg/s) is the tilt coordination's, for every method
(:func:`~washout_ros.core.tuning.tilt_rate`): for the classical filter the rate of its
tilt-coordination channel; for the MPC and the bound, which have no separate channel, the rate
of their own roll and pitch beyond the vehicle rotation they render (the part below the
frequency split; the classical part above it is a rotation cue, as the classical filter's
rotational channel is). The ``excess`` column is the whole platform's, also for every method:
how far its roll and pitch rates leave the vehicle's
(:func:`~washout_ros.core.tuning.rotation_excess`), which also counts a rotational washout's
return.

Ends with one line of name=value pairs: ``worst_ratio_to_static`` (the master occupant, worst
over the realistic manoeuvres, held-out included, single and SPAAG), ``max_limited_share``,
``max_tilt_rate_deg_s``, ``lane_change_driver_corr`` and the held-out worst ratio apart; then
for the MPC, worst over the same cases of its MSE over the classical default's:
``mpc_ratio_to_classical``, ``mpc_preview_ratio_to_classical``, the worst angular-velocity MSE
ratio to the default (``mpc_w_ratio_to_classical``), ``lane_change_mpc_corr``,
``mpc_max_limited_share``, ``mpc_max_tilt_rate_deg_s``, and the bound's worst ratio to
standing still and largest limited share (``optimal_*``); last the whole platform's rotation
beyond the vehicle's, the classical default's (``max_rotation_excess_deg_s``) and the live and
preview MPC's (``mpc_max_rotation_excess_deg_s``).
Run: ``python bench/cueing_quality.py`` from the package root (about four minutes).
"""

import dataclasses
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from washout_ros.core.chain import load_config, simulate  # noqa: E402
from washout_ros.core.scenarios import HELD_OUT, make_scenario, REALISTIC  # noqa: E402
from washout_ros.core.tuning import rotation_excess, tilt_rate  # noqa: E402
from washout_ros.core.washout import WashoutParameters  # noqa: E402

TUNING = ('fig6',) + REALISTIC
CONFIGS = (('single', 'config/washout.yaml', 'driver'), ('spaag', 'config/spaag.yaml', 'driver'))

#: The classical tuning this package shipped before the default was tuned (Reid & Nahon in
#: critically damped form), with the paper's structure.
CLASSICAL = dict(translation_scale=[0.6, 0.6, 0.6], translation_cutoff_rad_s=[2.5, 2.5, 4.0],
                 translation_damping_ratio=[1.0, 1.0, 1.0],
                 translation_break_rad_s=[0.25, 0.25, 0.4], tilt_cutoff_rad_s=[2.0, 2.0],
                 tilt_damping_ratio=[1.0, 1.0], tilt_max_angle_rad=[0.2618, 0.2618],
                 tilt_max_rate_rad_s=[0.05236, 0.05236], tilt_scale=[0.6, 0.6],
                 tilt_max_acceleration_rad_s2=[1e6, 1e6], rotation_scale=[0.6, 0.6, 0.6],
                 rotation_cutoff_rad_s=[1.0, 1.0, 1.0], rotation_damping_ratio=[1.0, 1.0, 1.0],
                 translation_limit=[0.0, 0.0, 0.0], rotation_limit=[0.0, 0.0, 0.0],
                 gravity_mode='paper', pivot_mode='paper')


def variants(config):
    paper = WashoutParameters(**CLASSICAL, gravity_m_s2=config.washout.gravity_m_s2,
                              angular_acceleration_cutoff_hz=(
                                  config.washout.angular_acceleration_cutoff_hz))
    return (('paper', dataclasses.replace(config, washout=paper), {}), ('default', config, {}),
            ('mpc', config, {'method': 'mpc'}),
            ('mpc_prev', config, {'method': 'mpc', 'preview': True}),
            ('optimal', config, {'method': 'optimal'}))


#: Methods without a separate tilt channel (:func:`~washout_ros.core.tuning.tilt_rate`)
_NO_TILT_CHANNEL = ('mpc', 'mpc_prev', 'optimal')


def row(res, name, mpc, angular_velocity):
    fid = res.fidelity[name]
    tilt = tilt_rate(res, 'mpc' if mpc else 'classical')
    return {'mse_f': fid.mse_specific_force, 'still_f': fid.still_mse_specific_force,
            'ratio_f': fid.ratio_specific_force, 'corr_f': fid.correlation_specific_force,
            'mse_w': fid.mse_angular_velocity, 'still_w': fid.still_mse_angular_velocity,
            'corr_w': fid.correlation_angular_velocity,
            'delay_ms': 1e3 * fid.delay_specific_force_s,
            'false': 100 * fid.false_cue_share_specific_force,
            'limited': 100 * res.limited_share, 'usage': res.mean_actuator_usage_m,
            'tilt_deg_s': float(np.degrees(tilt)),
            'excess_deg_s': float(np.degrees(rotation_excess(res, angular_velocity)))}


def main():
    header = (f'{"scenario":20s} {"cabin":6s} {"occupant":10s} {"method":8s} {"MSE f":>8s} '
              f'{"ratio":>6s} {"corr f":>7s} {"MSE w":>9s} {"corr w":>7s} {"delay":>7s} '
              f'{"false":>6s} {"limit":>6s} {"usage":>7s} {"tilt":>5s} {"excess":>6s} '
              f'{"x bound":>7s}')
    print('Perceived specific force / angular velocity, vehicle vs simulator; ratio = MSE over '
          'the platform standing still\n' + header)
    worst = {'tuning': 0.0, 'held_out': 0.0}
    worst_paper = 0.0
    max_limited = 0.0
    max_tilt = 0.0
    max_excess = 0.0
    lane_corr = float('nan')
    mpc = {'mpc': 0.0, 'mpc_prev': 0.0, 'w': 0.0, 'limited': 0.0, 'tilt': 0.0, 'excess': 0.0,
           'corr': float('nan'), 'bound': 0.0, 'bound_limited': 0.0}
    for group, names in (('tuning', TUNING), ('held_out', HELD_OUT)):
        print(f'-- {group.replace("_", "-")} --')
        for scen in names:
            s = make_scenario(scen, 100.0)
            for cabin, path, master in CONFIGS:
                config = load_config(os.path.join(ROOT, path))
                results = [(label, simulate(c, s.t, s.specific_force, s.angular_velocity,
                                            **kw)) for label, c, kw in variants(config)]
                for occ in config.occupants:
                    first = row(results[0][1], occ.name, False, s.angular_velocity)
                    print(f'{scen:20s} {cabin:6s} {occ.name:10s} {"still":8s} '
                          f'{first["still_f"]:8.4f} {1.0:6.3f} {0.0:7.3f} '
                          f'{first["still_w"]:9.2e} {0.0:7.3f} {"":>7s} {0.0:6.1f} {0.0:6.1f} '
                          f'{0.0:7.4f}')
                    by_label = {label: row(res, occ.name, label in _NO_TILT_CHANNEL,
                                           s.angular_velocity) for label, res in results}
                    bound = by_label['optimal']['mse_f']
                    for label, res in results:
                        r = by_label[label]
                        flag = '  WORSE THAN STILL' if r['ratio_f'] > 1.0 else ''
                        print(f'{scen:20s} {cabin:6s} {occ.name:10s} {label:8s} '
                              f'{r["mse_f"]:8.4f} {r["ratio_f"]:6.3f} {r["corr_f"]:7.3f} '
                              f'{r["mse_w"]:9.2e} {r["corr_w"]:7.3f} {r["delay_ms"]:7.0f} '
                              f'{r["false"]:6.1f} {r["limited"]:6.1f} {r["usage"]:7.4f} '
                              f'{r["tilt_deg_s"]:5.1f} {r["excess_deg_s"]:6.1f} '
                              f'{r["mse_f"] / bound:7.1f}{flag}')
                        if occ.name != master or scen == 'fig6':
                            continue
                        if label == 'default':
                            worst[group] = max(worst[group], r['ratio_f'])
                            max_limited = max(max_limited, r['limited'] / 100)
                            max_tilt = max(max_tilt, r['tilt_deg_s'])
                            max_excess = max(max_excess, r['excess_deg_s'])
                            if scen == 'lane_change' and cabin == 'single':
                                lane_corr = r['corr_f']
                        elif label == 'paper':
                            worst_paper = max(worst_paper, r['ratio_f'])
                        elif label == 'optimal':
                            mpc['bound_limited'] = max(mpc['bound_limited'], r['limited'] / 100)
                            mpc['bound'] = max(mpc['bound'], r['ratio_f'])
                        else:
                            d = by_label['default']
                            mpc[label] = max(mpc[label], r['mse_f'] / d['mse_f'])
                            if label == 'mpc':
                                mpc['w'] = max(mpc['w'], r['mse_w'] / d['mse_w'])
                                if scen == 'lane_change' and cabin == 'single':
                                    mpc['corr'] = r['corr_f']
                            mpc['limited'] = max(mpc['limited'], r['limited'] / 100)
                            mpc['tilt'] = max(mpc['tilt'], r['tilt_deg_s'])
                            mpc['excess'] = max(mpc['excess'], r['excess_deg_s'])
    pivot_table()
    print(f'worst_ratio_to_static={max(worst.values()):.3f} '
          f'heldout_worst_ratio_to_static={worst["held_out"]:.3f} '
          f'tuning_worst_ratio_to_static={worst["tuning"]:.3f} '
          f'paper_worst_ratio_to_static={worst_paper:.3f} max_limited_share={max_limited:.4f} '
          f'max_tilt_rate_deg_s={max_tilt:.2f} lane_change_driver_corr={lane_corr:.3f} '
          f'mpc_ratio_to_classical={mpc["mpc"]:.3f} '
          f'mpc_preview_ratio_to_classical={mpc["mpc_prev"]:.3f} '
          f'mpc_w_ratio_to_classical={mpc["w"]:.3f} lane_change_mpc_corr={mpc["corr"]:.3f} '
          f'mpc_max_limited_share={mpc["limited"]:.4f} '
          f'mpc_max_tilt_rate_deg_s={mpc["tilt"]:.2f} '
          f'optimal_worst_ratio_to_static={mpc["bound"]:.3f} '
          f'optimal_max_limited_share={mpc["bound_limited"]:.4f} '
          f'max_rotation_excess_deg_s={max_excess:.2f} '
          f'mpc_max_rotation_excess_deg_s={mpc["excess"]:.2f}')
    return 0


def pivot_table():
    config = load_config(os.path.join(ROOT, 'config/spaag.yaml'))
    print('\nStep 5, two readings: SPAAG crew specific-force MSE ratio to standing still with the '
          'washout position at each head (hull_rocking, lane_change)')
    print(f'{"scenario":14s} {"r_w at":10s} {"pivot":14s} '
          + ' '.join(f'{o.name:>10s}' for o in config.occupants))
    for scen in ('hull_rocking', 'lane_change'):
        s = make_scenario(scen, 100.0)
        for at in config.occupants:
            r_w = config.platform_centre_m + at.head_position_m
            for pivot in ('washout_point', 'paper'):
                c = dataclasses.replace(config, washout=config.washout.replace(pivot_mode=pivot))
                res = simulate(c, s.t, s.specific_force, s.angular_velocity, r_w)
                print(f'{scen:14s} {at.name:10s} {pivot:14s} '
                      + ' '.join(f'{res.fidelity[o.name].ratio_specific_force:10.3f}'
                                 for o in config.occupants))


if __name__ == '__main__':
    sys.exit(main())
