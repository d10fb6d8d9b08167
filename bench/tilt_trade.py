"""The classical default's lateral tilt gain: sustained against fast manoeuvres.

For each lateral tilt gain (``tilt.scale[1]``; everything else as shipped) and both cabins
(``config/washout.yaml``, ``config/spaag.yaml``, the driver), the specific-force MSE ratio to a
platform standing still (:func:`~washout_ros.core.chain.simulate`) on the bundled realistic
manoeuvres, the held-out ones and three corpus bags of each kind (seeds 0-2). Prints the lane
change and the four worst cases per gain, and ends with one ``name=value`` line. It shows why no
single classical default reaches 0.5 on every manoeuvre here (README, "Not reached"): a
sustained curve is cued by the tilt alone, at about ``(1 - k)^2``, and the tilt, held to its
perception threshold in rate, arrives late in the faster manoeuvres.

    python bench/tilt_trade.py [--gains 0.1556 0.22 0.3]   (about a minute a gain)
"""

import argparse
import dataclasses

from washout_ros.core import scenarios as sc
from washout_ros.core.chain import load_config, simulate


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--gains', type=float, nargs='+', default=[0.1556, 0.22, 0.3])
    a = ap.parse_args()
    configs = {'single': load_config('config/washout.yaml'),
               'spaag': load_config('config/spaag.yaml')}
    cases = ([sc.make_scenario(n) for n in sc.REALISTIC + sc.HELD_OUT]
             + [sc.corpus_scenario(k, s) for k in sc.CORPUS_KINDS for s in range(3)])
    summary = []
    for k in a.gains:
        rows = []
        for cabin, config in configs.items():
            tilt = config.washout.tilt_scale.copy()
            tilt[1] = k
            tuned = dataclasses.replace(
                config, washout=dataclasses.replace(config.washout, tilt_scale=tilt))
            for s in cases:
                r = simulate(tuned, s.t, s.specific_force, s.angular_velocity)
                fid = next(iter(r.fidelity.values()))
                rows.append((fid.ratio_specific_force, s.name, cabin, r.limited_share))
        rows.sort(reverse=True)
        lane = max(v for v, name, _, _ in rows if name == 'lane_change')
        worst = ', '.join(f'{name} ({cabin}) {v:.3f}' for v, name, cabin, _ in rows[:4])
        print(f'tilt.scale[1] = {k:g}: lane_change {lane:.3f}; worst {worst}; limits cut at '
              f'most {100 * max(r[3] for r in rows):.1f} %')
        summary.append(f'k{k:g}_lane_change={lane:.3f} k{k:g}_worst={rows[0][0]:.3f}')
    print('tilt_trade ' + ' '.join(summary))


if __name__ == '__main__':
    main()
