"""Both package.xml files are valid (catkin_pkg's strict parser) and consistent with setup.py;
the root one lists exactly what the package imports."""
import ast
import re
import sys

import pytest

from conftest import REPO_ROOT

from catkin_pkg.package import parse_package  # noqa: E402


def _parse(path):
    warnings = []
    pkg = parse_package(str(path), warnings=warnings)  # raises InvalidPackage on errors
    assert not warnings, warnings
    return pkg


def test_root_package_xml():
    pkg = _parse(REPO_ROOT / 'package.xml')
    assert pkg.name == 'racecar_sim_ros' and pkg.package_format == 3
    assert pkg.get_build_type() == 'ament_python'
    deps = {d.name for d in pkg.exec_depends} & {d.name for d in pkg.build_depends}
    assert {'rclpy', 'std_msgs', 'sensor_msgs', 'std_srvs', 'rosgraph_msgs', 'diagnostic_msgs',
            'racecar_sim_interfaces'} <= deps
    assert 'python3-pytest' in {d.name for d in pkg.test_depends}

    from racecar_sim_ros import __version__
    setup_py = (REPO_ROOT / 'setup.py').read_text()
    assert pkg.version == __version__
    assert re.search(rf"version='{re.escape(__version__)}'", setup_py)
    assert f"maintainer_email='{pkg.maintainers[0].email}'" in setup_py


def test_interface_package_xml():
    pkg = _parse(REPO_ROOT / 'msg_defs' / 'package.xml')
    assert pkg.name == 'racecar_sim_interfaces' and pkg.package_format == 3
    assert pkg.get_build_type() == 'ament_cmake'
    assert 'rosidl_default_generators' in {d.name for d in pkg.buildtool_depends}
    assert 'rosidl_default_runtime' in {d.name for d in pkg.exec_depends}
    assert 'rosidl_interface_packages' in {g.name for g in pkg.member_of_groups}
    from racecar_sim_ros import __version__
    assert pkg.version == __version__


#: import root -> rosdep key, for every third-party (not ROS) import of the package
ROSDEP_KEYS = {
    "numpy": "python3-numpy", "scipy": "python3-scipy", "numba": "python3-numba",
    "matplotlib": "python3-matplotlib", "yaml": "python3-yaml", "tqdm": "python3-tqdm",
    # mcap-ros2-support is rosdep's (pip) key for the ROS 2 profile of mcap; it brings mcap with it
    "mcap": "mcap-ros2-support", "mcap_ros2": "mcap-ros2-support",
    # mcap's own chunk codecs (logs/mcap_reader decompresses chunks itself): installed with mcap
    "zstandard": "mcap-ros2-support", "lz4": "mcap-ros2-support",
    "can": "python3-can", "cantools": "python3-cantools",  # the logger bridge's CAN source
    # pip-only, no rosdep key upstream yet (rosdep's "<name>-pip" convention)
    "SALib": "python3-salib-pip", "nptdms": "python3-nptdms-pip", "distributed": "python3-distributed-pip",
    "asammdf": "python3-asammdf-pip", "nidaqmx": "python3-nidaqmx-pip",
    "foxglove": "python3-foxglove-sdk-pip",  # the live Foxglove WebSocket bridge (foxglove-sdk)
}
#: ROS packages the launch file needs that a PyPI ROS install has no ament index entry for
ROS_WITHOUT_INDEX = {"launch", "launch_ros"}


def _import_roots(*folders):
    """Top-level names imported anywhere below the folders (function-level imports included)."""
    roots = set()
    for folder in folders:
        for path in sorted(folder.rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    roots.update(a.name.split(".")[0] for a in node.names)
                elif isinstance(node, ast.ImportFrom) and not node.level:
                    roots.add(node.module.split(".")[0])
    return roots - set(sys.stdlib_module_names) - {"racecar_sim_ros", "__future__"}


def _dependency_of(root, ros_packages):
    if root in ros_packages or root in ROS_WITHOUT_INDEX:
        return root
    assert root in ROSDEP_KEYS, f"import {root!r}: neither a ROS package nor in ROSDEP_KEYS (add its rosdep key)"
    return ROSDEP_KEYS[root]


def test_root_package_xml_lists_exactly_what_the_code_imports():
    from ament_index_python.packages import get_packages_with_prefixes

    ros_packages = set(get_packages_with_prefixes())
    wanted = {_dependency_of(r, ros_packages) for r in _import_roots(REPO_ROOT / 'racecar_sim_ros', REPO_ROOT / 'launch')}
    listed = {d.name for d in _parse(REPO_ROOT / 'package.xml').exec_depends}
    assert not wanted - listed, f"imported but not an exec_depend of package.xml: {sorted(wanted - listed)}"
    assert not listed - wanted, f"exec_depend of package.xml that nothing imports: {sorted(listed - wanted)}"
