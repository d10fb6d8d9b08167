"""Package layout (colcon build, as ros2 run sees it), core isolation from ROS, and lint."""

import os
import shutil
import subprocess
import sys
import sysconfig

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_importing_the_core_leaves_rclpy_out():
    code = ('import sys, washout_ros.core, washout_ros.core.config; '
            'bad = [m for m in sys.modules if m.split(".")[0] in '
            '("rclpy", "sensor_msgs", "geometry_msgs", "rosidl_runtime_py")]; '
            'print(bad); sys.exit(1 if bad else 0)')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr


def test_lint_with_ament_flake8_rules():
    ruff = shutil.which('ruff') or os.path.join(os.path.dirname(sys.executable), 'ruff')
    res = subprocess.run([ruff, 'check', ROOT], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src'
    src.mkdir()
    ignore = shutil.ignore_patterns('.venv', '.git', 'build', 'install', 'log', 'out',
                                    '__pycache__', '*.egg-info', '.pytest_cache', '.hypothesis')
    shutil.copytree(ROOT, src / 'washout_ros', ignore=ignore)
    res = subprocess.run([sys.executable, '-m', 'colcon', 'build', '--base-paths', str(src),
                          '--build-base', str(ws / 'build'), '--install-base',
                          str(ws / 'install'), '--event-handlers', 'console_direct-'],
                         cwd=ws, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    return ws / 'install' / 'washout_ros'


def test_colcon_build_installs_what_ros2_run_uses(colcon_install):
    prefix = colcon_install
    exe = prefix / 'lib' / 'washout_ros' / 'washout_demo'
    assert exe.is_file() and os.access(exe, os.X_OK)
    share = prefix / 'share' / 'washout_ros'
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'washout.yaml').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'washout_ros').is_file()
    py = f'python{sysconfig.get_python_version()}'
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix),
               PYTHONPATH=str(prefix / 'lib' / py / 'site-packages'))
    code = ('from ament_index_python.packages import get_package_share_directory as g; '
            'print(g("washout_ros"))')
    res = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         cwd=str(prefix))
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == str(share)
    res = subprocess.run([sys.executable, str(exe), '--help'], env=env, capture_output=True,
                         text=True, cwd=str(prefix))
    assert res.returncode == 0, res.stderr
    assert 'washout_demo' in res.stdout


# Every key that package.xml may name, copied by hand from ros/rosdistro on 2026-12-15 at
# commit 8468e88ccd523427f9131e39d2af0938f1c298b2 (2026-08-22): system keys from
# rosdep/python.yaml (none of them is in rosdep/base.yaml), ROS package keys from
# jazzy/distribution.yaml (release.packages of the repository named after each). python3-mcap
# is in neither file (nor any pip key for mcap; base.yaml has only mcap-ros2-support, the C++
# library), so package.xml does not name it and the README says to pip-install mcap. The same
# holds for OSQP (no python3-osqp, no pip key), the solver of the model predictive cueing.
ROSDISTRO_PYTHON_KEYS = {
    'python3-numpy', 'python3-scipy', 'python3-numba', 'python3-yaml', 'python3-matplotlib',
    'python3-pytest', 'python3-hypothesis',
}
ROSDISTRO_JAZZY_PACKAGES = {
    'rclpy': 'rclpy', 'builtin_interfaces': 'rcl_interfaces',
    'rcl_interfaces': 'rcl_interfaces', 'std_msgs': 'common_interfaces',
    'sensor_msgs': 'common_interfaces', 'geometry_msgs': 'common_interfaces',
    'diagnostic_msgs': 'common_interfaces', 'visualization_msgs': 'common_interfaces',
    'ament_index_python': 'ament_index', 'ament_flake8': 'ament_lint', 'launch': 'launch',
    'launch_ros': 'launch_ros',
}


def test_every_rosdep_key_of_package_xml_exists_in_rosdistro():
    import xml.etree.ElementTree as ET

    tree = ET.parse(os.path.join(ROOT, 'package.xml'))
    tags = ('depend', 'build_depend', 'exec_depend', 'test_depend', 'buildtool_depend',
            'build_export_depend')
    keys = [e.text.strip() for tag in tags for e in tree.getroot().iter(tag)]
    assert keys, 'package.xml names no dependency'
    unknown = [k for k in keys if k not in ROSDISTRO_PYTHON_KEYS
               and k not in ROSDISTRO_JAZZY_PACKAGES]
    assert not unknown, (f'not a rosdep key of rosdistro (see the comment above): {unknown}; '
                         'an unknown key makes rosdep install --from-paths fail')
    assert 'python3-mcap' not in keys and 'python3-osqp' not in keys
