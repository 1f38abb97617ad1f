"""Both package.xml files are valid (catkin_pkg's strict parser) and consistent with setup.py."""
import re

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
