"""Start the washout_ros live graph: vehicle_model, washout_filter, inverse_kinematics and
sensation_evaluator, each in its own process, with one parameter file.

    ros2 launch washout_ros washout.launch.py
    ros2 launch washout_ros washout.launch.py params_file:=spaag.yaml namespace:=sim1
    ros2 launch washout_ros washout.launch.py scenario:=lane_change scenario_loop:=true
    ros2 launch washout_ros washout.launch.py source:=cmd_vel

Arguments
---------
``params_file``
    The parameter file of all four nodes (applied after the bundled ``config/washout.yaml``,
    which every node loads first). A bare file name (``spaag.yaml``) is looked up in the
    package's ``share/washout_ros/config`` (then in the current directory); a path must exist.
    A file that is not found stops the launch with one error line naming the bundled files,
    before any node starts: a mistyped path never runs the graph on other values.
``namespace``
    Of the whole graph (every topic is relative, so a namespace moves all of it).
``use_sim_time``
    Take time from ``/clock`` (bag replay).
``source``, ``scenario``, ``scenario_duration_s``, ``scenario_loop``, ``rate_hz``,
``cmd_vel_timeout_s``, ``start_after_subscribers``, ``start_delay_s``
    The ``vehicle_model`` parameters of the same names; empty (the default) leaves the value
    of the parameter file. Values are converted to the parameter's declared type, so
    ``rate_hz:=500`` is a double, as the node wants.
``publish_commands``, ``command_topic``
    ``inverse_kinematics``'s ros2_control length commands (see the README).
``shutdown_on_node_exit``
    ``true`` (default): when one node of the graph exits on its own (a crash, a start-up
    error, or a clean exit 0 of that node alone, e.g. ``kill`` of its pid), the launch says
    which and with what exit code, and stops the others, so the platform is never left half
    driven. ``false`` leaves the rest running.

Written against launch / launch_ros as in ROS 2 Jazzy. The launch imports are inside the
functions, so the file can be imported (and its helpers tested) where launch is not installed.
"""

import os

PACKAGE = 'washout_ros'
EXECUTABLES = ('vehicle_model', 'washout_filter', 'inverse_kinematics', 'sensation_evaluator')
#: vehicle_model parameters offered as launch arguments
VEHICLE_ARGUMENTS = ('source', 'scenario', 'scenario_duration_s', 'scenario_loop', 'rate_hz',
                     'cmd_vel_timeout_s', 'start_after_subscribers', 'start_delay_s')
#: inverse_kinematics parameters offered as launch arguments
IK_ARGUMENTS = ('publish_commands', 'command_topic')
#: How long after a node's clean exit (code 0) the launch waits for a Ctrl-C of its own before
#: taking the exit for a node stopped alone, s.
EXIT_GRACE_S = 1.0


class LaunchArgumentError(ValueError):
    """A launch argument that cannot work; the message says what to change."""


def resolve_params_file(value, config_dir, cwd=None):
    """The parameter file that ``params_file:=value`` names (see the module docstring).

    Raises
    ------
    LaunchArgumentError
        No such file.
    """
    cwd = os.getcwd() if cwd is None else cwd
    value = os.path.expanduser(str(value).strip())
    if not value:
        return os.path.join(config_dir, 'washout.yaml')
    bundled = sorted(f for f in os.listdir(config_dir) if f.endswith('.yaml')) \
        if os.path.isdir(config_dir) else []
    if os.sep not in value:
        for candidate in (os.path.join(config_dir, value), os.path.join(cwd, value)):
            if os.path.isfile(candidate):
                return candidate
        raise LaunchArgumentError(
            f'params_file:={value}: no such file in {config_dir} (bundled: '
            f'{", ".join(bundled) or "none"}) nor in {cwd}')
    path = value if os.path.isabs(value) else os.path.join(cwd, value)
    if not os.path.isfile(path):
        raise LaunchArgumentError(
            f'params_file:={value}: {path} does not exist or is not a file (bundled configs, '
            f'usable by name: {", ".join(bundled) or "none"})')
    return path


def typed_value(text, default):
    """The launch argument ``text`` as the type of the parameter's ``default``."""
    if isinstance(default, bool):
        lowered = text.strip().lower()
        if lowered in ('true', '1', 'yes', 'on'):
            return True
        if lowered in ('false', '0', 'no', 'off'):
            return False
        raise LaunchArgumentError(f'{text!r} is not true or false')
    try:
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
    except ValueError:
        raise LaunchArgumentError(f'{text!r} is not a {type(default).__name__}') from None
    return text


def overrides(given, specs):
    """``{name: typed value}`` of the non-empty launch arguments ``given`` (name -> text)."""
    defaults = {s.name: s.default for s in specs}
    out = {}
    for name, text in given.items():
        if text == '':
            continue
        try:
            out[name] = typed_value(text, defaults[name])
        except LaunchArgumentError as exc:
            raise LaunchArgumentError(f'{name}:={text}: {exc}') from None
    return out


def _nodes(context):
    from ament_index_python.packages import get_package_share_directory
    from launch.actions import (
        EmitEvent,
        LogInfo,
        OpaqueFunction,
        RegisterEventHandler,
        TimerAction,
    )
    from launch.event_handlers import OnProcessExit
    from launch.events import Shutdown
    from launch_ros.actions import Node

    from washout_ros.nodes import inverse_kinematics, vehicle_model

    def arg(name):
        return context.launch_configurations.get(name, '')

    def _stop_rest(name, code):
        text = f'washout_ros: {name} exited on its own (exit code {code})'
        if not shutdown_on_exit:
            return [LogInfo(msg=text + '; the other nodes keep running '
                            '(shutdown_on_node_exit:=false)')]
        return [LogInfo(msg=text + '; stopping the other nodes'),
                EmitEvent(event=Shutdown(reason=f'{name} exited'))]

    config_dir = os.path.join(get_package_share_directory(PACKAGE), 'config')
    params_file = resolve_params_file(arg('params_file'), config_dir)
    common = {'use_sim_time': typed_value(arg('use_sim_time') or 'false', False)}
    extra = {
        'vehicle_model': overrides({n: arg(n) for n in VEHICLE_ARGUMENTS}, vehicle_model.SPECS),
        'inverse_kinematics': overrides({n: arg(n) for n in IK_ARGUMENTS},
                                        inverse_kinematics.specs()),
    }
    shutdown_on_exit = typed_value(arg('shutdown_on_node_exit') or 'true', True)
    actions = [LogInfo(msg=f'washout_ros: parameter file {params_file}')]
    for name in EXECUTABLES:
        node = Node(package=PACKAGE, executable=name, name=name, namespace=arg('namespace'),
                    parameters=[params_file, common, extra.get(name, {})], output='screen')
        actions.append(node)

        def on_exit(event, ctx, name=name):
            if ctx.is_shutdown:
                return None        # stopping with the rest (Ctrl-C): nothing to report
            if event.returncode == 0:
                # A node exits 0 only when it was asked to stop: by the terminal's Ctrl-C,
                # which reaches the nodes' process groups at the same moment as launch (its
                # exit can be seen first), or by someone stopping that one node. Decide once
                # launch has had time to act on a Ctrl-C of its own.
                return [TimerAction(period=EXIT_GRACE_S, actions=[OpaqueFunction(
                    function=lambda c: None if c.is_shutdown else _stop_rest(name, 0))])]
            return _stop_rest(name, event.returncode)

        actions.append(RegisterEventHandler(OnProcessExit(target_action=node, on_exit=on_exit)))
    return actions


def generate_launch_description():
    # (ruff takes this repository's launch/ folder for a first-party package: hence noqa)
    from launch import LaunchDescription  # noqa: I001
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    arguments = [
        DeclareLaunchArgument('params_file', default_value='',
                              description='parameter file of the four nodes: a bare name '
                              'from the package config folder (washout.yaml, spaag.yaml) or a '
                              'path; empty: config/washout.yaml'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole graph'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='take time from /clock (bag replay)'),
        DeclareLaunchArgument('shutdown_on_node_exit', default_value='true',
                              description='stop the launch when one node exits on its own'),
    ]
    for name in VEHICLE_ARGUMENTS:
        arguments.append(DeclareLaunchArgument(
            name, default_value='', description=f'vehicle_model {name} (empty: from the '
            'parameter file)'))
    for name in IK_ARGUMENTS:
        arguments.append(DeclareLaunchArgument(
            name, default_value='', description=f'inverse_kinematics {name} (empty: from the '
            'parameter file)'))
    return LaunchDescription(arguments + [OpaqueFunction(function=_nodes)])
