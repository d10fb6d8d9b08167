"""The whole cueing chain over arrays: one call from vehicle motion to fidelity.

:func:`simulate` runs, for one washout position, the paper's steps 2-6 (section 3.2): the
transfer to the washout position and the classical washout (:mod:`~washout_ros.core.washout`),
the actuator limits (:class:`~washout_ros.core.platform.PoseLimiter`), each occupant's perceived
motion in the vehicle and in the simulator (:mod:`~washout_ros.core.perception`), and the
fidelity figures (:mod:`~washout_ros.core.fidelity`). The live nodes run the same objects one
sample at a time, so offline and live results agree sample for sample.
"""

from dataclasses import dataclass, field

import numpy as np

from washout_ros.core import config as cfg
from washout_ros.core.errors import ConfigError
from washout_ros.core.fidelity import actuator_usage, describe, warnings_for
from washout_ros.core.mpc import MpcCueing, MpcParameters, OptimalCueing
from washout_ros.core.perception import Perception
from washout_ros.core.platform import PlatformGeometry, PoseLimiter
from washout_ros.core.washout import check_signals, WashoutFilter, WashoutParameters

__all__ = ['SimulatorConfig', 'load_config', 'config_from_parameters', 'simulate',
           'SimulationResult', 'TASKS', 'make_cueing']

#: Training tasks and the role of their default master crew member (paper section 4.1).
TASKS = {'drive': 'driver', 'command': 'commander', 'fire': 'gunner'}


@dataclass(frozen=True)
class SimulatorConfig:
    """Everything the chain needs, as core objects.

    Attributes
    ----------
    washout : WashoutParameters
    platform : PlatformGeometry
    occupants : tuple of Occupant
    platform_centre_m : (3,) vehicle point of the upper platform centre (the common washout
        position), metres from the CG
    washout_position_m : (3,) the configured washout position
    tasks : dict task -> occupant name (the master crew member)
    method : cueing method, ``'classical'`` or ``'mpc'`` (:data:`~washout_ros.core.config.METHODS`)
    mpc : MpcParameters, used when ``method`` is ``'mpc'``
    """

    washout: WashoutParameters = field(default_factory=WashoutParameters)
    platform: PlatformGeometry = field(default_factory=PlatformGeometry.default)
    occupants: tuple = ()
    platform_centre_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    washout_position_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tasks: dict = field(default_factory=dict)
    method: str = 'classical'
    mpc: MpcParameters = field(default_factory=MpcParameters)

    @property
    def common_washout_position_m(self):
        """The centre of the upper platform in vehicle coordinates (paper section 4.1)."""
        return np.array(self.platform_centre_m, dtype=float)

    def occupant(self, name):
        for o in self.occupants:
            if o.name == name:
                return o
        raise ConfigError(f'no occupant {name!r}; the config has '
                          f'{", ".join(o.name for o in self.occupants)}')

    def master(self, task):
        """The master crew member's name for ``task`` (drive, command, fire)."""
        if task not in TASKS:
            raise ConfigError(f'unknown task {task!r}; choose one of {", ".join(TASKS)}')
        name = self.tasks.get(task)
        if name is None:
            by_role = [o.name for o in self.occupants if o.role == TASKS[task]]
            if not by_role:
                raise ConfigError(f'task {task!r} needs a master crew member: add an occupant '
                                  f'with role {TASKS[task]!r} or set tasks.{task}')
            name = by_role[0]
        self.occupant(name)
        return name


def config_from_parameters(params):
    """:class:`SimulatorConfig` from flattened ROS parameters (see :mod:`config`)."""
    tasks = {k.split('.', 1)[1]: v for k, v in params.items() if k.startswith('tasks.')}
    unknown = sorted(set(tasks) - set(TASKS))
    if unknown:
        raise ConfigError(f'unknown task(s) {", ".join(unknown)} under tasks; '
                          f'known: {", ".join(TASKS)}')
    found = cfg.occupants(params)
    names = [o.name for o in found]
    if len(set(names)) != len(names):
        raise ConfigError(f'occupant names must be unique, got {names}')
    c = SimulatorConfig(washout=cfg.washout_parameters(params),
                        platform=cfg.platform_geometry(params),
                        occupants=found,
                        platform_centre_m=cfg.platform_centre(params),
                        washout_position_m=cfg.washout_position(
                            params, default=cfg.platform_centre(params)),
                        tasks=tasks, method=cfg.cueing_method(params),
                        mpc=cfg.mpc_parameters(params))
    for task in tasks:
        c.master(task)
    return c


def load_config(path=None, node_name=None):
    """:class:`SimulatorConfig` from a parameter file (default: the bundled washout.yaml)."""
    return config_from_parameters(cfg.load_parameters(path or cfg.default_config_path(),
                                                      node_name))


@dataclass(frozen=True)
class SimulationResult:
    """Output of :func:`simulate`; N samples, H occupants.

    Attributes
    ----------
    t : (N,) s, from the first sample
    washout_position_m : (3,)
    washout : WashoutOutput of the filter (commanded pose, rates, transferred force, ...)
    commanded_pose : (N, 6) pose from the washout filter, m and rad
    pose : (N, 6) pose after the actuator limits (what the platform does)
    lengths_m : (N, 6) actuator lengths, m (leg_1 ... leg_6)
    rates_m_s : (N, 6) actuator rates, m/s
    cuts : (N, 4) limit report per sample: translation scale, rotation scale, rate fraction,
        invalid input (see :class:`~washout_ros.core.platform.PoseLimiter`)
    actuator_usage_m : (N,) sum_i |l_i - l_i,neutral|, m (Fig. 8)
    head : dict name -> (vehicle f, vehicle w, simulator f, simulator w), each (N, 3), at the
        head before the vestibular model (m/s^2, rad/s)
    perceived : dict name -> the same four after the vestibular model
    fidelity : dict name -> Fidelity (MSE eq. 6 per unit time, correlation)
    still : dict name -> (f, w), each (N, 3): what the occupant of a platform standing still
        perceives (the baseline of every ratio; :class:`~washout_ros.core.perception.Perception`)
    """

    t: np.ndarray
    washout_position_m: np.ndarray
    washout: object
    commanded_pose: np.ndarray
    pose: np.ndarray
    lengths_m: np.ndarray
    rates_m_s: np.ndarray
    cuts: np.ndarray
    actuator_usage_m: np.ndarray
    head: dict
    perceived: dict
    fidelity: dict
    still: dict = field(default_factory=dict)

    @property
    def mean_actuator_usage_m(self):
        return float(np.mean(self.actuator_usage_m))

    @property
    def limited_fraction(self):
        """Fraction of samples where the limits changed the commanded pose."""
        return float(np.mean(np.any(self.cuts[:, :3] < 1.0, axis=1)))

    limited_share = limited_fraction

    def summary(self):
        """Lines of a fidelity report, each occupant beside the platform standing still, and
        the warnings of :func:`~washout_ros.core.fidelity.warnings_for`."""
        lines = [describe(name, fid) for name, fid in self.fidelity.items()]
        lines.append(f'limits cut {100 * self.limited_share:.1f} % of samples; actuator usage '
                     f'{self.mean_actuator_usage_m:.4f} m')
        return lines + [f'warning: {w}' for w in warnings_for(self.fidelity, self.limited_share)]


def make_cueing(config, washout_position=None, method=None, realtime=False):
    """The cueing method of ``config`` (or ``method``) at ``washout_position``: a
    :class:`~washout_ros.core.washout.WashoutFilter`, an
    :class:`~washout_ros.core.mpc.MpcCueing` or (offline only) the
    :class:`~washout_ros.core.mpc.OptimalCueing` bound; one interface (``step``, ``run``,
    ``reset``, ``washout_position``). ``realtime``: the MPC keeps its solve budget (live
    nodes)."""
    method = method or config.method
    if method not in cfg.OFFLINE_METHODS:
        raise ConfigError(f'method must be one of {", ".join(cfg.OFFLINE_METHODS)}, got '
                          f'{method!r}')
    r = config.washout_position_m if washout_position is None else washout_position
    if method == 'optimal':
        return OptimalCueing(config.washout, config.mpc, config.platform, r,
                             config.platform_centre_m)
    if method == 'mpc':
        return MpcCueing(config.washout, config.mpc, config.platform, r,
                         config.platform_centre_m, realtime=realtime)
    return WashoutFilter(config.washout, r, config.platform_centre_m)


def simulate(config, t, specific_force, angular_velocity, washout_position=None, method=None,
             preview=False):
    """Run the whole chain over arrays.

    Parameters
    ----------
    config : SimulatorConfig
    t : array_like, shape (N,)
        Sample times, float seconds or int64 nanoseconds.
    specific_force, angular_velocity : array_like, shape (N, 3)
        Vehicle motion at the CG, body frame, m/s^2 (+g on z at rest) and rad/s.
    washout_position : array_like, shape (3,), optional
        Metres from the CG, vehicle frame; default ``config.washout_position_m``.
    method : str, optional
        Cueing method, default ``config.method``.
    preview : bool
        The MPC sees the signals' future (the replay's ``--preview``); ignored by the
        classical filter (and implied by ``optimal``).

    Returns
    -------
    SimulationResult
    """
    stamps, f, w = check_signals(t, specific_force, angular_velocity, min_samples=2)
    filt = make_cueing(config, washout_position, method)
    wo = filt.run(stamps, f, w, preview=True) if preview and isinstance(filt, MpcCueing) else \
        filt.run(stamps, f, w)
    dt_s = np.diff(stamps, prepend=2 * stamps[0] - stamps[1]) * 1e-9
    limited = PoseLimiter(config.platform).run(wo.pose, dt_s)
    perception = Perception(config.occupants, config.platform_centre_m,
                            config.washout.gravity_m_s2,
                            config.washout.angular_acceleration_cutoff_hz)
    out = perception.run(stamps, f, w, limited.pose)
    return SimulationResult(
        t=(stamps - stamps[0]) * 1e-9, washout_position_m=filt.washout_position, washout=wo,
        commanded_pose=wo.pose, pose=limited.pose, lengths_m=limited.lengths_m,
        rates_m_s=limited.rates_m_s, cuts=limited.report,
        actuator_usage_m=actuator_usage(limited.lengths_m, config.platform.neutral_lengths_m),
        head=out.head, perceived=out.perceived,
        fidelity={n: acc.result() for n, acc in perception.fidelity.items()}, still=out.still)
