"""Occupants and what they feel: in the vehicle and in the simulator (paper 3.2, steps 2 and 5).

Frames and the one cabin setting
--------------------------------
The simulator cabin is a replica of the vehicle's interior, fixed to the upper platform with its
axes along the vehicle's body axes at neutral. One setting ties the two worlds together:
``platform_centre_m``, the point of the vehicle (body frame, metres from the CG) that the
upper-platform centre stands for. An occupant's head is given relative to the platform centre,
in the platform frame (``head_position_m``); in the vehicle it is at
``platform_centre_m + head_position_m``. The paper's *common washout position* (the centre of the
upper platform) is therefore ``platform_centre_m`` in vehicle coordinates.

In the vehicle
    Specific force at the head by eq. 5 with the head's lever arm, and the angular velocity,
    both through the vestibular model (:mod:`washout_ros.core.vestibular`). Before that they
    carry the lag of the simulator side's derivatives (:func:`vehicle_head_motion_system`):
    specific force through ``1 / (tau s + 1)^2``, angular velocity through ``1 / (tau s + 1)``,
    angular acceleration ``s / (tau s + 1)^2``. A platform that reproduces the vehicle's motion
    exactly is then perceived exactly, with no 16 ms lag on the simulator side only.
In the simulator
    From the platform pose history (commanded, limited, or from forward kinematics of measured
    lengths): the head's position in the base frame, ``p + R r_h``, differentiated twice and its
    specific force taken in the head frame, ``f = R^T a + R^T [0, 0, g]``, so the gravity
    component of the tilt is felt as specific force; the platform's body angular velocity from
    the Euler angles and their rates. Derivatives use the band-limited derivative
    ``s / (tau s + 1)`` (twice for acceleration), so a rate-limited corner of the commanded
    motion does not produce an unbounded spike, discretised by the trapezoidal rule per stamp
    interval (:mod:`washout_ros.core.lti` says why not FOH).

Both sides run the same vestibular model, so vehicle and simulator perception are comparable
sample by sample; :mod:`washout_ros.core.fidelity` compares them.

One initial state
-----------------
The occupant in the vehicle, the one in the simulator and the one on a platform standing still
(the baseline of every ratio) start with their vestibular models in one state: the otoliths
settled on the vehicle's first sample at that head, the canals at rest. The model is linear,
so the measured error is then the model's response to the difference of what the two heads
feel, and nothing else (as in the MPC's model of the error, :mod:`washout_ros.core.mpc`). Each
side settled on its own first sample, as before, made a rough road's first sample, a noise
value, look sustained for ever: the otoliths adapted away from it over seconds, a perceived
offset no platform can render, that was half of motorway_rough's heave error for every method
and for standing still (README, *Decisions where the paper is loose*).
"""

from dataclasses import dataclass, field
import functools

import numba
import numpy as np

from washout_ros.core.errors import ConfigError, InputError
from washout_ros.core.fidelity import FidelityAccumulator, still_perception
from washout_ros.core.lti import (
    ContinuousSystem,
    DiscretizationCache,
    foh_sample,
    StateSpaceFilter,
)
from washout_ros.core.platform import _rotation as rotation_into
from washout_ros.core.transfer import derivative_system, transfer
from washout_ros.core.vestibular import VestibularModel
from washout_ros.core.washout import block_intervals, check_signals, STANDARD_GRAVITY

__all__ = ['Occupant', 'Perception', 'PerceptionOutput', 'simulator_head_motion_system',
           'vehicle_head_motion_system',
           'ROLES']

#: Roles an occupant can have; a task names its master crew member by name (see config).
ROLES = ('driver', 'commander', 'gunner', 'pilot', 'passenger', 'crew')


@dataclass(frozen=True)
class Occupant:
    """One person in the cabin.

    Attributes
    ----------
    name : str
        Unique, a valid ROS name token (letters, digits, underscores): it names topics
        ``sensation/<name>/...``.
    role : str
        One of :data:`ROLES`.
    head_position_m : (3,) head (vestibular centre) relative to the upper platform centre,
        platform frame, metres.
    """

    name: str
    role: str
    head_position_m: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name or \
                not (self.name[0].isalpha() and self.name.replace('_', 'a').isalnum()):
            raise ConfigError(f'occupant name {self.name!r} must start with a letter and hold '
                              'only letters, digits and underscores (it names ROS topics)')
        if self.role not in ROLES:
            raise ConfigError(f'occupant {self.name}: role {self.role!r} is not one of '
                              f'{", ".join(ROLES)}')
        try:
            r = np.array(self.head_position_m, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            r = np.zeros(0)
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise ConfigError(f'occupant {self.name}: head_position_m must be three finite '
                              f'numbers (metres from the platform centre), got '
                              f'{self.head_position_m!r}')
        if np.linalg.norm(r) > 10.0:
            raise ConfigError(f'occupant {self.name}: head_position_m {r.tolist()} is more than '
                              '10 m from the platform centre; check the units (metres)')
        r.setflags(write=False)
        object.__setattr__(self, 'head_position_m', r)


def _read_only(system):
    for m in (system.A, system.B, system.C, system.D):
        m.setflags(write=False)
    return system


@functools.lru_cache(maxsize=16)
def vehicle_head_motion_system(cutoff_hz):
    """The simulator side's derivative lag, applied to the vehicle side.

    The simulator's head acceleration is ``s^2 / (tau s + 1)^2`` of its position and its rates
    ``s / (tau s + 1)`` of its angles (:func:`simulator_head_motion_system`): the true motion
    through ``1 / (tau s + 1)^2`` and ``1 / (tau s + 1)``. So that no lag sits on one side only,
    the vehicle's motion goes through the same: inputs specific force (3) and angular velocity
    (3) at the CG; outputs the specific force through ``1 / (tau s + 1)^2`` (3), the angular
    velocity through ``1 / (tau s + 1)`` (3) and the angular acceleration as the simulator side
    sees it, ``s / (tau s + 1)^2`` (3). Trapezoidal rule, like the simulator side.
    """
    tau = 1.0 / (2.0 * np.pi * float(cutoff_hz))
    # per input, a chain of two first-order lags x1 = u / (tau s + 1), x2 = x1 / (tau s + 1)
    a = np.array([[-1.0, 0.0], [1.0, -1.0]]) / tau
    b = np.array([[1.0 / tau], [0.0]])
    force = ContinuousSystem(a, b, np.array([[0.0, 1.0]]), np.zeros((1, 1)), 'tustin')
    # x1 is the lagged rate, (x1 - x2) / tau = s x2 the lagged angular acceleration
    rate = ContinuousSystem(a, b, np.array([[1.0, 0.0], [1.0 / tau, -1.0 / tau]]),
                            np.zeros((2, 1)), 'tustin')
    system = ContinuousSystem.block_diag([force] * 3 + [rate] * 3)
    # outputs were f x, y, z, then (rate, acceleration) per axis
    order = [0, 1, 2, 3, 5, 7, 4, 6, 8]
    return _read_only(ContinuousSystem(system.A, system.B, system.C[order], system.D[order],
                                       'tustin'))


@functools.lru_cache(maxsize=16)
def simulator_head_motion_system(n_heads, cutoff_hz):
    """Band-limited derivatives for the simulator side.

    Inputs: head positions in the base frame (3 per head), then roll, pitch, yaw, then gravity
    in the platform frame ``R^T [0, 0, g]`` (3). Outputs: head accelerations (3 per head)
    through ``s^2 / (tau s + 1)^2``, then Euler-angle rates through ``s / (tau s + 1)``, then
    the gravity through ``1 / (tau s + 1)^2``: the specific force is the sum of two signals that
    both carry the same lag, as the vehicle side's does (:func:`vehicle_head_motion_system`).

    Both systems are built once per process and argument (every chain run needs them) and are
    read-only.
    """
    tau = 1.0 / (2.0 * np.pi * float(cutoff_hz))
    second = ContinuousSystem.from_tf([1.0, 0.0, 0.0], [tau * tau, 2.0 * tau, 1.0], 'tustin')
    first = derivative_system(cutoff_hz, 1)
    lag = ContinuousSystem.from_tf([1.0], [tau * tau, 2.0 * tau, 1.0], 'tustin')
    return _read_only(ContinuousSystem.block_diag([second] * (3 * n_heads) + [first] * 3
                                                  + [lag] * 3))


@numba.njit(cache=True, inline='always')
def head_motion_inputs(pose, rot, heads, gravity, u, q):
    """Column ``q`` of ``u`` (3 H + 6, P): the inputs of :func:`simulator_head_motion_system`
    for the platform ``pose`` (``pose[0:6]``, its rotation ``rot``): each head's position in
    the base frame, the angles, and gravity in the platform frame (``R^T g``, its z row)."""
    n_heads = heads.shape[0]
    for h in range(n_heads):
        for i in range(3):
            u[3 * h + i, q] = pose[i] + (rot[i, 0] * heads[h, 0] + rot[i, 1] * heads[h, 1]
                                         + rot[i, 2] * heads[h, 2])
    u[3 * n_heads, q] = pose[3]
    u[3 * n_heads + 1, q] = pose[4]
    u[3 * n_heads + 2, q] = pose[5]
    for i in range(3):
        u[3 * n_heads + 3 + i, q] = rot[2, i] * gravity


@numba.njit(cache=True, inline='always')
def head_body_rates(cr, sr, cp, sp, y, n_heads, q):
    """Body rates of ``R = Rz Ry Rx`` from the Euler rates in column ``q`` of the head-motion
    system's output ``y`` (rows ``3 H .. 3 H + 2``), from the cosines and sines of roll and
    pitch."""
    dr, dp, dy = y[3 * n_heads, q], y[3 * n_heads + 1, q], y[3 * n_heads + 2, q]
    return dr - sp * dy, cr * dp + sr * cp * dy, -sr * dp + cr * cp * dy


@numba.njit(cache=True, inline='always')
def head_specific_force(r0, r1, r2, y, h, n_heads, q, i):
    """Component ``i`` of head ``h``'s specific force in the platform frame: its acceleration
    (column ``q`` of ``y``) rotated by ``R^T`` (``r0, r1, r2`` = ``R[0, i], R[1, i], R[2,
    i]``), plus the lagged gravity."""
    return (r0 * y[3 * h, q] + r1 * y[3 * h + 1, q] + r2 * y[3 * h + 2, q]
            + y[3 * n_heads + 3 + i, q])


@numba.njit(cache=True)
def head_motion_kernel(phi, p, q, c, d, index, poses, heads, gravity, x, u_prev, primed, out):
    """Simulator head motion for a block: ``out`` (N, H, 6) = specific force (3), rates (3)."""
    n = poses.shape[0]
    n_heads = heads.shape[0]
    m = 3 * n_heads + 6
    # columns of one copy (the helpers' layout, copies last), their rows for foh_sample
    u2 = np.empty((m, 1))
    y2 = np.empty((m, 1))
    u = u2.reshape(m)
    y = y2.reshape(m)
    rot = np.empty((3, 3))
    for k in range(n):
        roll, pitch = poses[k, 3], poses[k, 4]
        rotation_into(roll, pitch, poses[k, 5], rot)
        cr, sr = np.cos(roll), np.sin(roll)
        cp, sp = np.cos(pitch), np.sin(pitch)
        head_motion_inputs(poses[k], rot, heads, gravity, u2, 0)
        j = index[k]
        foh_sample(phi[j], p[j], q[j], c, d, x, u_prev, u, y, primed or k > 0)
        w0, w1, w2 = head_body_rates(cr, sr, cp, sp, y2, n_heads, 0)
        for h in range(n_heads):
            for i in range(3):
                out[k, h, i] = head_specific_force(rot[0, i], rot[1, i], rot[2, i], y2, h,
                                                   n_heads, 0, i)
            out[k, h, 3] = w0
            out[k, h, 4] = w1
            out[k, h, 5] = w2


@dataclass(frozen=True)
class PerceptionOutput:
    """Per-occupant head motion and perception over N samples, all (N, 3).

    ``head[name]`` is ``(vehicle_f, vehicle_w, simulator_f, simulator_w)`` at the head before
    the vestibular model; ``perceived[name]`` the same four after it; ``still[name]``
    ``(f, w)``, what the occupant of a platform standing still perceives (the baseline, from
    the same initial state: module doc). Specific force m/s^2, angular velocity rad/s, head
    (body) frame.
    """

    head: dict
    perceived: dict
    still: dict = field(default_factory=dict)


class Perception:
    """All occupants' perception, vehicle and simulator, streaming or in blocks.

    Parameters
    ----------
    occupants : sequence of Occupant
    platform_centre_m : (3,) the vehicle point the upper platform centre stands for (module doc)
    gravity_m_s2 : float
    derivative_cutoff_hz : float
        Corner of the band-limited derivatives (vehicle angular acceleration, simulator head
        acceleration and rates); the washout's ``transfer.angular_acceleration_cutoff_hz``.
    vestibular : dict, optional
        Keyword arguments of :class:`~washout_ros.core.vestibular.VestibularModel`.
    thresholds : (6,) array_like, optional
        Perception thresholds of the false-cue measure
        (:data:`~washout_ros.core.fidelity.PERCEPTION_THRESHOLDS` by default).
    max_lag_s : float
        Range of the delay measure, s.
    """

    def __init__(self, occupants, platform_centre_m, gravity_m_s2=STANDARD_GRAVITY,
                 derivative_cutoff_hz=20.0, vestibular=None, thresholds=None, max_lag_s=1.0):
        self.occupants = tuple(occupants)
        if not self.occupants:
            raise ConfigError('no occupants: configure at least one under occupants.names')
        names = [o.name for o in self.occupants]
        if len(set(names)) != len(names):
            raise ConfigError(f'occupant names must be unique, got {names}')
        c = np.array(platform_centre_m, dtype=float).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ConfigError('cabin.platform_centre_m must be three finite numbers (metres from '
                              f'the vehicle CG), got {platform_centre_m!r}')
        self.platform_centre_m = c
        self.gravity_m_s2 = float(gravity_m_s2)
        self.names = tuple(names)
        self.heads_platform = np.ascontiguousarray([o.head_position_m for o in self.occupants])
        self.heads_vehicle = self.heads_platform + c
        self._vestibular_kwargs = dict(vestibular or {})
        self._fidelity_kwargs = dict(still=still_perception(self.gravity_m_s2),
                                     thresholds=thresholds, max_lag_s=max_lag_s)
        self._vehicle = StateSpaceFilter(vehicle_head_motion_system(derivative_cutoff_hz))
        self._sim_system = simulator_head_motion_system(len(self.occupants),
                                                        derivative_cutoff_hz)
        self._sim_cache = DiscretizationCache(self._sim_system)
        self.reset()

    def reset(self):
        """Back to the initial state; the fidelity accumulators start afresh."""
        self._vehicle.reset()
        n = self._sim_system.n_states
        self._sim_x = np.zeros(n)
        self._sim_u = np.zeros(self._sim_system.n_inputs)
        self._primed = False
        self._last_stamp_ns = None
        # per occupant: in the vehicle, in the simulator, and on a platform standing still
        # (the baseline), all three from one initial state (module doc, *One initial state*)
        self._vest = {name: tuple(VestibularModel(**self._vestibular_kwargs) for _ in range(3))
                      for name in self.names}
        self.fidelity = {name: FidelityAccumulator(**self._fidelity_kwargs)
                         for name in self.names}

    def _init_sim_state(self, pose0):
        # derivative states at the steady state of the first pose: a platform that starts
        # displaced is at rest there, not jumping to it
        out = np.empty((1, len(self.names), 6))
        idx = np.zeros(1, dtype=np.int64)
        s = self._sim_cache.get(1_000_000)
        u = np.zeros(self._sim_system.n_inputs)
        head_motion_kernel(s.Phi[None], s.P[None], s.Q[None], self._sim_system.C,
                           self._sim_system.D, idx, pose0.reshape(1, 6), self.heads_platform,
                           self.gravity_m_s2, np.zeros(self._sim_system.n_states), u, False,
                           out)
        self._sim_x = self._sim_system.steady_state(u)

    def run(self, t, specific_force, angular_velocity, poses):
        """A block of samples, continuing from the current state.

        Parameters
        ----------
        t : (N,) float seconds or int64 nanoseconds (stamps)
        specific_force, angular_velocity : (N, 3) vehicle motion at the CG, body frame
        poses : (N, 6) platform pose relative to neutral at the same instants (m, rad)

        Returns
        -------
        PerceptionOutput
        """
        stamps, f, w = check_signals(t, specific_force, angular_velocity)
        poses = np.ascontiguousarray(poses, dtype=float)
        if poses.shape != (stamps.size, 6):
            raise InputError(f'poses must have shape ({stamps.size}, 6), got {poses.shape}')
        if not np.all(np.isfinite(poses)):
            raise InputError('poses have NaN or Inf; the platform pose must be finite')
        if stamps.size == 0:
            empty = np.zeros((0, 3))
            four = (empty,) * 4
            return PerceptionOutput(dict.fromkeys(self.names, four),
                                    dict.fromkeys(self.names, four),
                                    dict.fromkeys(self.names, four[:2]))
        dt_ns = block_intervals(stamps, self._last_stamp_ns if self._primed else None)
        first = not self._primed
        if first:
            self._vehicle.reset(self._vehicle.system.steady_state(np.concatenate([f[0], w[0]])))
            self._init_sim_state(poses[0])
        lagged = self._vehicle.run(dt_ns, np.hstack([f, w]))
        f_lag = np.ascontiguousarray(lagged[:, :3])
        w_lag = np.ascontiguousarray(lagged[:, 3:6])
        dw = np.ascontiguousarray(lagged[:, 6:])
        phi, p, q, index = self._sim_cache.stacks(dt_ns)
        sim = np.empty((stamps.size, len(self.names), 6))
        head_motion_kernel(phi, p, q, self._sim_system.C, self._sim_system.D, index, poses,
                           self.heads_platform, self.gravity_m_s2, self._sim_x, self._sim_u,
                           self._primed, sim)
        self._primed = True
        self._last_stamp_ns = int(stamps[-1])
        head, perceived, still = {}, {}, {}
        dt_s = dt_ns * 1e-9
        # what the head of a platform standing still at neutral feels: 1 g, no rotation
        still_in = np.zeros((stamps.size, 6))
        still_in[:, 2] = self.gravity_m_s2
        for h, name in enumerate(self.names):
            vf = transfer(f_lag, w_lag, dw, self.heads_vehicle[h])
            sf = np.ascontiguousarray(sim[:, h, :3])
            sw = np.ascontiguousarray(sim[:, h, 3:])
            vest_v, vest_s, vest_still = self._vest[name]
            if first:
                for model in self._vest[name]:
                    model.reset(specific_force0=vf[0])
            pvf, pvw = vest_v.run(dt_ns, vf, w_lag)
            psf, psw = vest_s.run(dt_ns, sf, sw)
            still_f, still_w = vest_still.run(dt_ns, still_in[:, :3], still_in[:, 3:])
            head[name] = (vf, w_lag, sf, sw)
            perceived[name] = (pvf, pvw, psf, psw)
            still[name] = (still_f, still_w)
            self.fidelity[name].update(dt_s, np.hstack([pvf, pvw]), np.hstack([psf, psw]),
                                       np.hstack([still_f, still_w]))
        return PerceptionOutput(head, perceived, still)

    def step(self, stamp_ns, specific_force, angular_velocity, pose):
        """One sample (the live node's path; same kernels as :meth:`run`).

        Returns
        -------
        dict
            ``name -> (4, 3)`` array: perceived vehicle specific force, vehicle angular
            velocity, simulator specific force, simulator angular velocity.
        """
        out = self.run(np.array([int(stamp_ns)], dtype=np.int64),
                       np.asarray(specific_force, dtype=float).reshape(1, 3),
                       np.asarray(angular_velocity, dtype=float).reshape(1, 3),
                       np.asarray(pose, dtype=float).reshape(1, 6))
        return {name: np.vstack([a[0] for a in out.perceived[name]]) for name in self.names}
