"""Eq. 9 written out from ``simulate()`` outputs only: the independent check of the fitness
(``test_fitness.py``) and of co-tuning (``test_tuning.py``)."""

import numpy as np

from washout_ros.core.chain import simulate
from washout_ros.core.platform import leg_lengths


def by_hand(config, traj, x, name, m=0.01, tuned_config=None):
    """Eq. 9 (with ``2 - r``) of washout position ``x`` under ``tuned_config`` (default
    ``config``), every term against ``config`` at the common position (the platform centre)."""
    def figures(c, r):
        res = simulate(c, *traj, r)
        fid = res.fidelity[name]
        lengths = leg_lengths(c.platform, res.commanded_pose)
        half = 0.5 * (c.platform.max_length_m - c.platform.min_length_m)
        s = np.concatenate([lengths.min(0) - c.platform.min_length_m,
                            c.platform.max_length_m - lengths.max(0)]) / half
        return (np.mean(np.abs(res.lengths_m - c.platform.neutral_lengths_m).sum(1)),
                fid.mse_specific_force, fid.correlation_specific_force, s)

    u0, f0, r0, _ = figures(config, config.platform_centre_m)
    u, f, r, s = figures(tuned_config or config, x)
    assert np.all(s > 0.0)
    return u / u0 + (2.0 - r) / (2.0 - r0) + f / f0 + m * np.sum(1.0 / s - 1.0)
