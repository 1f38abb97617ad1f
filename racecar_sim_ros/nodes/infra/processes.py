"""Stopping child processes: a signal, a wait, then SIGKILL. The one copy of that sequence, used
by ``suite``, the main job, the benchmarks and the test fixtures. No ROS import.
"""
from __future__ import annotations

import signal
import subprocess
import time
from dataclasses import dataclass
from typing import Iterable


@dataclass(frozen=True)
class Stopped:
    """How a process ended: its exit code, whether ``sig`` was sent (it was still running) and
    whether it had to be killed (no exit within ``timeout_s`` of ``sig``)."""

    returncode: int
    signalled: bool
    killed: bool
    sig: int
    timeout_s: float

    def __str__(self) -> str:
        name = _signal_name(self.sig)
        if self.killed:
            return f"KILLED (no exit within {self.timeout_s:g} s of {name})"
        how = f"killed by {_signal_name(-self.returncode)}" if self.returncode < 0 else f"exited {self.returncode}"
        return how + (f" after {name}" if self.signalled else " on its own")


def _signal_name(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return f"signal {num}"


def stop_all(procs: Iterable[subprocess.Popen], timeout_s: float = 10.0,
             sig: int = signal.SIGINT) -> list[Stopped]:
    """Send ``sig`` to every process still running, wait for all of them together (one deadline
    ``timeout_s`` seconds away), SIGKILL those still running then. Returns how each ended, in order."""
    procs = list(procs)
    signalled = []
    for proc in procs:
        running = proc.poll() is None
        if running:
            proc.send_signal(sig)
        signalled.append(running)
    deadline = time.monotonic() + timeout_s
    out = []
    for proc, sent in zip(procs, signalled):
        killed = False
        try:
            proc.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            killed = True
        out.append(Stopped(proc.returncode, sent, killed, sig, timeout_s))
    return out


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0, sig: int = signal.SIGINT) -> Stopped:
    """Send ``sig`` if the process still runs, wait up to ``timeout_s`` seconds, then SIGKILL it.
    Returns how it ended (``str()`` of it reads e.g. ``exited 0 after SIGINT``)."""
    return stop_all([proc], timeout_s, sig)[0]
