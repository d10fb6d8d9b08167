"""``washout_graph``: the four nodes in one process, for a one-command live demo.

``vehicle_model`` -> ``washout_filter`` -> ``inverse_kinematics`` -> ``sensation_evaluator``,
talking over the same topics as when they run as separate processes (rclpy has no intra-process
transport, so messages still go through the middleware). Without a ``--params-file`` of its
own the bundled ``config/washout.yaml`` is used (a file given on the command line is applied
after it, so it overrides). ``vehicle_model`` waits until both its subscribers (the washout
filter and the sensation evaluator) are matched, so no sample is lost at the start.

With a scenario that does not loop, the graph stops once the scenario has been played and the
last sample has come through, and prints each occupant's fidelity (MSE of eq. 6 per unit time
and correlation between the perception in the vehicle and in the simulator); otherwise it runs
until Ctrl-C and prints the fidelity then.

Examples::

    washout_graph
    washout_graph --ros-args -p scenario:=fig5 -p rate_hz:=500.0
    washout_graph --ros-args --params-file config/spaag.yaml
"""

import gc
import os
import sys
import time

import numpy as np
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter

from washout_ros.core.errors import WashoutError
from washout_ros.core.fidelity import describe, warnings_for
from washout_ros.nodes import (
    inverse_kinematics,
    sensation_evaluator,
    vehicle_model,
    washout_filter,
)
from washout_ros.nodes.common import (
    EXIT_CONFIG,
    init_or_exit,
    make_executor,
    prime_logging,
    print_help_if_asked,
    release_middleware,
    report_undeclared,
    ShutdownSignals,
    spin_until_shutdown,
    with_default_params,
)
from washout_ros.nodes.inverse_kinematics import InverseKinematicsNode
from washout_ros.nodes.sensation_evaluator import SensationEvaluatorNode
from washout_ros.nodes.vehicle_model import VehicleModelNode
from washout_ros.nodes.washout_filter import WashoutFilterNode

__all__ = ['main', 'build_graph', 'summary', 'with_default_params', 'specs']

#: After the scenario, how long the last samples may take to come through, s (wall clock:
#: this is process control, not signal time).
DRAIN_TIMEOUT_S = 3.0


def specs():
    """The parameters of the four nodes (a ``-p`` override applies to each that has it)."""
    return (vehicle_model.SPECS + washout_filter.specs() + inverse_kinematics.specs()
            + sensation_evaluator.specs())


def build_graph(context=None):
    """The four nodes, in the order of the chain."""
    kwargs = {} if context is None else {'context': context}
    vehicle = VehicleModelNode(parameter_overrides=[
        Parameter('start_after_subscribers', value=2),
        Parameter('start_delay_s', value=0.2)], **kwargs)
    return [vehicle, WashoutFilterNode(**kwargs), InverseKinematicsNode(**kwargs),
            SensationEvaluatorNode(**kwargs)]


def summary(nodes):
    """Text of the end-of-run report."""
    vehicle, washout, ik, evaluator = nodes
    lines = [f'washout_graph: {vehicle.samples_published} vehicle samples published, '
             f'{washout.samples} washed out, {ik.samples} through the inverse kinematics, '
             f'{evaluator.samples} evaluated',
             f'  washout position {np.array2string(washout.washout_position, precision=3)} m',
             '  fidelity, perceived in the vehicle vs in the simulator (MSE per unit time, '
             'eq. 6), beside the platform standing still:']
    fidelity = evaluator.fidelity()
    for o in evaluator.occupants:
        lines.append(f'  {describe(f"{o.name} ({o.role})", fidelity[o.name])}')
    lines += [f'  warning: {w}' for w in warnings_for(fidelity, ik.limited_share)]
    return '\n'.join(lines)


def main(args=None):
    argv = list(sys.argv if args is None else args)
    prog = os.path.basename(argv[0]) if argv else 'washout_graph'
    if print_help_if_asked(argv, __doc__, specs()):
        return 0
    stop = ShutdownSignals().install()
    if stop:                       # Ctrl-C while the imports ran: nothing to stop yet
        stop.ignore_from_now_on()
        return 0
    argv = with_default_params(argv)
    if not init_or_exit(argv, prog):
        stop.ignore_from_now_on()
        return EXIT_CONFIG
    nodes = []
    executor = None
    code = 0
    try:
        nodes = build_graph()
        vehicle, _, _, evaluator = nodes
        report_undeclared(nodes, argv)
        prime_logging()
        gc.collect()
        gc.freeze()
        executor = make_executor()
        for n in nodes:
            executor.add_node(n)
        spin_until_shutdown(executor, lambda: vehicle.finished, stop)
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        spin_until_shutdown(executor, lambda: time.monotonic() > deadline or (
            evaluator.samples + evaluator.pending >= vehicle.samples_published), stop)
    except (WashoutError, ParameterException) as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        code = EXIT_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # the context is still valid here (ShutdownSignals never shuts it down), so the last
        # block is published and the summary printed whatever stopped the loop
        if len(nodes) == 4:
            nodes[3].finish()
            print(summary(nodes), flush=True)
        release_middleware(executor, nodes, code, prog)
        stop.ignore_from_now_on()
    return code


if __name__ == '__main__':
    raise SystemExit(main())
