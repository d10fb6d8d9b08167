"""``optimizer``: the optimal washout position (and cueing tuning) from bags, pushed live.

``ros2 run washout_ros optimizer --ros-args -p bag:=bags/lane_change -p mode:=single
-p task:=drive -p target_node:=washout_filter`` or, the same as plain options,
``optimizer --bag bags/lane_change --mode single --task drive`` (a ``-p`` value wins over the
option of the same name). Steps:

1. Read the ``sensor_msgs/Imu`` topic (``topic``) of every bag (``bag``: one path or a list,
   ``-p "bag:=[a, b]"`` or ``--bag a --bag b``) in bulk.
2. Minimise the fitness of what ``tune`` names (``optimizer.tune``; by default the washout
   position alone, :class:`washout_ros.core.fitness.WashoutFitness`, eqs. 9-13: ``mode``
   single or multi, ``task`` drive, command or fire; weights and penalties from the
   ``optimizer.*`` group of the parameter files; with cueing parameters too, co-tuning,
   :class:`washout_ros.core.tuning.TuningFitness`, its chain runs in this process or on Dask:
   ``workers``, ``scheduler``, :mod:`washout_ros.cluster`) with ACPSO (``method``:
   ``acpso``, ``acpso-paper`` or ``pso``; :func:`washout_ros.core.optimize.minimize`) over the
   configured search box (or ``platform centre +/- search_half_width_m``), printing the best
   fitness after every iteration with an ETA. Options left at their "from the config" value
   (empty, 0, -1) take the ``optimizer.*`` parameter of the files. Over several bags the
   per-bag fitness values are summed or the worst is taken (``aggregate``: ``sum`` or
   ``max``). The box is the cabin unless the files set one
   (:meth:`washout_ros.core.fitness.FitnessSettings.box`).
3. Settle the optimum (:func:`washout_ros.core.optimize.settle`): per coordinate, how much the
   fitness changes over a probe step; a coordinate that changes it by less than
   ``optimizer.flat_tolerance`` of its value at the common position is held at the common
   position (the motion does not determine it), and a coordinate on a wall of the box is
   reported as such (printed with a WARNING, and in both files).
4. Write ``output`` (default ``washout_position.yaml``): a ``ros__parameters`` file holding
   every tuned parameter (``washout_position`` and, co-tuning, the cueing parameters) under
   ``/**``, usable as ``--params-file`` by the nodes and, after the
   configuration file, by ``washout_replay``; and ``history`` (default
   ``optimizer_history.json``): best and mean fitness per iteration, evaluations, seed,
   method, result, per-coordinate sensitivity, held and on-bound coordinates and the optimum
   as found. Both are written atomically (temporary file, ``os.replace``). Ctrl-C during
   the search (or SIGTERM) stops it and writes the best position found so far.
5. Unless ``push`` is false, set every tuned parameter on ``target_node`` in one atomic set
   through its parameter service (:class:`rclpy.parameter_client.AsyncParameterClient`), so
   that the node crossfades to the new tuning once, then read them back and compare.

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
from washout_ros.cluster import open_evaluator
from washout_ros.core.chain import config_from_parameters, simulate
from washout_ros.core.errors import ConfigError, WashoutError
from washout_ros.core.fitness import fitness_settings
from washout_ros.core.optimize import keep_if_not_better, METHODS, minimize, settle
from washout_ros.core.tuning import TuningFitness
from washout_ros.nodes.common import (
    answered,
    init_or_exit,
    params_file_problem,
    rcl_reason,
    release_middleware,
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
    'tune': ([], 'parameters to tune (empty: optimizer.tune, by default washout_position): '
                 'washout_position and any washout filter cueing parameter (tilt.scale, '
                 'translation.cutoff_rad_s, ...: every axis; tilt.scale[1]: one)'),
    'search_half_width_m': (0.0, 'half width of the search box around the platform centre, m '
                                 '(0: optimizer.search_lower_m/upper_m, default the cabin)'),
    'workers': (1, 'co-tuning: Dask worker processes on this machine (1: in this process)'),
    'scheduler': ('', 'co-tuning: address of a running Dask scheduler (tcp://host:8786) to '
                      'run the chain on instead'),
    'output': ('washout_position.yaml', 'result as a ros__parameters YAML'),
    'history': ('optimizer_history.json', 'fitness history as JSON'),
    'push': (True, 'set washout_position on target_node after the search'),
    'target_node': ('washout_filter', 'node whose washout_position is set'),
    'service_timeout_s': (5.0, "how long to wait for the target node's parameter service, s"),
}


def make_fitness(params, trajectories, settings, aggregate='sum', evaluator=None):
    """The vectorised fitness ``(n, D) -> (n,)`` of the coordinates ``settings.tune`` names,
    over every trajectory: :class:`washout_ros.core.tuning.TuningFitness` (the washout
    position alone runs the compiled kernel of :class:`~washout_ros.core.fitness
    .WashoutFitness`) with ``settings.mode`` and ``settings.task``; ``aggregate`` ``sum`` or
    ``max`` (its ``worst``) over trajectories; ``evaluator`` runs co-tuning's chain (in this
    process, or on Dask: :mod:`washout_ros.cluster`).
    """
    if aggregate not in AGGREGATES:
        raise ConfigError(f'aggregate must be one of {", ".join(AGGREGATES)}, got {aggregate!r}')
    return TuningFitness(params, trajectories, settings.mode, settings.task,
                         aggregate=AGGREGATES[aggregate], settings=settings,
                         evaluator=evaluator)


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


def fidelity_report(config, trajectories, names, position, tuned_config=None):
    """Per bag, at the common position and at ``position`` (with ``tuned_config``, default
    ``config``): each occupant's fidelity beside the platform standing still
    (``Fidelity.as_dict``), the limited share and the report's lines
    (:meth:`~washout_ros.core.chain.SimulationResult.summary`)."""
    out = {}
    for name, (stamps, f, w) in zip(names, trajectories):
        doc = {}
        for where, c, r in (('common', config, config.common_washout_position_m),
                            ('optimum', tuned_config or config, position)):
            sim = simulate(c, stamps, f, w, r)
            doc[where] = {'washout_position_m': [float(v) for v in r],
                          'fidelity': {n: fid.as_dict() for n, fid in sim.fidelity.items()},
                          'limited_share': sim.limited_share, 'summary': sim.summary()}
        out[str(name)] = doc
    return out


def settle_position(fitness, settings, result, lower, upper):
    """The optimum as applied: :func:`~washout_ros.core.optimize.settle` about the fitness's
    reference point (the common position; the configured value of a cueing parameter) with
    the ``optimizer.flat_tolerance`` and ``sensitivity_step`` of ``settings``."""
    return settle(fitness, result.x, lower, upper, fitness.reference_point,
                  settings.flat_tolerance, settings.sensitivity_step)


def _short(label):
    return {'washout_position[0]': 'x', 'washout_position[1]': 'y',
            'washout_position[2]': 'z'}.get(label, label)


def settled_lines(settled, lower, upper, tolerance, labels):
    """What the settled optimum means, in lines for the console and the YAML."""
    names = [_short(a) for a in labels]
    lines = ['sensitivity (change of the fitness over a probe step, share of its value at the '
             'common position): ' + ', '.join(f'{a} {v:.3g}' for a, v in
                                               zip(names, settled.sensitivity))]
    held = [a for a, h in zip(names, settled.held) if h]
    if held:
        lines.append(f'{", ".join(held)} held at the common position (a cueing parameter: at '
                     f'its configured value): the fitness changes by less than {tolerance:g} '
                     'of its value along it (the motion does not determine it)')
    for i, side in enumerate(settled.on_bound):
        if side:
            wall = (lower if side == 'lower' else upper)[i]
            where = ('the box is the cabin unless optimizer.search_lower_m / search_upper_m '
                     'set it' if labels[i].startswith('washout_position') else
                     f'optimizer.{side}.{labels[i].split("[")[0]} sets it')
            lines.append(f'{names[i]} is on the {side} bound of the search box ({wall:.4g}): '
                         f'the fitness would go further, so this is where the box stopped it; '
                         f'{where}')
    return lines


def _yaml_value(value):
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(repr(float(v)) for v in value) + ']'
    return repr(float(value))


def _yaml_text(tuned, comments):
    """A ``ros__parameters`` file of the tuned parameters (dotted names nested)."""
    tree = {}
    for name, value in sorted(tuned.items()):
        node = tree
        *parents, leaf = name.split('.')
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    lines = [f'# {c}' for c in comments] + ['/**:', '  ros__parameters:']

    def emit(node, depth):
        for key, value in node.items():
            if isinstance(value, dict):
                lines.append(f'{"  " * depth}{key}:')
                emit(value, depth + 1)
            else:
                lines.append(f'{"  " * depth}{key}: {_yaml_value(value)}')
    emit(tree, 2)
    return '\n'.join(lines) + '\n'


def write_result(result, settled, tuned, labels, output, history, info, notes=()):
    """Write the YAML and the JSON history atomically (see the module docstring).

    ``tuned``: the tuned parameters at the settled optimum (``settled.x``), as ROS values; the
    history keeps the optimum as found beside them."""
    atomic_write(output, _yaml_text(tuned, [f'washout_ros optimizer: {info["summary"]}',
                                            *notes]))
    names = [_short(a) for a in labels]
    doc = {**info, 'tuned_parameters': tuned,
           'washout_position_m': tuned.get('washout_position',
                                           info.get('configured_washout_position_m')),
           'optimum_as_found': {a: float(v) for a, v in zip(labels, result.x)},
           **settled.as_dict(names),
           'fitness': float(settled.fun), 'nfev': int(result.nfev + settled.nfev),
           'nit': int(result.nit),
           'message': result.message, 'method': result.method, 'seed': result.seed,
           'history_best': [float(v) for v in result.history_best],
           'history_mean': [None if not np.isfinite(v) else float(v)
                            for v in result.history_mean]}
    atomic_write(history, json.dumps(doc, indent=2) + '\n')


def push_position(node, target, tuned, timeout_s=5.0):
    """Set every tuned parameter on ``target`` at once and read them back.

    ``tuned``: ``{ROS name: value}`` (a number or a list), or the washout position alone
    (three numbers). One atomic set (``set_parameters_atomically``), so the node applies
    them together: one crossfade of the filter and one ramp of the washout position.

    Returns
    -------
    (int, str)
        An exit code (:data:`EXIT_OK`, :data:`EXIT_NO_NODE`, :data:`EXIT_REFUSED`) and what
        happened, in one line.
    """
    if not isinstance(tuned, dict):
        tuned = {'washout_position': list(tuned)}
    values = {k: ([float(v) for v in val] if isinstance(val, (list, tuple, np.ndarray))
                  else float(val)) for k, val in tuned.items()}
    shown = ', '.join(f'{k}={v}' for k, v in values.items())
    client = AsyncParameterClient(node, target)
    if not client.wait_for_services(timeout_sec=timeout_s):
        return EXIT_NO_NODE, (f'no node {target!r} is running (no parameter service within '
                              f'{timeout_s:g} s); the result is written, pass it with '
                              '--params-file or run the optimizer again with the graph up')
    def spin_once(timeout_sec):
        rclpy.spin_once(node, timeout_sec=timeout_sec)

    # a set whose answer was lost is sent again with the same values (common.answered)
    future = answered(lambda: client.set_parameters_atomically(
        [Parameter(k, value=v) for k, v in values.items()]), spin_once, timeout_s)
    if future is None:
        return EXIT_NO_NODE, f'{target} did not answer the set within {timeout_s:g} s'
    answer = future.result().result
    if not answer.successful:
        return EXIT_REFUSED, f'{target} refused {shown}: {answer.reason}'
    names = list(values)
    future = answered(lambda: client.get_parameters(names), spin_once, timeout_s)
    if future is None:
        return EXIT_REFUSED, f'{target} did not answer the read-back within {timeout_s:g} s'
    for name, got in zip(names, future.result().values):
        want = values[name]
        have = list(got.double_array_value) if isinstance(want, list) else got.double_value
        if have != want:
            return EXIT_REFUSED, f'{target} reports {name}={have}, not {want}'
    return EXIT_OK, f'{target}: {shown} set and read back'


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
    if node.option('tune'):
        changes['tune'] = tuple(node.option('tune'))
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
    # the washout position alone runs its compiled kernel here: no cluster to start
    alone = settings.tune == ('washout_position',)
    with open_evaluator(1 if alone else o('workers'), '' if alone else o('scheduler')) as ev:
        return _search(node, params, config, settings, trajectories, ev)


def _search(node, params, config, settings, trajectories, evaluator):
    o = node.option
    bags = o('bag')
    fitness = make_fitness(params, trajectories, settings, o('aggregate'), evaluator)
    lower, upper = fitness.lower.copy(), fitness.upper.copy()
    labels = fitness.labels
    half = o('search_half_width_m')
    if half < 0 or not math.isfinite(half):
        raise ConfigError(f'search_half_width_m must be >= 0, got {half}')
    if half > 0:
        centre = config.common_washout_position_m
        for i, v in enumerate(fitness.variables):
            if v.name == 'washout_position':
                lower[i], upper[i] = centre[v.index] - half, centre[v.index] + half
    total_s = sum((s[-1] - s[0]) * 1e-9 for s, _, _ in trajectories)
    box = ', '.join(f'{_short(a)} [{lo:.4g}, {hi:.4g}]' for a, lo, hi in
                    zip(labels, lower, upper))
    print(f'optimizer: {len(bags)} bag(s), {total_s:.1f} s of motion; {settings.method}, mode '
          f'{settings.mode}, task {settings.task}, aggregate {o("aggregate")}; tuning '
          f'{len(labels)} coordinate(s) in the box {box}'
          + ('' if fitness.position_only else
             f'; the chain on {getattr(evaluator, "workers", 1)} worker(s)'), flush=True)
    started = time.monotonic()
    budget = max(settings.max_evals, settings.swarm_size)

    def progress(k, best_x, best_f):
        spent = time.monotonic() - started
        done = min(1.0, max(fitness.evaluations / budget, k / settings.max_iter))
        eta = f', ETA {spent * (1.0 - done) / done:.0f} s' if done > 0.0 else ''
        print(f'optimizer: iteration {k}/{settings.max_iter}: best fitness {best_f:.6g} at '
              f'{np.round(best_x, 4).tolist()} ({fitness.evaluations} evaluations, '
              f'{spent:.1f} s{eta})', flush=True)

    common = float(fitness(fitness.reference_point[None, :])[0])
    result = optimise(fitness, settings, lower, upper, progress)
    _INTERRUPTS.armed = False
    settled = settle_position(fitness, settings, result, lower, upper)
    notes = settled_lines(settled, lower, upper, settings.flat_tolerance, labels)
    # the configured values (the common position) stay if the search found nothing better,
    # and nothing changes in the graph
    settled, kept = keep_if_not_better(settled, fitness.reference_point, common)
    if kept:
        notes.append(f'the search found nothing better than the configured values (fitness '
                     f'{result.fun:.6g} against {common:.6g}): they are kept')
    tuned, position = fitness.candidate(settled.x)
    tuned_config = config_from_parameters({**params, **tuned})
    figures = None if fitness.position_only else fitness.figures(settled.x)
    interrupted = 'interrupt' in result.message.lower() or _INTERRUPTS.count > 0
    info = {'bags': bags, 'topic': o('topic'), 'mode': settings.mode, 'task': settings.task,
            'aggregate': o('aggregate'), 'params_files': o('params_file'),
            'tuned': labels,
            'search_lower': {a: float(v) for a, v in zip(labels, lower)},
            'search_upper': {a: float(v) for a, v in zip(labels, upper)},
            'common_washout_position_m': config.common_washout_position_m.tolist(),
            'configured_washout_position_m': config.washout_position_m.tolist(),
            'fitness_at_common_position': common,
            'constraints': None if figures is None else {
                'max_tilt_rate_rad_s': settings.max_tilt_rate_rad_s,
                'max_limited_share': settings.max_limited_share,
                'max_false_cue_share': settings.max_false_cue_share,
                'at_optimum': dict(zip(bags, figures))},
            'summary': f'{settings.method} over {", ".join(bags)} ({settings.mode}, '
                       f'{settings.task}); {result.message}'}
    info['fidelity'] = fidelity_report(config, trajectories, bags, position, tuned_config)
    write_result(result, settled, tuned, labels, o('output'), o('history'), info, notes)
    for line in notes:
        warn = 'bound' in line or 'nothing better' in line
        print(f'optimizer: {"WARNING " if warn else ""}{line}', flush=True)
    shown = ', '.join(f'{k} {np.round(v, 4).tolist()}' for k, v in tuned.items())
    print(f'optimizer: best {shown}, fitness {settled.fun:.6g} (common position, configured '
          f'tuning: {common:.6g}); wrote {o("output")} and {o("history")}', flush=True)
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
    code, message = push_position(node, o('target_node'), tuned, o('service_timeout_s'))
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
    code = EXIT_ERROR
    try:
        node = OptimizerNode(vars(cli))
        code = _run(node)
    except (BagError, WashoutError, ParameterException) as exc:
        print(f'optimizer: error: {exc}', file=sys.stderr)
    except OSError as exc:
        print(f'optimizer: error: {exc.filename}: {exc.strerror}', file=sys.stderr)
    except KeyboardInterrupt:
        print('optimizer: interrupted before anything was evaluated; nothing written',
              file=sys.stderr)
        code = EXIT_INTERRUPTED
    finally:
        release_middleware(None, [] if node is None else [node], code, 'optimizer')
        ShutdownSignals.ignore_from_now_on()
    return code


if __name__ == '__main__':
    raise SystemExit(main())
