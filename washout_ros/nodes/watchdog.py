"""A last-resort exit that works while the interpreter is stuck in C: :func:`exit_later`.

Why it exists: stopping a node ends with the middleware's own teardown (the executor lets go of
its entities, the node and then the Fast DDS participant are destroyed). rclpy makes those calls
holding the GIL, and Fast DDS 2.14 (the Jazzy wheels') now and then deadlocks there when other
participants leave at the same moment (README, *Shutdown tests*, has the native stacks). Then
no Python code runs again in the process: a Python thread or signal handler cannot end it,
and SIGINT/SIGTERM are only recorded. ``ros2 launch`` would wait its ``sigterm_timeout``,
then SIGTERM, then SIGKILL it, and report it dead.

:func:`exit_later` arms two POSIX timers (``timer_create`` with ``SIGEV_THREAD``, through
ctypes): on expiry the C library starts a thread that calls a C function directly, without
the GIL. The first prints the message to stderr (``warnx``: "<program>: <message>"), the
second ends the process with the given exit code (``_exit``, which runs no Python code,
no atexit handler and no C++ destructor: those are what could hang). Disarmed in time, it
does nothing. Where the C library has no ``timer_create`` (not Linux), it arms nothing.
"""

import ctypes
import ctypes.util

__all__ = ['exit_later', 'CLOCK_MONOTONIC', 'SIGEV_THREAD']

CLOCK_MONOTONIC = 1
SIGEV_THREAD = 2
#: The message is printed this long before the exit, so that it is out when the process ends.
_MESSAGE_LEAD_S = 0.2
#: ``sizeof(struct sigevent)`` on Linux, every architecture.
_SIGEVENT_SIZE = 64


class _SigEvent(ctypes.Structure):
    # struct sigevent for SIGEV_THREAD: sigval, signo, notify, then the union's
    # _sigev_thread {function, attribute}, padded to the full size timer_create reads
    _fields_ = [('value', ctypes.c_void_p), ('signo', ctypes.c_int),
                ('notify', ctypes.c_int), ('function', ctypes.c_void_p),
                ('attribute', ctypes.c_void_p),
                ('pad', ctypes.c_byte * (_SIGEVENT_SIZE - 8 - 3 * ctypes.sizeof(
                    ctypes.c_void_p)))]


class _TimeSpec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [('it_interval', _TimeSpec), ('it_value', _TimeSpec)]


def _libc():
    """The C library with timer_create (in libc since glibc 2.34, in librt before), or None."""
    for name in (None, ctypes.util.find_library('rt')):
        try:
            lib = ctypes.CDLL(name, use_errno=True)
            lib.timer_create, lib.timer_settime, lib.timer_delete, lib.warnx, lib._exit
        except (OSError, AttributeError):
            continue
        return lib
    return None


def _timer(lib, function, argument, seconds):
    event = _SigEvent(value=argument, notify=SIGEV_THREAD,
                      function=ctypes.cast(function, ctypes.c_void_p).value)
    timer = ctypes.c_void_p()
    if lib.timer_create(CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        return None
    whole = int(seconds)
    spec = _ITimerSpec(it_value=_TimeSpec(whole, int(round((seconds - whole) * 1e9))))
    if lib.timer_settime(timer, 0, ctypes.byref(spec), None) != 0:
        lib.timer_delete(timer)
        return None
    return timer


#: What armed timers point at, kept until they are disarmed (a timer that fires reads it).
_ARMED = {}


def exit_later(seconds, code, message):
    """In ``seconds`` (> 0.2), print ``message`` to stderr and end the process with ``code``,
    whatever the interpreter is doing; returns a callable that disarms it (idempotent).

    ``message`` is printed as given (a ``%`` in it too).
    """
    lib = _libc()
    if lib is None:
        return lambda: None
    text = ctypes.create_string_buffer(message.replace('%', '%%').encode('utf-8', 'replace'))
    timers = [_timer(lib, lib.warnx, ctypes.addressof(text), seconds - _MESSAGE_LEAD_S),
              _timer(lib, lib._exit, int(code) & 0xFF, seconds)]
    key = ctypes.addressof(text)
    _ARMED[key] = text

    def disarm():
        while timers:
            timer = timers.pop()
            if timer is not None:
                lib.timer_delete(timer)
        _ARMED.pop(key, None)

    return disarm
