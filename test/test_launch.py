"""launch/washout.launch.py: importable without launch, and consistent with the package.

``launch`` and ``launch_ros`` are not on the package registries this project installs from, so
CI checks what it can without them: the file imports, names exactly the four node executables,
each of which is a console script of this package whose module has ``main``; its own logic
(where ``params_file`` resolves, a missing file refused with one message, launch arguments
converted to the declared parameter types) is plain Python and tested here. Where launch_ros
is installed (a ROS 2 install), the launch description is also built and inspected. (It was
also run with the upstream Jazzy launch, launch_ros and ros2cli built beside the package; the
README says what that showed.)
"""

import ast
import importlib
import importlib.metadata
import importlib.util
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAUNCH_FILE = os.path.join(ROOT, 'launch', 'washout.launch.py')


def _load():
    spec = importlib.util.spec_from_file_location('washout_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_launch_file_imports_without_launch_and_names_the_executables():
    module = _load()
    assert callable(module.generate_launch_description)
    assert module.PACKAGE == 'washout_ros'
    assert module.EXECUTABLES == ('vehicle_model', 'washout_filter', 'inverse_kinematics',
                                  'sensation_evaluator')
    scripts = {ep.name: ep.value for ep in importlib.metadata.entry_points(
        group='console_scripts') if ep.value.startswith('washout_ros.')}
    for name in module.EXECUTABLES:
        # (the launcher installs the Ctrl-C handler before importing the node)
        assert scripts.get(name) == f'washout_ros.nodes.launcher:{name}', (name, scripts)
        assert callable(importlib.import_module(f'washout_ros.nodes.{name}').main)
    # the launch imports stay inside the function, so the module imports anywhere
    with open(LAUNCH_FILE, encoding='utf-8') as fh:
        tree = ast.parse(fh.read())
    top = [a.name for n in tree.body if isinstance(n, ast.Import) for a in n.names] + \
        [n.module for n in tree.body if isinstance(n, ast.ImportFrom)]
    assert set(top) <= {'os'}, top      # the standard library only


def _launch_available():
    try:
        importlib.import_module('launch_ros.actions')
        return hasattr(importlib.import_module('launch'), 'LaunchDescription')
    except ImportError:
        return False


@pytest.mark.skipif(not _launch_available(),
                    reason='launch / launch_ros are not installed (ROS 2 installs only, not on '
                           'PyPI); the file was checked to import and to name the executables')
def test_launch_description_has_the_four_nodes():
    # (ruff takes this repository's launch/ folder for a first-party package: hence noqa)
    from launch import LaunchContext  # noqa: I001
    from launch.actions import OpaqueFunction
    from launch_ros.actions import Node

    description = _load().generate_launch_description()
    names = {a.name for a in description.get_launch_arguments()}
    assert {'params_file', 'namespace', 'source', 'scenario', 'scenario_loop', 'rate_hz',
            'use_sim_time', 'shutdown_on_node_exit', 'publish_commands'} <= names
    context = LaunchContext()
    for a in description.get_launch_arguments():
        context.launch_configurations[a.name] = a.default_value[0].perform(context) \
            if a.default_value else ''
    opaque = [e for e in description.entities if isinstance(e, OpaqueFunction)]
    actions = opaque[0].execute(context)
    nodes = [e for e in actions if isinstance(e, Node)]
    assert len(nodes) == 4


def test_params_file_resolves_a_bare_name_in_the_package_config(tmp_path):
    module = _load()
    config = tmp_path / 'share' / 'config'
    config.mkdir(parents=True)
    (config / 'washout.yaml').write_text('/**:\n  ros__parameters: {}\n')
    (config / 'spaag.yaml').write_text('/**:\n  ros__parameters: {}\n')
    here = tmp_path / 'ws'
    here.mkdir()
    (here / 'mine.yaml').write_text('/**:\n  ros__parameters: {}\n')
    resolve = module.resolve_params_file
    assert resolve('', str(config), str(here)) == str(config / 'washout.yaml')
    assert resolve('spaag.yaml', str(config), str(here)) == str(config / 'spaag.yaml')
    assert resolve('mine.yaml', str(config), str(here)) == str(here / 'mine.yaml')
    assert resolve(str(here / 'mine.yaml'), str(config), '/') == str(here / 'mine.yaml')
    with pytest.raises(module.LaunchArgumentError,
                       match=r'spaag2.yaml: no such file in .* \(bundled: spaag.yaml, '
                             r'washout.yaml\)'):
        resolve('spaag2.yaml', str(config), str(here))
    # the README's old form from a workspace root: a path that is not there is an error
    with pytest.raises(module.LaunchArgumentError, match='does not exist or is not a file'):
        resolve(str(here / 'config' / 'spaag.yaml'), str(config), str(here))


def test_launch_arguments_take_the_declared_parameter_types():
    from washout_ros.nodes import inverse_kinematics, vehicle_model

    module = _load()
    got = module.overrides({'rate_hz': '500', 'scenario_loop': 'true', 'scenario': 'fig5',
                            'start_after_subscribers': '2', 'source': ''}, vehicle_model.SPECS)
    assert got == {'rate_hz': 500.0, 'scenario_loop': True, 'scenario': 'fig5',
                   'start_after_subscribers': 2}
    assert isinstance(got['rate_hz'], float)
    with pytest.raises(module.LaunchArgumentError, match='rate_hz:=fast'):
        module.overrides({'rate_hz': 'fast'}, vehicle_model.SPECS)
    declared = {s.name for s in vehicle_model.SPECS}
    assert set(module.VEHICLE_ARGUMENTS) <= declared
    assert set(module.IK_ARGUMENTS) <= {s.name for s in inverse_kinematics.specs()}
