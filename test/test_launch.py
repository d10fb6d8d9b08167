"""launch/washout.launch.py: importable without launch, and consistent with the package.

``launch`` and ``launch_ros`` are not on the package registries this project installs from, so
CI checks what it can without them: the file imports, names exactly the four node executables,
each of which is a console script of this package whose module has ``main``. Where launch_ros
is installed (a ROS 2 install), the launch description is also built and inspected.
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
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert not top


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
    from launch_ros.actions import Node
    description = _load().generate_launch_description()
    nodes = [e for e in description.entities if isinstance(e, Node)]
    assert len(nodes) == 4
    names = {a.name for a in description.get_launch_arguments()}
    assert {'params_file', 'namespace', 'source', 'scenario', 'use_sim_time'} <= names
