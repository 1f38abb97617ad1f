"""ament_python package racecar_sim_ros (built by colcon; see scripts/setup.sh)."""
import os

from setuptools import find_packages, setup

package_name = 'racecar_sim_ros'
here = os.path.dirname(os.path.abspath(__file__))


def tree(src):
    """data_files entries installing every file below src/ to share/<pkg>/src/, keeping subdirs."""
    entries = []
    for dirpath, dirnames, filenames in os.walk(os.path.join(here, src)):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(('.', '__')))
        rel = os.path.relpath(dirpath, here)
        files = sorted(os.path.join(rel, f) for f in filenames
                       if not f.startswith('.') and not f.endswith(('~', '.pyc')))
        if files:
            entries.append((os.path.join('share', package_name, rel), files))
    return entries


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=[package_name, package_name + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        *tree('config'),
        *tree('launch'),
        *tree('data'),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='racecar_sim_ros team',
    maintainer_email='team@racecar-sim.example.org',
    description='Longitudinal race-car simulation, sensitivity screening and gear-ratio '
                'optimisation with ROS 2 nodes and a command line tool.',
    license='MIT',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'sim_node = racecar_sim_ros.nodes.sim_node:main',
            'filter_node = racecar_sim_ros.nodes.filter_node:main',
            'optimizer_node = racecar_sim_ros.nodes.optimizer_node:main',
            'suite = racecar_sim_ros.nodes.suite:main',
            'replay = racecar_sim_ros.nodes.replay:main',
            'recorder = racecar_sim_ros.nodes.recorder:main',
            'foxglove_bridge = racecar_sim_ros.nodes.foxglove_bridge:main',
            'logger_bridge = racecar_sim_ros.nodes.logger_bridge:main',
            'racecar_sim = racecar_sim_ros.cli.main:main',
        ],
    },
)
