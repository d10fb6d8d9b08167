from glob import glob

from setuptools import find_packages, setup

package_name = 'washout_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    # What a ROS 2 install also satisfies (rosdep keys in package.xml); the ROS wheels and the
    # pinned versions for a pip install are in requirements.txt.
    install_requires=['setuptools', 'numpy', 'scipy', 'numba', 'PyYAML', 'osqp', 'mcap'],
    zip_safe=False,
    maintainer='washout_ros maintainers',
    maintainer_email='washout-ros@example.com',
    description='Classical washout motion cueing with the optimal washout position (ACPSO) '
                'for 6-DOF Stewart-platform simulators',
    license='Apache-2.0',
    python_requires='>=3.10',
    extras_require={'test': ['pytest', 'hypothesis', 'rosbags'],
                    # optimizer --workers N / --scheduler ADDRESS (washout_ros/cluster.py)
                    'distributed': ['dask', 'distributed']},
    entry_points={
        'console_scripts': [
            'washout_demo = washout_ros.demo:main',
            'vehicle_model = washout_ros.nodes.launcher:vehicle_model',
            'washout_filter = washout_ros.nodes.launcher:washout_filter',
            'inverse_kinematics = washout_ros.nodes.launcher:inverse_kinematics',
            'sensation_evaluator = washout_ros.nodes.launcher:sensation_evaluator',
            'washout_graph = washout_ros.nodes.launcher:washout_graph',
            'washout_replay = washout_ros.replay:main',
            'washout_recorder = washout_ros.nodes.launcher:washout_recorder',
            'optimizer = washout_ros.nodes.launcher:optimizer',
            'washout_make_bags = washout_ros.make_bags:main',
            'washout_experiments = washout_ros.experiments:main',
        ],
    },
)
