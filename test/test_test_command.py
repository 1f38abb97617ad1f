"""scripts/test.sh (the README's test command, run by .ci/run): "no tests collected" fails, and
a failing test's exit code comes through the wheels' re-exec bootstrapper."""
import os
import subprocess

import pytest

from conftest import REPO_ROOT

pytestmark = pytest.mark.timeout(180)


def run_test_sh(*args):
    env = dict(os.environ, RACECAR_SKIP_SETUP='1')  # this run already set up
    return subprocess.run(['bash', str(REPO_ROOT / 'scripts' / 'test.sh'), *args], env=env,
                          capture_output=True, text=True, timeout=170, cwd=REPO_ROOT)


def test_ci_run_calls_exactly_the_readme_command():
    lines = (REPO_ROOT / '.ci' / 'run').read_text().splitlines()
    assert lines[0] == '#!/usr/bin/env bash'
    assert [line for line in lines[1:] if line.strip()] == ['bash scripts/test.sh']
    readme = (REPO_ROOT / 'README.md').read_text()
    # the README starts with the two commands: the main job, then exactly this test command
    first_block = readme.split('```sh\n', 1)[1].split('```', 1)[0]
    cmds = [line.split('#')[0].strip() for line in first_block.splitlines() if line.strip()]
    assert cmds == ['bash scripts/main_job.sh', 'bash scripts/test.sh']
    assert readme.index('```sh') < readme.index('\n## ')


def test_no_tests_collected_is_a_failure():
    out = run_test_sh('-p', 'no:cacheprovider', '-k', 'zz_no_such_test_anywhere')
    assert out.returncode == 1, out.stdout + out.stderr
    assert 'collected no tests (exit 5)' in out.stderr


def test_failing_test_exit_code_propagates(tmp_path):
    failing = tmp_path / 'test_zz_intentional.py'
    failing.write_text('def test_zz_intentional_failure():\n    assert 1 == 2\n')
    out = run_test_sh('-p', 'no:cacheprovider', str(failing), '-k', 'zz_intentional_failure')
    assert out.returncode == 1, out.stdout + out.stderr
    assert '1 failed' in out.stdout
