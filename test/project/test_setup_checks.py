"""scripts/setup.sh refuses to run, naming what is missing and how to get it, when a
prerequisite is missing. Every case runs with RACECAR_CHECK_ONLY=1, so even a check that wrongly
passed would not start an install or a build."""
import os
import shutil
import subprocess
import sys

import pytest

from conftest import REPO_ROOT

SETUP = REPO_ROOT / 'scripts' / 'setup.sh'
BASH = shutil.which('bash') or '/bin/bash'
REAL_PYTHON = os.path.realpath(sys.executable)  # the base interpreter behind the venv

pytestmark = pytest.mark.timeout(60)


def run_setup(env_changes, path=None):
    env = {k: v for k, v in os.environ.items() if k not in ('CC', 'CXX', 'PYTHON')}
    env.update(RACECAR_CHECK_ONLY='1', RACECAR_ROS_SETUP='none', PYTHON=REAL_PYTHON)
    if path is not None:
        env['PATH'] = path
    env.update(env_changes)
    env = {k: v for k, v in env.items() if v is not None}
    return subprocess.run([BASH, str(SETUP)], env=env, capture_output=True, text=True,
                          timeout=50)


def fake_tool(tmp_path, name, output):
    tool = tmp_path / name
    tool.write_text(f'#!/bin/sh\necho "{output}"\n')
    tool.chmod(0o755)
    return tool


def bin_dir_with(tmp_path, *tools):
    """A PATH directory holding only the given real tools (symlinked)."""
    bindir = tmp_path / 'bin'
    bindir.mkdir(exist_ok=True)
    for tool in tools:
        real = shutil.which(tool)
        assert real, f'{tool} needed for this test'
        (bindir / tool).symlink_to(os.path.realpath(real))
    return str(bindir)


def test_checks_pass_on_this_machine():
    out = run_setup({})
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'prerequisites ok' in out.stdout


@pytest.mark.parametrize('python', ['/bin/false', '/nonexistent/python3'])
def test_unusable_python(python):
    out = run_setup({'PYTHON': python})
    assert out.returncode != 0
    assert 'Python 3.10-3.13' in out.stderr and 'PYTHON=' in out.stderr, out.stderr
    assert python in out.stderr


@pytest.mark.parametrize('version', ['3.8', '3.14', '2.7'])
def test_unsupported_python_version(tmp_path, version):
    fake = fake_tool(tmp_path, f'python{version}', version)
    out = run_setup({'PYTHON': str(fake)})
    assert out.returncode != 0
    assert f'is Python {version}; Python 3.10-3.13 is required' in out.stderr, out.stderr
    assert 'apt-get install python3 python3-venv' in out.stderr


def test_python_without_venv_module(tmp_path):
    fake = tmp_path / 'python3'
    fake.write_text('#!/bin/sh\ncase "$*" in *ensurepip*) exit 1;; *) echo 3.11;; esac\n')
    fake.chmod(0o755)
    out = run_setup({'PYTHON': str(fake)})
    assert out.returncode != 0
    assert 'lacks the venv/ensurepip modules' in out.stderr, out.stderr
    assert "apt-get install python3-venv" in out.stderr


def test_no_compiler_in_path(tmp_path):
    # PATH with python, cmake and make but no gcc/cc/clang/g++/c++/clang++
    path = bin_dir_with(tmp_path, 'cmake', 'make')
    out = run_setup({}, path=path)
    assert out.returncode != 0
    assert 'C compiler: none of gcc, cc, clang found in PATH' in out.stderr, out.stderr
    assert 'C++ compiler: none of g++, c++, clang++ found in PATH' in out.stderr
    assert "apt-get install build-essential" in out.stderr
    assert 'cmake' not in out.stderr and 'make:' not in out.stderr  # those are there


def test_broken_compiler(tmp_path):
    out = run_setup({'CC': '/bin/false', 'CXX': '/bin/false'})
    assert out.returncode != 0
    assert "C compiler: '/bin/false' cannot compile a trivial program" in out.stderr, out.stderr
    assert "C++ compiler: '/bin/false' cannot compile" in out.stderr


def test_missing_named_compiler():
    out = run_setup({'CC': 'no-such-cc'})
    assert out.returncode != 0 and 'C compiler: no-such-cc found in PATH' in out.stderr


def test_old_cmake(tmp_path):
    fake_dir = tmp_path / 'fake'
    fake_dir.mkdir()
    fake_tool(fake_dir, 'cmake', 'cmake version 3.16.3')
    out = run_setup({}, path=f'{fake_dir}:{os.environ["PATH"]}')
    assert out.returncode != 0
    assert 'cmake: version 3.16 found, >= 3.21 required' in out.stderr, out.stderr


def test_no_cmake_no_make_no_compiler(tmp_path):
    out = run_setup({}, path=str(tmp_path))  # empty PATH directory
    assert out.returncode != 0
    for what in ('C compiler', 'C++ compiler', 'cmake: not found', 'make: not found'):
        assert what in out.stderr, out.stderr


def test_apt_ros_is_selected_when_its_setup_file_exists(tmp_path):
    """With an apt Jazzy (here: RACECAR_ROS_SETUP pointing at a stand-in file) setup.sh uses it
    instead of the wheels; only the selection is checked here (RACECAR_CHECK_ONLY)."""
    setup_bash = tmp_path / 'setup.bash'
    setup_bash.write_text('# stand-in for /opt/ros/jazzy/setup.bash\n')
    out = run_setup({'RACECAR_ROS_SETUP': str(setup_bash)})
    assert out.returncode == 0, out.stderr
    assert f'ROS: apt:{setup_bash}' in out.stdout
    missing = run_setup({'RACECAR_ROS_SETUP': str(tmp_path / 'nope.bash')})
    assert missing.returncode != 0 and 'does not exist' in missing.stderr
