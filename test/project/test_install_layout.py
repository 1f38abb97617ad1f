"""The installed tree has the layout `ros2 run` / `ros2 launch` / ament need."""
import os
import subprocess

import pytest

from conftest import IFACE_PKG, INSTALL_BASE, PKG, installed_executable

EXECUTABLES = ['sim_node', 'filter_node', 'optimizer_node', 'suite', 'racecar_sim', 'recorder', 'replay', 'logger_bridge', 'foxglove_bridge']


@pytest.mark.parametrize('pkg', [PKG, IFACE_PKG])
def test_ament_index_marker(pkg):
    marker = INSTALL_BASE / pkg / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg
    assert marker.is_file(), marker


@pytest.mark.parametrize('name', EXECUTABLES)
def test_executable_installed_where_ros2_run_looks(name):
    exe = installed_executable(name)
    assert exe.is_file() and os.access(exe, os.X_OK), exe
    shebang = exe.read_text().splitlines()[0]
    assert shebang.startswith('#!'), shebang
    interpreter = shebang[2:].split()[0]
    assert os.access(interpreter, os.X_OK), f'{exe}: interpreter {interpreter} missing'


def test_ament_index_resolves_like_ros2_run():
    """`ros2 run racecar_sim_ros sim_node` = <prefix from the ament index>/lib/<pkg>/<exe>."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    prefix = get_package_prefix(PKG)
    assert os.path.samefile(prefix, INSTALL_BASE / PKG)
    for name in EXECUTABLES:
        assert os.access(os.path.join(prefix, 'lib', PKG, name), os.X_OK), name
    share = get_package_share_directory(PKG)
    for rel in ('package.xml', 'launch/racecar_sim.launch.py'):
        assert os.path.isfile(os.path.join(share, rel)), rel


def test_config_files_installed(repo_root):
    share = INSTALL_BASE / PKG / 'share' / PKG
    for src in sorted((repo_root / 'config').rglob('*')) if (repo_root / 'config').is_dir() else []:
        if src.is_file():
            rel = src.relative_to(repo_root)
            assert (share / rel).is_file(), f'{rel} not installed to share/{PKG}/'


def test_interface_package_installed():
    from ament_index_python.packages import get_package_share_directory, get_resource
    share = get_package_share_directory(IFACE_PKG)
    for rel in ('package.xml', 'msg/VehicleState.msg', 'msg/VoltageSamples.msg',
                'msg/VoltageEstimate.msg', 'msg/SensitivityReport.msg',
                'msg/OptimizerProgress.msg', 'srv/OptimizeGearRatio.srv', 'srv/RunFilter.srv'):
        assert os.path.isfile(os.path.join(share, rel)), rel
    content, _ = get_resource('rosidl_interfaces', IFACE_PKG)
    assert 'msg/VehicleState.msg' in content and 'srv/OptimizeGearRatio.srv' in content


def test_command_line_tool_version(ros_env):
    out = subprocess.run([str(installed_executable('racecar_sim')), '--version'], env=ros_env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    from racecar_sim_ros import __version__
    assert out.stdout.strip() == f'racecar_sim {__version__}'


def test_command_line_tool_without_command_shows_usage(ros_env):
    out = subprocess.run([str(installed_executable('racecar_sim'))], env=ros_env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and 'usage: racecar_sim' in out.stderr
