"""Who is reproduced best: each SPAAG crew member's specific-force MSE per washout position.

Input: the ``hull_rocking`` scenario (roll, pitch and yaw oscillations at 0.8-1.3 Hz, 40 s at
100 Hz) and ``config/spaag.yaml``. For two tunings, the default and one whose translational
channel passes the rocking band (scale 1, high-pass at 0.3 rad/s, break at 0.05 rad/s), it puts
the washout position at each crew member's head and at the platform centre, runs the whole
chain (``simulate``) and prints the perceived specific-force MSE of every crew member, (m/s^2)^2,
with the fraction of samples the actuator limits cut. See README, "Who sits at the washout
position", for the law these figures illustrate.

Run: ``python bench/premise.py`` (a few seconds). This is a measurement, not a test; the tests
are in ``test/test_premise.py``.
"""

import argparse
from dataclasses import replace
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from washout_ros.core.chain import load_config, simulate  # noqa: E402
from washout_ros.core.config import default_config_path  # noqa: E402
from washout_ros.core.scenarios import make_scenario  # noqa: E402


def transparent_translation(config):
    """``config`` with a translational channel that passes the hull-rocking band."""
    return replace(config, washout=replace(
        config.washout, translation_scale=np.ones(3),
        translation_cutoff_rad_s=np.full(3, 0.3), translation_break_rad_s=np.full(3, 0.05)))


def table(config, scenario):
    """``{place: ({occupant: mse}, limited_fraction)}`` for r_w at each head and the centre."""
    places = {o.name: config.platform_centre_m + o.head_position_m for o in config.occupants}
    places['platform centre'] = config.platform_centre_m
    out = {}
    for place, r_w in places.items():
        r = simulate(config, scenario.t, scenario.specific_force, scenario.angular_velocity,
                     r_w)
        out[place] = ({n: r.fidelity[n].mse_specific_force for n in r.fidelity},
                      r.limited_fraction)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration-s', type=float, default=40.0)
    parser.add_argument('--rate-hz', type=float, default=100.0)
    args = parser.parse_args(argv)
    spaag = load_config(default_config_path('spaag.yaml'))
    scenario = make_scenario('hull_rocking', args.rate_hz, args.duration_s)
    summary = []
    for label, config in (('transparent_translation', transparent_translation(spaag)),
                          ('default', spaag)):
        rows = table(config, scenario)
        names = list(next(iter(rows.values()))[0])
        print(f'# {label}: MSE of perceived specific force, (m/s^2)^2')
        print(f'{"washout position at":20s}' + ''.join(f'{n:>12s}' for n in names)
              + f'{"limited":>10s}')
        for place, (mse, limited) in rows.items():
            print(f'{place:20s}' + ''.join(f'{mse[n]:12.4f}' for n in names)
                  + f'{limited:10.3f}')
        own_best = sum(min(rows, key=lambda p: rows[p][0][n]) == n for n in names)
        summary.append(f'{label}_own_position_best={own_best}/{len(names)}')
        print()
    print(' '.join(summary))
    return 0


if __name__ == '__main__':
    sys.exit(main())
