"""Entry points of the node executables: catch Ctrl-C from the first moment, then import.

Importing a node (numpy, scipy, numba, rclpy, the message packages; on a first run numba also
compiles into its cache) takes seconds. A console script whose target module is the node
imports all of that before ``main`` can install :class:`~washout_ros.nodes.common.
ShutdownSignals`, so a Ctrl-C during start-up (``ros2 launch`` stopped at once, a script that
kills a graph that is still coming up) ended in a ``KeyboardInterrupt`` traceback from the
middle of an import. These entry points import nothing but :mod:`signal` first and record a
SIGINT or SIGTERM that arrives during the imports; ``ShutdownSignals`` takes the request over,
and the node exits 0 without starting.
"""

import signal

__all__ = ['vehicle_model', 'washout_filter', 'inverse_kinematics', 'sensation_evaluator',
           'washout_graph', 'washout_recorder', 'optimizer', 'early_request']

_requested = []


def _record(signum, frame):
    _requested.append(signum)


def _catch():
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _record)


def early_request():
    """The first signal that arrived before the node's own handler was installed, or None."""
    return _requested[0] if _requested else None


def vehicle_model():
    _catch()
    from washout_ros.nodes.vehicle_model import main
    return main()


def washout_filter():
    _catch()
    from washout_ros.nodes.washout_filter import main
    return main()


def inverse_kinematics():
    _catch()
    from washout_ros.nodes.inverse_kinematics import main
    return main()


def sensation_evaluator():
    _catch()
    from washout_ros.nodes.sensation_evaluator import main
    return main()


def washout_graph():
    _catch()
    from washout_ros.nodes.graph import main
    return main()


def washout_recorder():
    _catch()
    from washout_ros.nodes.recorder import main
    return main()


def optimizer():
    _catch()
    from washout_ros.nodes.optimizer import main
    return main()
