"""Fault detection on a sample stream and the smooth fade of the platform to neutral.

Pure logic (no clock, no ROS): times arrive as integer nanoseconds. The live
``inverse_kinematics`` node, which owns the actuators, runs a :class:`FaultMonitor` on its input
and, on a fault, a :class:`NeutralFade` from wherever the platform is; both are documented on
the node as well.

Fault conditions (:class:`FaultMonitor`)
---------------------------------------
``timeout``
    no valid sample for ``input_timeout_ns`` of the receiver's clock (a publisher that
    disappeared, a dead upstream node);
``gap``
    a sample whose stamp is more than ``max_gap_ns`` after the last valid one, or more than
    ``max_gap_ns`` before it (a time base that jumped: a bag restarted, a clock reset);
``invalid``
    ``max_invalid`` invalid samples in a row (NaN/Inf, unusable quaternion, a stamp that
    repeats or steps back by at most ``max_gap_ns``). A single invalid sample is only dropped.

Fade shape (:class:`NeutralFade`)
---------------------------------
Raised cosine from the start value ``x0`` to the neutral value ``xn`` over ``T``:

.. math::

    x(t) = x_n + (x_0 - x_n) \\, \\tfrac{1}{2}\\left(1 + \\cos\\frac{\\pi t}{T}\\right),
    \\quad 0 \\le t \\le T,

zero velocity at both ends, peak rate :math:`\\pi |x_0 - x_n| / (2T)` at :math:`t = T/2`. The
node fades the six actuator *lengths* this way (each actuator moves monotonically, and every
intermediate length lies between two feasible ones, so inside the limits), and turns them into
poses by forward kinematics. The same raised cosine (:func:`raised_cosine`) weights the command
back in on resumption.
"""

import math

import numpy as np

from washout_ros.core.errors import ConfigError

__all__ = ['raised_cosine', 'NeutralFade', 'FaultMonitor', 'OK', 'DROP', 'FAULT',
           'FAULT_REASONS', 'DEFAULT_MAX_GAP_S']

#: Default stamp jump (forward or back) that resets the washout filter and faults the actuator
#: side, s: 25 samples at 100 Hz, far beyond any scheduling jitter, and short enough that a
#: lost publisher is noticed before the platform has integrated a stale command for long.
DEFAULT_MAX_GAP_S = 0.25

#: :meth:`FaultMonitor.sample` verdicts.
OK, DROP, FAULT = 'ok', 'drop', 'fault'
#: The fault reasons, in the words the diagnostics use.
FAULT_REASONS = ('timeout', 'gap', 'invalid')


def raised_cosine(u):
    """``0.5 (1 - cos(pi u))`` for ``u`` clipped to [0, 1]: 0 -> 1 with zero slope at the ends.
    """
    u = 0.0 if not u > 0.0 else 1.0 if u > 1.0 else u
    return 0.5 * (1.0 - math.cos(math.pi * u))


class NeutralFade:
    """The raised-cosine fade from ``start`` to ``neutral`` (module doc).

    Parameters
    ----------
    start : array_like, shape (n,)
        Value at the fault (e.g. six actuator lengths, m, or a pose); must be finite.
    duration_ns : int
        Fade time ``T``, ns (> 0).
    neutral : array_like, shape (n,), optional
        End value (default zeros: the neutral pose).
    """

    def __init__(self, start, duration_ns, neutral=None):
        x0 = np.array(start, dtype=float).reshape(-1)
        xn = np.zeros_like(x0) if neutral is None else np.array(neutral, dtype=float).ravel()
        if x0.shape != xn.shape or not (np.all(np.isfinite(x0)) and np.all(np.isfinite(xn))):
            raise ConfigError(f'start {start!r} and neutral {neutral!r} must be finite arrays of '
                              'the same length')
        if not int(duration_ns) > 0:
            raise ConfigError(f'fade duration {duration_ns} ns; give a positive duration')
        self.start = x0
        self.neutral = xn
        self.duration_ns = int(duration_ns)

    def value(self, elapsed_ns):
        """Value (n,) at ``elapsed_ns`` since the fault (exactly ``neutral`` from ``T`` on)."""
        if elapsed_ns >= self.duration_ns:
            return self.neutral.copy()
        return self.neutral + (self.start - self.neutral) * (
            1.0 - raised_cosine(elapsed_ns / self.duration_ns))

    def done(self, elapsed_ns):
        return elapsed_ns >= self.duration_ns

    def peak_rate(self):
        """Largest rate along the fade, (n,), units of the value per second."""
        return np.abs(self.start - self.neutral) * math.pi / (2.0 * self.duration_ns * 1e-9)


class FaultMonitor:
    """Classifies the samples of one stream and raises the faults of the module doc.

    Parameters
    ----------
    input_timeout_ns, max_gap_ns : int
        See the module doc (> 0).
    max_invalid : int
        Invalid samples in a row that make a fault (>= 1).

    Attributes
    ----------
    last_stamp_ns : int or None
        Stamp of the last valid sample (after a ``gap`` fault: of the sample that jumped, the
        new time base).
    reason : str or None
        Reason of the last fault.
    """

    def __init__(self, input_timeout_ns, max_gap_ns, max_invalid):
        if not (int(input_timeout_ns) > 0 and int(max_gap_ns) > 0 and int(max_invalid) >= 1):
            raise ConfigError('input_timeout, max_gap must be positive and max_invalid >= 1, got '
                              f'{input_timeout_ns}, {max_gap_ns}, {max_invalid}')
        self.input_timeout_ns = int(input_timeout_ns)
        self.max_gap_ns = int(max_gap_ns)
        self.max_invalid = int(max_invalid)
        self.last_stamp_ns = None
        self.last_valid_clock_ns = None
        self.invalid_run = 0
        self.reason = None

    def sample(self, stamp_ns, valid, clock_ns):
        """Verdict on one sample: ``OK`` (use it), ``DROP`` or ``FAULT`` (see :attr:`reason`).

        ``valid`` is False for a sample whose content is unusable (NaN/Inf); its stamp is then
        not looked at. ``clock_ns`` is the receiver's clock at arrival (for the timeout).
        """
        if valid and self.last_stamp_ns is not None:
            d = stamp_ns - self.last_stamp_ns
            if d > self.max_gap_ns or d < -self.max_gap_ns:
                # the sample starts a new time base; it is not used itself
                self.last_stamp_ns = stamp_ns
                self.last_valid_clock_ns = clock_ns
                self.invalid_run = 0
                self.reason = 'gap'
                return FAULT
            valid = d > 0
        if not valid:
            self.invalid_run += 1
            if self.invalid_run >= self.max_invalid:
                self.invalid_run = 0
                self.reason = 'invalid'
                return FAULT
            return DROP
        self.last_stamp_ns = stamp_ns
        self.last_valid_clock_ns = clock_ns
        self.invalid_run = 0
        return OK

    def timed_out(self, clock_ns):
        """Whether no valid sample came for ``input_timeout_ns`` (never before the first one).
        """
        t = self.last_valid_clock_ns
        if t is not None and clock_ns - t > self.input_timeout_ns:
            self.reason = 'timeout'
            # one fault per silence: the next valid sample restarts the watch
            self.last_valid_clock_ns = None
            return True
        return False
