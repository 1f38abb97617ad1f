"""How a stopped child process ended, in the words ``suite`` and the fixtures print
(nodes/infra/processes.py): its own exit, a signal it died of, a kill after the timeout."""
import signal
import subprocess
import sys

from racecar_sim_ros.nodes.infra.processes import stop_all, stop_process


def _python(code, ready=False):
    """A child Python running code; with ready, once it has printed its first line (its handlers set)."""
    proc = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    if ready:
        assert proc.stdout.readline().strip() == 'ready'
    return proc


def test_an_exit_of_its_own_a_signal_and_a_clean_stop_read_apart():
    own = _python('raise SystemExit(3)')
    own.wait(60)  # the event: it has exited before the stop is sent
    assert str(stop_process(own, 5.0)) == 'exited 3 on its own'

    sleeper = subprocess.Popen(['sleep', '60'])  # dies of the SIGTERM it is sent
    stopped = stop_process(sleeper, 30.0, signal.SIGTERM)
    assert (stopped.returncode, stopped.signalled, stopped.killed) == (-signal.SIGTERM, True, False)
    assert str(stopped) == 'killed by SIGTERM after SIGTERM'

    handler = _python('import signal, sys, time\n'
                      'signal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n'
                      'print("ready", flush=True)\n'
                      'time.sleep(60)\n', ready=True)
    ignorer = _python('import signal, time\n'
                      'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
                      'print("ready", flush=True)\n'
                      'time.sleep(60)\n', ready=True)
    out = stop_all([handler, ignorer], 2.0, signal.SIGINT)
    assert str(out[0]) == 'exited 0 after SIGINT'
    assert out[1].killed and str(out[1]) == 'KILLED (no exit within 2 s of SIGINT)'
