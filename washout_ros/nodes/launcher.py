"""Entry points of the node executables: catch Ctrl-C from the first moment, then import.

Importing a node (numpy, scipy, numba, rclpy, the message packages; on a first run numba also
compiles into its cache) takes seconds. A console script whose target module is the node
imports all of that before ``main`` can install :class:`~washout_ros.nodes.common.
ShutdownSignals`, so a Ctrl-C during start-up (``ros2 launch`` stopped at once, a script that
kills a graph that is still coming up) ended in a ``KeyboardInterrupt`` traceback from the
middle of an import. These entry points import nothing but :mod:`signal` first and record a
SIGINT or SIGTERM that arrives during the imports; ``ShutdownSignals`` takes the request over,
and the node exits 0 without starting.

The live executables (the four nodes and ``washout_graph``) also run their linear algebra on one
thread (:func:`single_threaded_maths`) before numpy is imported: the control path's matrices
are 2x2 to 14x14, where BLAS threads only cost. With OpenBLAS' default of a thread per core, a
new sample interval's ``expm`` in ``washout_filter`` took a median 1.8 ms and up to 48 ms on a
loaded 2-core machine (the threads wait for cores the other nodes hold), against 0.17 ms
median on one thread: the largest stall of ``bench/soak.py``. The ``optimizer`` too: its
matrices are as small, and the swarm kernel (numba's threads, one per core) is what needs the
cores; OpenBLAS' threads, woken by the design's ``expm`` of every co-tuning batch, spin on them
after (co-tuning 1,885 against 3,175 evaluations/s with BLAS on one thread, on this 2-core
machine). A value the user has set is kept.

Every entry point prints the stacks of all its Python threads on SIGUSR1 (:mod:`faulthandler`),
to see where a process that does not stop is waiting.
"""

import faulthandler
import os
import signal

__all__ = ['vehicle_model', 'washout_filter', 'inverse_kinematics', 'sensation_evaluator',
           'washout_graph', 'washout_recorder', 'optimizer', 'early_request',
           'single_threaded_maths', 'MATHS_THREADS']

_requested = []


def _record(signum, frame):
    _requested.append(signum)


def _catch():
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _record)
    # ``kill -USR1 <pid>`` prints every Python thread's stack to stderr, also while the main
    # thread is blocked in C (a node that does not stop: what it waits for)
    faulthandler.register(signal.SIGUSR1, all_threads=True)


#: Thread counts of the BLAS and OpenMP runtimes numpy and scipy may load (module doc).
MATHS_THREADS = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def single_threaded_maths(environ=os.environ):
    """One thread for each runtime in :data:`MATHS_THREADS` that ``environ`` does not set;
    returns ``environ``. Takes effect in a process that has not imported numpy yet."""
    for name in MATHS_THREADS:
        environ.setdefault(name, '1')
    return environ


def _live():
    _catch()
    single_threaded_maths()


def early_request():
    """The first signal that arrived before the node's own handler was installed, or None."""
    return _requested[0] if _requested else None


def vehicle_model():
    _live()
    from washout_ros.nodes.vehicle_model import main
    return main()


def washout_filter():
    _live()
    from washout_ros.nodes.washout_filter import main
    return main()


def inverse_kinematics():
    _live()
    from washout_ros.nodes.inverse_kinematics import main
    return main()


def sensation_evaluator():
    _live()
    from washout_ros.nodes.sensation_evaluator import main
    return main()


def washout_graph():
    _live()
    from washout_ros.nodes.graph import main
    return main()


def washout_recorder():
    _catch()
    from washout_ros.nodes.recorder import main
    return main()


def optimizer():
    _catch()
    single_threaded_maths()
    from washout_ros.nodes.optimizer import main
    return main()
