"""scripts/test.sh (the README's test command, run by .ci/run): "no tests collected" fails, and
a failing test's exit code comes through the wheels' re-exec bootstrapper; RACECAR_TEST_BUSY=N /
--busy N runs N CPU-burning loops beside pytest and stops them when it ends (also on Ctrl-C)."""
import os
import re
import signal
import subprocess
import time

import pytest

from conftest import REPO_ROOT

pytestmark = pytest.mark.timeout(180)


def run_test_sh(*args, **extra_env):
    env = dict(os.environ, RACECAR_SKIP_SETUP='1')  # this run already set up
    env.pop('RACECAR_TEST_BUSY', None)  # an outer run's busy loops are not this run's
    env.update(extra_env)
    return subprocess.run(['bash', str(REPO_ROOT / 'scripts' / 'test.sh'), *args], env=env,
                          capture_output=True, text=True, timeout=170, cwd=REPO_ROOT)


# The inner test: every busy PIDs test.sh exported is one of its loops and burns CPU while pytest runs
# (its CPU time grows: an event, bounded); it writes the PIDs it saw, then (with a release file
# named) waits to be interrupted.
PROBE = """import os, time
from pathlib import Path

def cpu_ticks(pid):
    return sum(int(x) for x in Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[11:13])

def test_zz_busy_probe():
    pids = [int(p) for p in os.environ['RACECAR_TEST_BUSY_PIDS'].split()]
    for pid in pids:
        assert b'racecar-test-busy' in Path(f'/proc/{pid}/cmdline').read_bytes()
        t0, deadline = cpu_ticks(pid), time.monotonic() + 60
        while cpu_ticks(pid) <= t0 + 10 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert cpu_ticks(pid) > t0 + 10, pid
    Path(os.environ['PROBE_OUT']).write_text(' '.join(map(str, pids)))
    release = os.environ.get('PROBE_RELEASE')
    deadline = time.monotonic() + 120
    while release and not Path(release).exists() and time.monotonic() < deadline:
        time.sleep(0.05)
"""


def busy_pids_printed(out):
    m = re.search(r'test\.sh: (\d+) busy loops running beside the tests \(PIDs ([\d ]+)\)', out)
    assert m, out
    pids = [int(p) for p in m.group(2).split()]
    assert len(pids) == int(m.group(1))
    return pids


def is_busy_loop(pid):
    try:
        return b'racecar-test-busy' in open(f'/proc/{pid}/cmdline', 'rb').read()
    except OSError:
        return False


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


def test_a_path_runs_only_what_it_names(tmp_path):
    one = tmp_path / 'test_zz_only_this.py'
    one.write_text('def test_zz_only_this():\n    pass\n')
    out = run_test_sh('-p', 'no:cacheprovider', f'{one}::test_zz_only_this')
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'collected 1 item' in out.stdout and '1 passed' in out.stdout, out.stdout


def test_busy_loops_run_beside_pytest_and_are_stopped_after(tmp_path):
    probe, seen = tmp_path / 'test_zz_busy_probe.py', tmp_path / 'seen'
    probe.write_text(PROBE)
    out = run_test_sh('-p', 'no:cacheprovider', str(probe), '-k', 'zz_busy_probe', RACECAR_TEST_BUSY='2',
                      PROBE_OUT=str(seen))
    assert out.returncode == 0, out.stdout + out.stderr
    assert '1 passed' in out.stdout, out.stdout
    pids = busy_pids_printed(out.stdout)
    assert len(pids) == 2 and seen.read_text().split() == [str(p) for p in pids]
    assert f'busy loops stopped (PIDs {" ".join(map(str, pids))})' in out.stdout
    assert not any(is_busy_loop(p) for p in pids), pids


def test_busy_loops_stop_on_ctrl_c_and_the_option_is_not_passed_to_pytest(tmp_path):
    probe, seen, log = tmp_path / 'test_zz_busy_probe.py', tmp_path / 'seen', tmp_path / 'out.log'
    probe.write_text(PROBE)
    env = dict(os.environ, RACECAR_SKIP_SETUP='1', PROBE_OUT=str(seen), PROBE_RELEASE=str(tmp_path / 'never'))
    env.pop('RACECAR_TEST_BUSY', None)
    with open(log, 'wb') as f:
        proc = subprocess.Popen(['bash', str(REPO_ROOT / 'scripts' / 'test.sh'), '--busy', '1', '-p', 'no:cacheprovider',
                                 str(probe), '-k', 'zz_busy_probe'], env=env, cwd=REPO_ROOT, stdout=f,
                                stderr=subprocess.STDOUT, start_new_session=True)
        try:
            deadline = time.monotonic() + 150  # a failure bound: the event is the probe's file
            while not seen.exists() and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
            assert seen.exists(), log.read_text()
            os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the whole foreground group (bash, pytest, loops)
            rc = proc.wait(60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    text = log.read_text()
    pids = busy_pids_printed(text)
    assert rc != 0 and seen.read_text().split() == [str(p) for p in pids], (rc, text)
    assert f'busy loops stopped (PIDs {pids[0]})' in text, text
    assert not is_busy_loop(pids[0]), text


def test_busy_option_refuses_a_bad_count():
    out = run_test_sh('--busy', 'two')
    assert out.returncode == 2, out.stdout + out.stderr
    assert "busy loops (RACECAR_TEST_BUSY / --busy) = 'two': must be a whole number 0..64" in out.stderr
