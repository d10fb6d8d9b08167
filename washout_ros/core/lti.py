"""Linear time-invariant systems: continuous design, exact discretisation, streaming and batch.

Design is separated from application (as in ``scipy.signal``): a :class:`ContinuousSystem`
holds ``(A, B, C, D)``; :func:`discretize` turns it into the matrices of one sample interval;
:class:`StateSpaceFilter` holds the state explicitly and runs one sample (:meth:`step`) or a
block (:meth:`run`). Both go through the same compiled kernel, :func:`ss_run`, so streaming and
batch results are identical, not merely close.

Discretisation method
---------------------
First-order hold (FOH, triangle hold): the input is taken as piecewise linear between samples,
and the state is propagated exactly under that assumption,

.. math::

    x_{k+1} = \\Phi(h)\\,x_k + P(h)\\,u_k + Q(h)\\,u_{k+1}, \\qquad
    y_{k+1} = C\\,x_{k+1} + D\\,u_{k+1},

with :math:`\\Phi = e^{Ah}`, :math:`\\Gamma_0 = \\int_0^h e^{A\\sigma}d\\sigma\\,B`,
:math:`Q = \\frac1h\\int_0^h e^{A(h-\\tau)}\\tau\\,d\\tau\\,B` and :math:`P = \\Gamma_0 - Q`,
all read off one matrix exponential of an augmented matrix. This is exact for any step ``h``
(poles map to :math:`e^{ph}`, so there is no frequency warping and no stability limit), it is
what ``scipy.signal.lsim`` computes for sampled input, and because ``h`` is an argument of every
step it handles irregular sample times (stamps from a bag) without approximation. The state kept
between samples is the physical state ``x`` plus the previous input, so the update is causal.

Band-limited derivatives are the exception (``ContinuousSystem.method = 'tustin'``): their
time constant is close to the sample interval, and under FOH the curvature of the
piecewise-linear input sits at the samples, where a derivative reads it biased: the double
derivative ``s^2 / (tau s + 1)^2`` of a smooth signal reads low by the factor
:math:`x^2 e^{-x} / (1 - e^{-x})^2`, ``x = h / tau`` (12 % with a 20 Hz corner at 100 Hz).
They use the trapezoidal (Tustin) rule instead, :math:`(I - Ah/2)\\,x_{k+1} = (I + Ah/2)\\,x_k
+ \\frac h2 B (u_k + u_{k+1})`, which has the same form (so the same kernels), is exact in steady
state for quadratic input and maps ``s`` to :math:`\\frac 2h \\frac{z-1}{z+1}` (what
``scipy.signal.cont2discrete(method='bilinear')`` computes).

Matrices are cached per interval, keyed by the interval in integer nanoseconds (the resolution
of a ROS time stamp).
"""

from collections import OrderedDict
from dataclasses import dataclass

import numba
import numpy as np
import scipy.linalg

from washout_ros.core.errors import ConfigError, InputError

__all__ = [
    'ContinuousSystem', 'DiscreteStep', 'discretize', 'DiscretizationCache', 'StateSpaceFilter',
    'ss_run', 'foh_sample', 'dt_to_ns', 'METHODS', 'discrete_matrices', 'bank', 'bank_steady',
    'bank_state', 'bank_step', 'bank_entry', 'bank_concat',
]

#: Discretisation methods of :class:`ContinuousSystem` (module docstring).
METHODS = ('foh', 'tustin')


@dataclass(frozen=True)
class ContinuousSystem:
    """Continuous-time state space ``x' = A x + B u``, ``y = C x + D u``.

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    C : ndarray, shape (p, n)
    D : ndarray, shape (p, m)
    method : str
        Discretisation: ``'foh'`` (exact first-order hold, the default) or ``'tustin'``
        (trapezoidal; for band-limited derivatives, see the module docstring).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    method: str = 'foh'

    def __post_init__(self):
        a, b, c, d = (np.atleast_2d(np.asarray(v, dtype=float)) for v in
                      (self.A, self.B, self.C, self.D))
        n = a.shape[0]
        if a.shape != (n, n) or b.shape[0] != n or c.shape[1] != n or \
                d.shape != (c.shape[0], b.shape[1]):
            raise ConfigError(
                f'inconsistent state-space shapes A{a.shape} B{b.shape} C{c.shape} D{d.shape}')
        for name, v in zip('ABCD', (a, b, c, d)):
            if not np.all(np.isfinite(v)):
                raise ConfigError(f'state-space matrix {name} has NaN or Inf entries')
            object.__setattr__(self, name, v)
        if self.method not in METHODS:
            raise ConfigError(f'discretisation method {self.method!r} is not one of {METHODS}')

    @property
    def n_states(self):
        return self.A.shape[0]

    @property
    def n_inputs(self):
        return self.B.shape[1]

    @property
    def n_outputs(self):
        return self.C.shape[0]

    @classmethod
    def from_tf(cls, num, den, method='foh'):
        """SISO system from transfer-function coefficients (highest power first)."""
        import scipy.signal
        a, b, c, d = scipy.signal.tf2ss(num, den)
        return cls(a, b, c, d, method)

    @classmethod
    def block_diag(cls, systems):
        """Independent systems side by side: inputs, states and outputs are concatenated.

        All must share one discretisation method.
        """
        methods = {s.method for s in systems}
        if len(methods) != 1:
            raise ConfigError(f'block_diag of systems with different methods {sorted(methods)}')
        return cls(scipy.linalg.block_diag(*[s.A for s in systems]),
                   scipy.linalg.block_diag(*[s.B for s in systems]),
                   scipy.linalg.block_diag(*[s.C for s in systems]),
                   scipy.linalg.block_diag(*[s.D for s in systems]), methods.pop())

    def steady_state(self, u):
        """State held by a constant input ``u`` (``A x + B u = 0``); needs ``A`` invertible."""
        return np.linalg.solve(self.A, -self.B @ np.asarray(u, dtype=float))

    def dc_gain(self):
        """Steady-state gain matrix ``D - C A^{-1} B``, shape (p, m)."""
        return self.D - self.C @ np.linalg.solve(self.A, self.B)


@dataclass(frozen=True)
class DiscreteStep:
    """Matrices of one sample interval: ``x+ = Phi x + P u + Q u+``."""

    Phi: np.ndarray
    P: np.ndarray
    Q: np.ndarray


def discretize(system, dt):
    """Matrices of ``system`` for one interval of ``dt`` seconds, by ``system.method``."""
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0.0):
        raise InputError(f'sample interval must be a positive finite number of seconds, got {dt}')
    phi, p, q = discrete_matrices(system.A, system.B, dt, system.method)
    return DiscreteStep(np.ascontiguousarray(phi), np.ascontiguousarray(p),
                        np.ascontiguousarray(q))


def discrete_matrices(a, b, dt_s, method='foh'):
    """``(Phi, P, Q)`` of stacked systems: the one discretisation (module docstring).

    ``a`` (..., n, n), ``b`` (..., n, m) and ``dt_s`` (seconds, > 0, broadcast against the
    leading axes) give ``Phi`` (..., n, n), ``P`` and ``Q`` (..., n, m); :func:`discretize` is
    the case of one system and one interval, the banks of :func:`bank` that of many.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    h = np.asarray(dt_s, dtype=float)[..., None, None]
    n, m = a.shape[-1], b.shape[-1]
    if method == 'tustin':
        half = 0.5 * h * a
        lhs = np.eye(n) - half
        phi = np.linalg.solve(lhs, np.eye(n) + half)
        p = np.linalg.solve(lhs, 0.5 * h * b)
        return phi, p, p.copy()
    lead = np.broadcast_shapes(a.shape[:-2], b.shape[:-2], h.shape[:-2])
    aug = np.zeros(lead + (n + 2 * m, n + 2 * m))
    aug[..., :n, :n] = a * h
    aug[..., :n, n:n + m] = b * h
    aug[..., n:n + m, n + m:] = np.eye(m)
    e = scipy.linalg.expm(aug)
    q = e[..., :n, n + m:]
    return e[..., :n, :n], e[..., :n, n:n + m] - q, q


def bank(a, b, c, d, inputs, outputs, dt_ns, method='foh'):
    """A bank: G single-input blocks of at most three states for P copies, discretised for the
    K intervals ``dt_ns`` (int64 ns), in the layout of :func:`bank_step` (copies last).

    ``a`` (G, P, nb, nb), ``b`` (G, P, nb), ``c`` (G, P, no, nb), ``d`` (G, P, no): each block's
    continuous matrices per copy (zero-padded to ``nb`` states and ``no`` outputs);
    ``inputs`` (G,) the input row feeding each block, ``outputs`` (G, no) the output row of
    each of its outputs (-1: none). Returns ``(phi (G, K, nb, nb, Pc), p, q (G, K, nb, Pc),
    c (G, no, nb, Pc), d (G, no, Pc), inputs, outputs)``, ``Pc`` P or, where every copy has
    the same matrices, 1 (discretised once, shared). A block-diagonal system is its blocks
    side by side, so this is the same filter as :func:`discretize` of the whole system (to
    rounding), computed for every copy at once.
    """
    a, b, c, d = (np.asarray(m, dtype=float) for m in (a, b, c, d))
    if all(np.array_equal(m, np.broadcast_to(m[:, :1], m.shape)) for m in (a, b, c, d)):
        a, b, c, d = a[:, :1], b[:, :1], c[:, :1], d[:, :1]
    g_count, n_p, nb = a.shape[:3]
    h = np.asarray(dt_ns, dtype=np.int64) * 1e-9
    # The matrices depend on A alone and B enters linearly (P = P_I B, Q = Q_I B with the
    # matrices of B = I): one exponential per distinct A, so that a swarm whose copies differ
    # in their gains only costs one per block.
    distinct, which = np.unique(a.reshape(g_count * n_p, nb * nb), axis=0, return_inverse=True)
    eye = np.broadcast_to(np.eye(nb), (distinct.shape[0], 1, nb, nb))
    phi_i, p_i, q_i = discrete_matrices(distinct.reshape(-1, 1, nb, nb), eye, h[None, :],
                                        method)
    which = which.reshape(-1)
    shape = (g_count, n_p, h.size, nb, nb)
    phi = phi_i[which].reshape(shape)
    bb = b[:, :, None, None, :]
    p = (p_i[which].reshape(shape) * bb).sum(axis=-1)
    q = (q_i[which].reshape(shape) * bb).sum(axis=-1)
    return (np.ascontiguousarray(phi.transpose(0, 2, 3, 4, 1)),
            np.ascontiguousarray(p.transpose(0, 2, 3, 1)),
            np.ascontiguousarray(q.transpose(0, 2, 3, 1)),
            np.ascontiguousarray(c.transpose(0, 2, 3, 1)),
            np.ascontiguousarray(d.transpose(0, 2, 1)),
            np.ascontiguousarray(inputs, dtype=np.int64),
            np.ascontiguousarray(outputs, dtype=np.int64))


def bank_steady(a, b):
    """Steady state per unit input of each block and copy, ``-A^-1 B``: (G, nb, P) for ``a``
    (G, P, nb, nb), ``b`` (G, P, nb) as :func:`bank` takes them."""
    s = np.linalg.solve(np.asarray(a, dtype=float), -np.asarray(b, dtype=float)[..., None])
    return np.ascontiguousarray(s[..., 0].transpose(0, 2, 1))


def bank_state(n_blocks, n_states, n_copies):
    """Zero state ``(x (G, nb, P), previous input (G, P))`` of a bank."""
    return np.zeros((n_blocks, n_states, n_copies)), np.zeros((n_blocks, n_copies))


@numba.njit(cache=True, inline='always')
def _bank_step_shared(b, j, u, xs, ups, propagate, y):
    # bank_step for copies that share their coefficients (the last axis 1): each block's are
    # read into scalars once, the same recursion, term for term
    phi, p, q, c, d, inputs, outputs = b
    nb = phi.shape[2]
    no = outputs.shape[1]
    n_p = u.shape[1]
    for g in range(phi.shape[0]):
        i_in = inputs[g]
        o0 = outputs[g, 0]
        o1 = outputs[g, 1] if no > 1 else -1
        o2 = outputs[g, 2] if no > 2 else -1
        if nb == 1:
            f00, p0, q0 = phi[g, j, 0, 0, 0], p[g, j, 0, 0], q[g, j, 0, 0]
            c00, d0 = c[g, 0, 0, 0], d[g, 0, 0]
            for k in range(n_p):
                ub = u[i_in, k]
                x0 = xs[g, 0, k]
                if propagate:
                    x0 = 0.0 + f00 * x0 + (p0 * ups[g, k] + q0 * ub)
                    xs[g, 0, k] = x0
                if o0 >= 0:
                    y[o0, k] = 0.0 + c00 * x0 + d0 * ub
                ups[g, k] = ub
        elif nb == 2:
            f00, f01 = phi[g, j, 0, 0, 0], phi[g, j, 0, 1, 0]
            f10, f11 = phi[g, j, 1, 0, 0], phi[g, j, 1, 1, 0]
            p0, q0, p1, q1 = p[g, j, 0, 0], q[g, j, 0, 0], p[g, j, 1, 0], q[g, j, 1, 0]
            c00, c01, d0 = c[g, 0, 0, 0], c[g, 0, 1, 0], d[g, 0, 0]
            c10 = c[g, 1, 0, 0] if no > 1 else 0.0
            c11 = c[g, 1, 1, 0] if no > 1 else 0.0
            d1 = d[g, 1, 0] if no > 1 else 0.0
            for k in range(n_p):
                ub = u[i_in, k]
                x0, x1 = xs[g, 0, k], xs[g, 1, k]
                if propagate:
                    up = ups[g, k]
                    n0 = 0.0 + f00 * x0 + f01 * x1 + (p0 * up + q0 * ub)
                    n1 = 0.0 + f10 * x0 + f11 * x1 + (p1 * up + q1 * ub)
                    x0, x1 = n0, n1
                    xs[g, 0, k], xs[g, 1, k] = x0, x1
                if o0 >= 0:
                    y[o0, k] = 0.0 + c00 * x0 + c01 * x1 + d0 * ub
                if o1 >= 0:
                    y[o1, k] = 0.0 + c10 * x0 + c11 * x1 + d1 * ub
                ups[g, k] = ub
        else:
            f00, f01, f02 = phi[g, j, 0, 0, 0], phi[g, j, 0, 1, 0], phi[g, j, 0, 2, 0]
            f10, f11, f12 = phi[g, j, 1, 0, 0], phi[g, j, 1, 1, 0], phi[g, j, 1, 2, 0]
            f20, f21, f22 = phi[g, j, 2, 0, 0], phi[g, j, 2, 1, 0], phi[g, j, 2, 2, 0]
            p0, q0, p1, q1 = p[g, j, 0, 0], q[g, j, 0, 0], p[g, j, 1, 0], q[g, j, 1, 0]
            p2, q2 = p[g, j, 2, 0], q[g, j, 2, 0]
            c00, c01, c02, d0 = c[g, 0, 0, 0], c[g, 0, 1, 0], c[g, 0, 2, 0], d[g, 0, 0]
            c10 = c[g, 1, 0, 0] if no > 1 else 0.0
            c11 = c[g, 1, 1, 0] if no > 1 else 0.0
            c12 = c[g, 1, 2, 0] if no > 1 else 0.0
            d1 = d[g, 1, 0] if no > 1 else 0.0
            c20 = c[g, 2, 0, 0] if no > 2 else 0.0
            c21 = c[g, 2, 1, 0] if no > 2 else 0.0
            c22 = c[g, 2, 2, 0] if no > 2 else 0.0
            d2 = d[g, 2, 0] if no > 2 else 0.0
            for k in range(n_p):
                ub = u[i_in, k]
                x0, x1, x2 = xs[g, 0, k], xs[g, 1, k], xs[g, 2, k]
                if propagate:
                    up = ups[g, k]
                    n0 = 0.0 + f00 * x0 + f01 * x1 + f02 * x2 + (p0 * up + q0 * ub)
                    n1 = 0.0 + f10 * x0 + f11 * x1 + f12 * x2 + (p1 * up + q1 * ub)
                    n2 = 0.0 + f20 * x0 + f21 * x1 + f22 * x2 + (p2 * up + q2 * ub)
                    x0, x1, x2 = n0, n1, n2
                    xs[g, 0, k], xs[g, 1, k], xs[g, 2, k] = x0, x1, x2
                if o0 >= 0:
                    y[o0, k] = 0.0 + c00 * x0 + c01 * x1 + c02 * x2 + d0 * ub
                if o1 >= 0:
                    y[o1, k] = 0.0 + c10 * x0 + c11 * x1 + c12 * x2 + d1 * ub
                if o2 >= 0:
                    y[o2, k] = 0.0 + c20 * x0 + c21 * x1 + c22 * x2 + d2 * ub
                ups[g, k] = ub


@numba.njit(cache=True, inline='always')
def bank_step(b, j, u, xs, ups, propagate, y):
    """One sample of a bank (:func:`bank`) for its P copies, in place.

    ``j``: the entry of this sample's interval; ``u`` (m, P) the inputs, ``xs`` (G, nb, P)
    and ``ups`` (G, P) the states and previous inputs (updated), ``y`` (p, P) receives the
    outputs. The recursion is :func:`foh_sample`'s, term for term in its order (the zero
    entries of the full matrices add exact zeros), written out per block size (1-3 states,
    1-3 outputs) with the copies innermost, so that it vectorises over them. Coefficients with
    a last axis of 1 are every copy's (a bank whose copies share them, :func:`bank`).
    """
    if b[0].shape[4] == 1:
        _bank_step_shared(b, j, u, xs, ups, propagate, y)
        return
    phi, p, q, c, d, inputs, outputs = b
    nb = phi.shape[2]
    no = outputs.shape[1]
    n_p = u.shape[1]
    for g in range(phi.shape[0]):
        i_in = inputs[g]
        o0 = outputs[g, 0]
        o1 = outputs[g, 1] if no > 1 else -1
        o2 = outputs[g, 2] if no > 2 else -1
        if nb == 1:
            for k in range(n_p):
                ub = u[i_in, k]
                x0 = xs[g, 0, k]
                if propagate:
                    x0 = 0.0 + phi[g, j, 0, 0, k] * x0 + (p[g, j, 0, k] * ups[g, k]
                                                          + q[g, j, 0, k] * ub)
                    xs[g, 0, k] = x0
                if o0 >= 0:
                    y[o0, k] = 0.0 + c[g, 0, 0, k] * x0 + d[g, 0, k] * ub
                ups[g, k] = ub
        elif nb == 2:
            for k in range(n_p):
                ub = u[i_in, k]
                x0, x1 = xs[g, 0, k], xs[g, 1, k]
                if propagate:
                    up = ups[g, k]
                    n0 = (0.0 + phi[g, j, 0, 0, k] * x0 + phi[g, j, 0, 1, k] * x1
                          + (p[g, j, 0, k] * up + q[g, j, 0, k] * ub))
                    n1 = (0.0 + phi[g, j, 1, 0, k] * x0 + phi[g, j, 1, 1, k] * x1
                          + (p[g, j, 1, k] * up + q[g, j, 1, k] * ub))
                    x0, x1 = n0, n1
                    xs[g, 0, k], xs[g, 1, k] = x0, x1
                if o0 >= 0:
                    y[o0, k] = 0.0 + c[g, 0, 0, k] * x0 + c[g, 0, 1, k] * x1 + d[g, 0, k] * ub
                if o1 >= 0:
                    y[o1, k] = 0.0 + c[g, 1, 0, k] * x0 + c[g, 1, 1, k] * x1 + d[g, 1, k] * ub
                ups[g, k] = ub
        else:
            for k in range(n_p):
                ub = u[i_in, k]
                x0, x1, x2 = xs[g, 0, k], xs[g, 1, k], xs[g, 2, k]
                if propagate:
                    up = ups[g, k]
                    n0 = (0.0 + phi[g, j, 0, 0, k] * x0 + phi[g, j, 0, 1, k] * x1
                          + phi[g, j, 0, 2, k] * x2 + (p[g, j, 0, k] * up + q[g, j, 0, k] * ub))
                    n1 = (0.0 + phi[g, j, 1, 0, k] * x0 + phi[g, j, 1, 1, k] * x1
                          + phi[g, j, 1, 2, k] * x2 + (p[g, j, 1, k] * up + q[g, j, 1, k] * ub))
                    n2 = (0.0 + phi[g, j, 2, 0, k] * x0 + phi[g, j, 2, 1, k] * x1
                          + phi[g, j, 2, 2, k] * x2 + (p[g, j, 2, k] * up + q[g, j, 2, k] * ub))
                    x0, x1, x2 = n0, n1, n2
                    xs[g, 0, k], xs[g, 1, k], xs[g, 2, k] = x0, x1, x2
                if o0 >= 0:
                    y[o0, k] = (0.0 + c[g, 0, 0, k] * x0 + c[g, 0, 1, k] * x1
                                + c[g, 0, 2, k] * x2 + d[g, 0, k] * ub)
                if o1 >= 0:
                    y[o1, k] = (0.0 + c[g, 1, 0, k] * x0 + c[g, 1, 1, k] * x1
                                + c[g, 1, 2, k] * x2 + d[g, 1, k] * ub)
                if o2 >= 0:
                    y[o2, k] = (0.0 + c[g, 2, 0, k] * x0 + c[g, 2, 1, k] * x1
                                + c[g, 2, 2, k] * x2 + d[g, 2, k] * ub)
                ups[g, k] = ub


def dt_to_ns(dt_s):
    """Sample intervals in seconds -> integer nanoseconds (the cache key and stamp resolution)."""
    return np.rint(np.asarray(dt_s, dtype=float) * 1e9).astype(np.int64)


_SHARED_STEPS = OrderedDict()
_SHARED_MAX = 1024


def _shared_step(system, dt_ns):
    # One process-wide memo of discretisations, keyed by the matrices themselves: the chain
    # builds the same vestibular and derivative systems for every run (the optimiser's and the
    # tuner's thousands), and a matrix exponential costs more than filtering a whole bag.
    key = (system.method, system.A.shape, system.B.shape, system.A.tobytes(),
           system.B.tobytes(), dt_ns)
    step = _SHARED_STEPS.get(key)
    if step is None:
        step = discretize(system, dt_ns * 1e-9)
        _SHARED_STEPS[key] = step
        if len(_SHARED_STEPS) > _SHARED_MAX:
            _SHARED_STEPS.popitem(last=False)
    else:
        _SHARED_STEPS.move_to_end(key)
    return step


class DiscretizationCache:
    """Discrete matrices of one system for each interval seen, keyed by integer nanoseconds.

    Regularly sampled input needs one entry; jittery stamps a handful. The least recently used
    entry is dropped beyond ``max_entries``.
    """

    def __init__(self, system, max_entries=256):
        self.system = system
        self.max_entries = int(max_entries)
        self._steps = OrderedDict()

    def get(self, dt_ns):
        dt_ns = int(dt_ns)
        step = self._steps.get(dt_ns)
        if step is None:
            step = _shared_step(self.system, dt_ns)
            self._steps[dt_ns] = step
            if len(self._steps) > self.max_entries:
                self._steps.popitem(last=False)
        else:
            self._steps.move_to_end(dt_ns)
        return step

    def stacks(self, dt_ns):
        """Stacked matrices for a block of intervals and the index of each interval's entry.

        Returns ``(Phi, P, Q, index)`` with ``Phi`` of shape (K, n, n) for the K distinct
        intervals and ``index`` of shape (N,) into them.
        """
        dt_ns = np.asarray(dt_ns, dtype=np.int64)
        keys, index = np.unique(dt_ns, return_inverse=True)
        steps = [self.get(k) for k in keys]
        n, m = self.system.n_states, self.system.n_inputs
        if not steps:
            empty = np.zeros((0, n, n)), np.zeros((0, n, m)), np.zeros((0, n, m))
            return (*empty, index.astype(np.int64))
        return (np.stack([s.Phi for s in steps]), np.stack([s.P for s in steps]),
                np.stack([s.Q for s in steps]), index.astype(np.int64).reshape(-1))


@numba.njit(cache=True)
def foh_sample(phi, p, q, c, d, x, u_prev, u, y, propagate):
    """One sample in place: propagate ``x`` over the interval (if asked), then the output.

    The matrices may be FOH or trapezoidal (:func:`discretize`); the recursion is the same.

    ``phi, p, q`` are the 2-D matrices of this sample's interval; ``u`` (m,) the new input;
    ``y`` (p,) receives the output; ``u_prev`` becomes ``u``. Every compiled filter in the
    package goes through this function, so all of them share one recursion.
    """
    n = x.shape[0]
    m = u.shape[0]
    if propagate:
        x_new = np.empty(n)
        for i in range(n):
            acc = 0.0
            for r in range(n):
                acc += phi[i, r] * x[r]
            for r in range(m):
                acc += p[i, r] * u_prev[r] + q[i, r] * u[r]
            x_new[i] = acc
        for i in range(n):
            x[i] = x_new[i]
    for i in range(c.shape[0]):
        acc = 0.0
        for r in range(n):
            acc += c[i, r] * x[r]
        for r in range(m):
            acc += d[i, r] * u[r]
        y[i] = acc
    for r in range(m):
        u_prev[r] = u[r]


@numba.njit(cache=True)
def ss_run(phi, p, q, c, d, index, u, x, u_prev, primed):
    """Compiled recursion over a block of samples; the one kernel for stream and batch.

    Parameters
    ----------
    phi, p, q : ndarray, shapes (K, n, n), (K, n, m), (K, n, m)
        Matrices of the K distinct intervals.
    c, d : ndarray, shapes (p, n), (p, m)
    index : ndarray of int64, shape (N,)
        For sample k, the entry of the interval from sample k-1 to k (unused for the first
        sample of an unprimed filter).
    u : ndarray, shape (N, m)
    x : ndarray, shape (n,)
        State, updated in place.
    u_prev : ndarray, shape (m,)
        Input of the previous sample, updated in place.
    primed : bool
        False before the first sample ever: then the state is not propagated for sample 0.

    Returns
    -------
    y : ndarray, shape (N, p)
    """
    n_samples = u.shape[0]
    y = np.empty((n_samples, c.shape[0]))
    for k in range(n_samples):
        j = index[k]
        foh_sample(phi[j], p[j], q[j], c, d, x, u_prev, u[k], y[k], primed or k > 0)
    return y


_INDEX_ZERO = np.zeros(1, dtype=np.int64)


class StateSpaceFilter:
    """A :class:`ContinuousSystem` applied to sampled input, streaming or in blocks.

    Parameters
    ----------
    system : ContinuousSystem

    Notes
    -----
    Time is given as intervals: ``step(dt_ns, u)`` and ``run(dt_ns, u)``. The very first sample
    after :meth:`reset` has no interval (pass anything; it is ignored).
    """

    def __init__(self, system):
        self.system = system
        self.cache = DiscretizationCache(system)
        self._last_dt_ns = None
        self._last_step = None
        self.reset()

    def reset(self, x0=None):
        """Back to rest (zero state), or to the state ``x0`` (shape (n,))."""
        n, m = self.system.n_states, self.system.n_inputs
        self.x = np.zeros(n) if x0 is None else np.array(x0, dtype=float).reshape(n)
        self.u_prev = np.zeros(m)
        self.primed = False

    def run(self, dt_ns, u):
        """Filter a block.

        Parameters
        ----------
        dt_ns : array_like of int, shape (N,)
            Interval before each sample, nanoseconds (entry 0 ignored before the first sample).
        u : array_like, shape (N, m)

        Returns
        -------
        ndarray, shape (N, p)
        """
        u = np.ascontiguousarray(u, dtype=float).reshape(-1, self.system.n_inputs)
        dt_ns = np.asarray(dt_ns, dtype=np.int64).reshape(-1)
        if dt_ns.shape[0] != u.shape[0]:
            raise InputError(f'{dt_ns.shape[0]} intervals for {u.shape[0]} samples')
        if not self.primed and dt_ns.shape[0]:
            dt_ns = dt_ns.copy()
            dt_ns[0] = dt_ns[1] if dt_ns.shape[0] > 1 else 1
        phi, p, q, index = self.cache.stacks(dt_ns)
        y = ss_run(phi, p, q, self.system.C, self.system.D, index, u, self.x, self.u_prev,
                   self.primed)
        if u.shape[0]:
            self.primed = True
        return y

    def step(self, dt_ns, u):
        """Filter one sample; returns shape (p,).

        Same kernel as :meth:`run`; the matrices of the last interval are kept ready, so a
        regular stream costs one kernel call per sample.
        """
        dt_ns = int(dt_ns) if self.primed else (self._last_dt_ns or 1_000_000)
        if dt_ns != self._last_dt_ns:
            s = self.cache.get(dt_ns)
            self._last_step = (s.Phi[np.newaxis], s.P[np.newaxis], s.Q[np.newaxis])
            self._last_dt_ns = dt_ns
        u = np.asarray(u, dtype=float).reshape(1, self.system.n_inputs)
        y = ss_run(*self._last_step, self.system.C, self.system.D, _INDEX_ZERO, u, self.x,
                   self.u_prev, self.primed)
        self.primed = True
        return y[0]


def bank_entry(b, i):
    """The bank ``b`` (:func:`bank`) for its ``i``-th interval alone."""
    return (np.ascontiguousarray(b[0][:, i:i + 1]), np.ascontiguousarray(b[1][:, i:i + 1]),
            np.ascontiguousarray(b[2][:, i:i + 1])) + tuple(b[3:])


def bank_concat(banks):
    """One bank of the intervals of several (same blocks and copies), in their order."""
    return tuple(np.ascontiguousarray(np.concatenate([b[i] for b in banks], axis=1))
                 for i in range(3)) + tuple(banks[0][3:])
