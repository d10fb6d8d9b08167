"""``optimizer``: the optimal washout position from bags, pushed into the running graph.

``ros2 run washout_ros optimizer --ros-args -p bag:=bags/lane_change -p mode:=single
-p task:=drive -p target_node:=washout_filter`` or, the same as plain options,
``optimizer --bag bags/lane_change --mode single --task drive`` (a ``-p`` value wins over the
option of the same name). Steps:

1. Read the ``sensor_msgs/Imu`` topic (``topic``) of every bag (``bag``: one path or a list,
   ``-p "bag:=[a, b]"`` or ``--bag a --bag b``) in bulk.
2. Minimise :class:`washout_ros.core.fitness.WashoutFitness` (eqs. 9-13: ``mode`` single or
   multi, ``task`` drive, command or fire; weights and penalties from the ``optimizer.*``
   group of the parameter files) with ACPSO (``method``: ``acpso``, ``acpso-paper`` or
   ``pso``; :func:`washout_ros.core.optimize.minimize`) over the configured search box (or
   ``platform centre +/- search_half_width_m``), printing the best fitness after every
   iteration. Options left at their "from the config" value (empty, 0, -1) take the
   ``optimizer.*`` parameter of the files. Over several bags the per-bag fitness values are
   summed or the worst is taken (``aggregate``: ``sum`` or ``max``). The box is the cabin
   unless the files set one (:meth:`washout_ros.core.fitness.FitnessSettings.box`).
3. Settle the optimum (:func:`washout_ros.core.optimize.settle`): per coordinate, how much the
   fitness changes over a probe step; a coordinate that changes it by less than
   ``optimizer.flat_tolerance`` of its value at the common position is held at the common
   position (the motion does not determine it), and a coordinate on a wall of the box is
   reported as such (printed with a WARNING, and in both files).
4. Write ``output`` (default ``washout_position.yaml``): a ``ros__parameters`` file holding
   ``washout_position`` under ``/**``, usable as ``--params-file`` by the nodes and, after the
   configuration file, by ``washout_replay``; and ``history`` (default
   ``optimizer_history.json``): best and mean fitness per iteration, evaluations, seed,
   method, result, per-coordinate sensitivity, held and on-bound coordinates and the optimum
   as found. Both are written atomically (temporary file, ``os.replace``). Ctrl-C during
   the search (or SIGTERM) stops it and writes the best position found so far.
5. Unless ``push`` is false, set ``washout_position`` on ``target_node`` through its parameter
   service (:class:`rclpy.parameter_client.AsyncParameterClient`), then read it back and
   compare.

Exit codes: 0 written and (if asked) pushed and confirmed; 1 error (bag, configuration,
options; one line on stderr); 3 written, but no ``target_node`` answered within
``service_timeout_s``; 4 written, but the node refused the value or reported another one;
130 interrupted (the best so far is written).
"""

import argparse
import json
import math
import signal
import sys
import time

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.utilities import remove_ros_args

from washout_ros.bag import BagError, read_imu
from washout_ros.core.chain import config_from_parameters, simulate
from washout_ros.core.errors import ConfigError, WashoutError
from washout_ros.core.fitness import fitness_settings, WashoutFitness
from washout_ros.core.optimize import METHODS, minimize, settle
from washout_ros.nodes.common import (
    init_or_exit,
    params_file_problem,
    rcl_reason,
    ShutdownSignals,
)
from washout_ros.nodes.launcher import early_request
from washout_ros.replay import atomic_write, load_merged_parameters

__all__ = ['OPTIONS', 'AGGREGATES', 'make_fitness', 'optimise', 'push_position',
           'write_result', 'settle_position', 'settled_lines', 'main', 'EXIT_OK', 'EXIT_ERROR',
           'EXIT_NO_NODE', 'EXIT_REFUSED', 'EXIT_INTERRUPTED']

EXIT_OK, EXIT_ERROR, EXIT_NO_NODE, EXIT_REFUSED, EXIT_INTERRUPTED = 0, 1, 3, 4, 130
#: ``aggregate`` option -> WashoutFitness's name
AGGREGATES = {'sum': 'sum', 'max': 'worst', 'worst': 'worst'}

#: name -> (default, description); each is a ROS parameter and a ``--name`` option.
OPTIONS = {
    'bag': ([], 'bag folder(s) to optimise over (one path or a list)'),
    'topic': ('vehicle/imu', 'sensor_msgs/Imu topic of the vehicle motion'),
    'params_file': ([], 'parameter file(s) of the simulator, later ones override (default: '
                        'the bundled config/washout.yaml)'),
    'mode': ('', 'single (eq. 9) or multi (eqs. 10-13) occupant fitness (empty: the '
                 "config's optimizer.mode)"),
    'task': ('', 'training task (drive, command, fire): picks the master crew member (empty: '
                 'optimizer.task)'),
    'aggregate': ('sum', 'over several bags: sum, or max (worst case) of the fitness'),
    'method': ('', f'optimiser: {", ".join(METHODS)} (empty: optimizer.method)'),
    'max_iter': (0, 'iterations after the initial swarm (0: optimizer.max_iter)'),
    'max_evals': (0, 'fitness evaluations at most (0: optimizer.max_evals)'),
    'swarm_size': (0, 'particles (0: optimizer.swarm_size)'),
    'seed': (-1, 'random seed (-1: optimizer.seed)'),
    'search_half_width_m': (0.0, 'half width of the search box around the platform centre, m '
                                 '(0: optimizer.search_lower_m/upper_m, default the cabin)'),
    'output': ('washout_position.yaml', 'result as a ros__parameters YAML'),
    'history': ('optimizer_history.json', 'fitness history as JSON'),
    'push': (True, 'set washout_position on target_node after the search'),
    'target_node': ('washout_filter', 'node whose washout_position is set'),
    'service_timeout_s': (5.0, "how long to wait for the target node's parameter service, s"),
}


def make_fitness(config, trajectories, settings, aggregate='sum'):
    """The vectorised fitness ``(n, 3) positions, m -> (n,)`` over every trajectory.

    :class:`washout_ros.core.fitness.WashoutFitness` with ``settings.mode`` and
    ``settings.task``; ``aggregate`` ``sum`` or ``max`` (its ``worst``) over trajectories.
    """
    if aggregate not in AGGREGATES:
        raise ConfigError(f'aggregate must be one of {", ".join(AGGREGATES)}, got {aggregate!r}')
    return WashoutFitness(config, trajectories, settings.mode, settings.task,
                          aggregate=AGGREGATES[aggregate], settings=settings)


def optimise(fitness, settings, lower, upper, progress=None):
    """Search the washout position; returns :class:`~washout_ros.core.optimize.OptimizeResult`.

    ``settings`` gives the method and budget (``method``, ``max_iter``, ``max_evals``,
    ``swarm_size``, ``seed``); ``lower``, ``upper`` (3,) the box, m from the CG.
    ``progress(iteration, best_x, best_f)`` is called after each iteration. A Ctrl-C returns
    the best so far (its ``message`` says so).
    """
    return minimize(fitness, lower, upper, method=settings.method,
                    swarm_size=settings.swarm_size, max_iter=settings.max_iter,
                    max_evals=max(settings.max_evals, settings.swarm_size), seed=settings.seed,
                    callback=progress)


def fidelity_report(config, trajectories, names, position):
    """Per bag, at the common position and at ``position``: each occupant's fidelity beside
    the platform standing still (``Fidelity.as_dict``), the limited share and the report's
    lines (:meth:`~washout_ros.core.chain.SimulationResult.summary`)."""
    out = {}
    for name, (stamps, f, w) in zip(names, trajectories):
        doc = {}
        for where, r in (('common', config.common_washout_position_m), ('optimum', position)):
            sim = simulate(config, stamps, f, w, r)
            doc[where] = {'washout_position_m': [float(v) for v in r],
                          'fidelity': {n: fid.as_dict() for n, fid in sim.fidelity.items()},
                          'limited_share': sim.limited_share, 'summary': sim.summary()}
        out[str(name)] = doc
    return out


AXES = ('x', 'y', 'z')


def settle_position(fitness, settings, result, lower, upper):
    """The optimum as applied: :func:`~washout_ros.core.optimize.settle` about the common
    position with the ``optimizer.flat_tolerance`` and ``sensitivity_step`` of ``settings``."""
    return settle(fitness, result.x, lower, upper, fitness.common_position_m,
                  settings.flat_tolerance, settings.sensitivity_step)


def settled_lines(settled, lower, upper, tolerance):
    """What the settled optimum means, in lines for the console and the YAML."""
    lines = ['sensitivity (change of the fitness over a probe step, share of its value at the '
             'common position): ' + ', '.join(f'{a} {v:.3g}' for a, v in
                                               zip(AXES, settled.sensitivity))]
    held = [a for a, h in zip(AXES, settled.held) if h]
    if held:
        lines.append(f'{", ".join(held)} held at the common position: the fitness changes by '
                     f'less than {tolerance:g} of its value along it (the motion does not '
                     'determine it)')
    for i, side in enumerate(settled.on_bound):
        if side:
            wall = (lower if side == 'lower' else upper)[i]
            lines.append(f'{AXES[i]} is on the {side} bound of the search box ({wall:.3f} m): '
                         'the fitness would go further, so this is where the box stopped it; '
                         'the box is the cabin unless optimizer.search_lower_m / '
                         'search_upper_m set it')
    return lines


def _yaml_text(position, comments):
    x, y, z = (repr(float(v)) for v in position)
    head = ''.join(f'# {c}\n' for c in comments)
    return (f'{head}/**:\n  ros__parameters:\n'
            f'    washout_position: [{x}, {y}, {z}]\n')


def write_result(result, settled, output, history, info, notes=()):
    """Write the YAML and the JSON history atomically (see the module docstring).

    The position written is the settled one (``settled.x``); the history keeps the optimum as
    found beside it."""
    atomic_write(output, _yaml_text(settled.x, [f'washout_ros optimizer: {info["summary"]}',
                                                *notes]))
    doc = {**info, 'washout_position_m': [float(v) for v in settled.x],
           'optimum_as_found_m': [float(v) for v in result.x], **settled.as_dict(AXES),
           'fitness': float(settled.fun), 'nfev': int(result.nfev + settled.nfev),
           'nit': int(result.nit),
           'message': result.message, 'method': result.method, 'seed': result.seed,
           'history_best': [float(v) for v in result.history_best],
           'history_mean': [None if not np.isfinite(v) else float(v)
                            for v in result.history_mean]}
    atomic_write(history, json.dumps(doc, indent=2) + '\n')


def _spin_until(node, future, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not future.done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    return future.done()


def push_position(node, target, position, timeout_s=5.0):
    """Set ``washout_position`` on ``target`` and read it back.

    Returns
    -------
    (int, str)
        An exit code (:data:`EXIT_OK`, :data:`EXIT_NO_NODE`, :data:`EXIT_REFUSED`) and what
        happened, in one line.
    """
    value = [float(v) for v in position]
    client = AsyncParameterClient(node, target)
    if not client.wait_for_services(timeout_sec=timeout_s):
        return EXIT_NO_NODE, (f'no node {target!r} is running (no parameter service within '
                              f'{timeout_s:g} s); the result is written, pass it with '
                              '--params-file or run the optimizer again with the graph up')
    future = client.set_parameters([Parameter('washout_position', value=value)])
    if not _spin_until(node, future, timeout_s):
        return EXIT_NO_NODE, f'{target} did not answer the set within {timeout_s:g} s'
    answer = future.result().results[0]
    if not answer.successful:
        return EXIT_REFUSED, f'{target} refused washout_position={value}: {answer.reason}'
    future = client.get_parameters(['washout_position'])
    if not _spin_until(node, future, timeout_s):
        return EXIT_REFUSED, f'{target} did not answer the read-back within {timeout_s:g} s'
    got = list(future.result().values[0].double_array_value)
    if got != value:
        return EXIT_REFUSED, f'{target} reports washout_position={got}, not {value}'
    return EXIT_OK, f'{target}: washout_position set to {value} and read back'


def _cli_parser():
    parser = argparse.ArgumentParser(
        prog='optimizer', description='Optimal washout position from bags (ACPSO), written as '
        'a parameter file and pushed to the running washout_filter. Every option is also a '
        'ROS parameter (--ros-args -p name:=value), which wins.')
    for name, (default, help_) in OPTIONS.items():
        flag = '--' + name.replace('_', '-')
        if isinstance(default, list):
            parser.add_argument(flag, dest=name, action='append', default=None, help=help_)
        elif isinstance(default, bool):
            parser.add_argument(flag, dest=name, default=None,
                                type=lambda s: s.lower() in ('1', 'true', 'yes'),
                                help=f'{help_} (true/false)')
        else:
            parser.add_argument(flag, dest=name, type=type(default), default=None, help=help_)
    return parser


class OptimizerNode(Node):
    """Holds the parameters (ROS ``-p`` over the plain options) and the parameter client."""

    def __init__(self, cli_values, **kwargs):
        super().__init__('optimizer', **kwargs)
        for name, (default, description) in OPTIONS.items():
            value = cli_values.get(name)
            value = default if value is None else value
            descriptor = ParameterDescriptor(description=description,
                                             dynamic_typing=isinstance(default, list))
            if isinstance(default, list) and not value:
                # an empty list has no ROS type; '' stands for "none given"
                value = ''
            self.declare_parameter(name, value, descriptor)

    def option(self, name):
        value = self.get_parameter(name).value
        if isinstance(OPTIONS[name][0], list):
            if value in ('', None):
                return []
            return [value] if isinstance(value, str) else [str(v) for v in value]
        return value


def _read(bags, topic):
    out = []
    for bag in bags:
        series = read_imu(bag, topic)
        if len(series.stamp_ns) < 2:
            raise BagError(f'{bag}: topic {topic} has too few messages to optimise over')
        out.append((series.stamp_ns, series.specific_force, series.angular_velocity))
    return out


def _settings(node, params):
    """FitnessSettings of the config's ``optimizer.*`` group, overridden by the options given."""
    settings = fitness_settings(params)
    changes = {}
    for name in ('mode', 'task', 'method'):
        if node.option(name):
            changes[name] = node.option(name)
    for name in ('max_iter', 'max_evals', 'swarm_size'):
        if node.option(name) > 0:
            changes[name] = node.option(name)
    if node.option('seed') >= 0:
        changes['seed'] = node.option('seed')
    if node.option('method') and node.option('method') not in METHODS:
        raise ConfigError(f'method must be one of {", ".join(METHODS)}, got '
                          f'{node.option("method")!r}')
    return settings.replace(**changes) if changes else settings


def _run(node):
    o = node.option
    bags = o('bag')
    if not bags:
        raise ConfigError('no bag given: pass --bag PATH or -p bag:=PATH (a bag folder)')
    if o('aggregate') not in AGGREGATES:
        raise ConfigError(f'aggregate must be sum or max, got {o("aggregate")!r}')
    params = load_merged_parameters(o('params_file'))
    config = config_from_parameters(params)
    settings = _settings(node, params)
    trajectories = _read(bags, o('topic'))
    fitness = make_fitness(config, trajectories, settings, o('aggregate'))
    lower, upper = fitness.lower, fitness.upper
    half = o('search_half_width_m')
    if half < 0 or not math.isfinite(half):
        raise ConfigError(f'search_half_width_m must be >= 0, got {half}')
    if half > 0:
        centre = config.common_washout_position_m
        lower, upper = centre - half, centre + half
    total_s = sum((s[-1] - s[0]) * 1e-9 for s, _, _ in trajectories)
    print(f'optimizer: {len(bags)} bag(s), {total_s:.1f} s of motion; {settings.method}, mode '
          f'{settings.mode}, task {settings.task}, aggregate {o("aggregate")}; box '
          f'{np.round(lower, 3).tolist()} .. {np.round(upper, 3).tolist()} m', flush=True)
    started = time.monotonic()

    def progress(k, best_x, best_f):
        print(f'optimizer: iteration {k}/{settings.max_iter}: best fitness {best_f:.6g} at '
              f'{np.round(best_x, 4).tolist()} m ({fitness.evaluations} evaluations, '
              f'{time.monotonic() - started:.1f} s)', flush=True)

    common = float(fitness(config.common_washout_position_m[None, :])[0])
    result = optimise(fitness, settings, lower, upper, progress)
    _INTERRUPTS.armed = False
    settled = settle_position(fitness, settings, result, lower, upper)
    notes = settled_lines(settled, lower, upper, settings.flat_tolerance)
    interrupted = 'interrupt' in result.message.lower() or _INTERRUPTS.count > 0
    info = {'bags': bags, 'topic': o('topic'), 'mode': settings.mode, 'task': settings.task,
            'aggregate': o('aggregate'), 'params_files': o('params_file'),
            'search_lower_m': np.asarray(lower).tolist(),
            'search_upper_m': np.asarray(upper).tolist(),
            'common_washout_position_m': config.common_washout_position_m.tolist(),
            'fitness_at_common_position': common,
            'summary': f'{settings.method} over {", ".join(bags)} ({settings.mode}, '
                       f'{settings.task}); {result.message}'}
    info['fidelity'] = fidelity_report(config, trajectories, bags, settled.x)
    write_result(result, settled, o('output'), o('history'), info, notes)
    for line in notes:
        print(f'optimizer: {"WARNING " if "bound" in line else ""}{line}', flush=True)
    print(f'optimizer: best washout_position {np.round(settled.x, 4).tolist()} m, fitness '
          f'{settled.fun:.6g} (common position: {common:.6g}); wrote {o("output")} and '
          f'{o("history")}', flush=True)
    for bag, doc in info['fidelity'].items():
        for where in ('common', 'optimum'):
            for line in doc[where]['summary']:
                print(f'optimizer: {bag}, {where}: {line}', flush=True)
    if interrupted:
        print('optimizer: interrupted; the best position so far is written, nothing pushed',
              file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    if not o('push'):
        return EXIT_OK
    code, message = push_position(node, o('target_node'), settled.x, o('service_timeout_s'))
    if _INTERRUPTS.count:
        print('optimizer: interrupted while pushing; the result is written', file=sys.stderr,
              flush=True)
        return EXIT_INTERRUPTED
    print(f'optimizer: {message}', file=sys.stdout if code == EXIT_OK else sys.stderr,
          flush=True)
    return code


class _Interrupts:
    """SIGINT and SIGTERM: the first one during the search stops it, nothing else raises.

    The search stops by ``KeyboardInterrupt`` (``minimize`` turns it into "return the best so
    far"). Any later signal (``ros2 launch`` and the terminal both send SIGINT, 50 ms apart)
    or any signal once the search is over only counts: raised while the result is being
    written or pushed, it would interrupt the write or print a traceback.
    """

    def __init__(self):
        self.count = 0
        self.armed = True

    def install(self):
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self)
        return self

    def __call__(self, signum, frame):
        self.count += 1
        if self.count == 1 and self.armed:
            raise KeyboardInterrupt


#: The signal handler of the running ``main`` (module level: ``_run`` disarms it).
_INTERRUPTS = _Interrupts()


def main(args=None):
    """Console script / ``ros2 run`` entry; returns the exit code (see the module docstring)."""
    global _INTERRUPTS
    argv = sys.argv if args is None else args
    # a parameter file that cannot be used: one line, before rclpy's argument parser raises
    reason = params_file_problem(argv)
    if reason is not None:
        print(f'optimizer: error: {reason}', file=sys.stderr)
        return EXIT_ERROR
    try:
        user_args = remove_ros_args(argv)[1:]
    except RuntimeError as exc:
        print(f'optimizer: error: {rcl_reason(exc)}', file=sys.stderr)
        return EXIT_ERROR
    cli = _cli_parser().parse_args(user_args)
    # No rclpy signal handler: Ctrl-C (and SIGTERM: a launch file stopping, kill) must reach
    # the search as one KeyboardInterrupt, which minimize() turns into "stop and return the
    # best so far" (_Interrupts).
    _INTERRUPTS = _Interrupts().install()
    if early_request() is not None:
        ShutdownSignals.ignore_from_now_on()
        print('optimizer: interrupted before anything was evaluated; nothing written',
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if not init_or_exit(argv, 'optimizer'):
        ShutdownSignals.ignore_from_now_on()
        return EXIT_ERROR
    node = None
    try:
        node = OptimizerNode(vars(cli))
        return _run(node)
    except (BagError, WashoutError, ParameterException) as exc:
        print(f'optimizer: error: {exc}', file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:
        print(f'optimizer: error: {exc.filename}: {exc.strerror}', file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print('optimizer: interrupted before anything was evaluated; nothing written',
              file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        ShutdownSignals.ignore_from_now_on()


if __name__ == '__main__':
    raise SystemExit(main())
