"""Shared pytest fixtures for racecar_sim_ros.

How the test environment is set up
----------------------------------
``bash scripts/test.sh`` runs ``scripts/setup.sh`` (venv + colcon build), sources
``scripts/env.sh`` (venv, ROS 2, ``install/setup.bash``) and starts ``python -m pytest test``
from the repository root with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a per-run
``ROS_DOMAIN_ID``. So inside a test:

* ``import rclpy`` and the generated types (``racecar_sim_interfaces.msg`` / ``.srv``, std_msgs,
  sensor_msgs, ...) just work: PYTHONPATH, LD_LIBRARY_PATH and AMENT_PREFIX_PATH come from
  ``install/setup.bash``; the wheels' ``.pth`` bootstrapper has already re-executed the
  interpreter with the ROS libraries on LD_LIBRARY_PATH before pytest started.
* ``import racecar_sim_ros`` resolves to the source tree (repo root on sys.path, and the
  symlink-install in build/), so edits need no rebuild.
* Child processes (installed executables) inherit that environment: use ``ros_env`` /
  ``node_process``.

test/ mirrors the package (test/model, test/measured, test/logs, test/analysis, test/cli, test/nodes,
test/app, test/project); shared corpora and data stay at the top. Core tests must not need ROS:
this module imports rclpy only inside the ROS fixtures, and a module that needs ROS gets the
marker ``ros`` (``ROS_NEEDS``), so ``python -m pytest -m "not ros"`` runs the rest in any
environment that has numpy etc. ``wait_until(predicate, timeout)`` is the one wait (events, never
wall time); ``ros_graph.spin_until`` is it with executor turns between the checks.

Fixtures for ROS tests (real graph, no mocks):

* ``ros_graph``: a fresh rclpy ``Context`` (initialised without signal handlers) with a
  ``SingleThreadedExecutor``; ``ros_graph.node(name)`` creates a plain node,
  ``ros_graph.add(node)`` registers a node built with ``context=ros_graph.context``,
  ``ros_graph.spin_until(pred, timeout)``, ``ros_graph.call(client, request)``,
  ``ros_graph.wait_for_nodes(names)``. Everything is destroyed and the context shut down after
  the test.
* ``node_process``: ``node_process('sim_node', '--ros-args', ...)`` starts an installed
  executable from ``install/racecar_sim_ros/lib/racecar_sim_ros/`` (where ``ros2 run`` looks);
  it is stopped (SIGINT, then SIGKILL: ``racecar_sim_ros.nodes.infra.processes``) after the test.
* ``repo_root``, ``install_base``, ``ros_env``.

A guard (``GraphGuard``, autouse) watches the test graph from its own context for the whole
session: after each test file every node that file put on the graph must be gone (a stopped
process's node may stay until its participant lease runs out), else that file's last test errors
at teardown, naming the nodes left behind (later files are not failed for the same nodes). Hidden
nodes (``_ros2cli_daemon_...``) are not counted.
"""
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from racecar_sim_ros.nodes.infra.processes import stop_process

REPO_ROOT = Path(__file__).resolve().parents[1]
INSTALL_BASE = Path(os.environ.get('RACECAR_INSTALL_BASE', REPO_ROOT / 'install'))
PKG = 'racecar_sim_ros'
IFACE_PKG = 'racecar_sim_interfaces'

# A private ROS graph even when pytest is started without scripts/test.sh (rcl reads these at
# rclpy.init, and child processes inherit them).
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
# Generated message classes check field types/ranges on assignment only when this is '1'
# (off by default since Jazzy): on in tests, so a wrong type in node code fails loudly. It is
# read when a generated module is imported, so it must be set before any msg import (here, and
# inherited by child processes).
os.environ.setdefault('ROS_PYTHON_CHECK_FIELDS', '1')
# A suite started in the background of a script (`bash .ci/run &`, nohup) inherits SIGINT ignored,
# and so would every child it starts: Ctrl-C (the tests of interrupting a run, the busy loops'
# stop) would then do nothing. Python's own handler again; exec'd children get the default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def wait_until(predicate, timeout=60.0, step=0.02, between=None):
    """The one wait of the tests: returns predicate()'s value as soon as it is true, or its last
    value once ``timeout`` [s] has passed (a failure bound, generous for a busy machine, never the
    condition). ``between(step)`` runs while waiting (e.g. one executor turn); default a sleep."""
    deadline = time.monotonic() + timeout
    pause = between or time.sleep
    while True:
        value = predicate()
        if value or time.monotonic() > deadline:
            return value
        pause(step)


# A module that needs the ROS environment (rclpy, the interfaces, the installed executables) says
# so in its source with one of these; its tests get the marker ``ros`` (``-m "not ros"``: the rest)
ROS_NEEDS = ('require_rclpy(', 'installed_executable', 'node_process', 'ros_graph', 'ros_env', 'import rclpy',
             'from rclpy')


def pytest_collection_modifyitems(config, items):
    needs: dict = {}
    for item in items:
        path = Path(str(item.fspath))
        if path not in needs:
            text = path.read_text(errors='replace')
            needs[path] = any(n in text for n in ROS_NEEDS)
        if needs[path]:
            item.add_marker(pytest.mark.ros)


def require_rclpy():
    """Import rclpy, failing (not skipping) with the fix when the environment is not set up."""
    try:
        import rclpy  # noqa: F401
        import racecar_sim_interfaces.msg  # noqa: F401
    except ImportError as exc:
        pytest.fail(f'ROS environment not available ({exc}). Run the tests with '
                    '`bash scripts/test.sh`, or `source scripts/env.sh` first.', pytrace=False)
    return rclpy


class RosGraph:
    """A private rclpy context + executor for one test."""

    def __init__(self, context):
        from rclpy.executors import SingleThreadedExecutor
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self._nodes = []

    def node(self, name, **kwargs):
        from rclpy.node import Node
        return self.add(Node(name, context=self.context, **kwargs))

    def add(self, node):
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def spin_until(self, predicate, timeout=60.0, step=0.02):
        """Spin the executor until predicate() is true; returns its last value. ``timeout`` [s] is
        only a failure bound (generous: the suite must pass on a busy machine), never the condition."""
        value = wait_until(predicate, timeout, step, lambda s: self.executor.spin_once(timeout_sec=s))
        return True if value else value

    def call(self, client, request, timeout=60.0):
        """Wait for the service, call it, spin until the response; returns the response."""
        assert self.spin_until(client.service_is_ready, timeout), \
            f'service {client.srv_name} not available after {timeout} s'
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout), \
            f'no response from {client.srv_name} within {timeout} s'
        return future.result()

    def wait_for_nodes(self, names, timeout=60.0):
        """Spin until every node name in names is visible on the graph; returns the names seen."""
        probe = self._nodes[0] if self._nodes else self.node('racecar_test_probe')
        seen = set()

        def all_seen():
            seen.clear()
            seen.update(probe.get_node_names())
            return set(names) <= seen

        self.spin_until(all_seen, timeout, step=0.1)
        return set(seen)

    def wait_for_nodes_gone(self, full_names, timeout=120.0):
        """Spin until no node of ``full_names`` ('/racecar/filter_node') is on the graph (the
        previous test's process may linger there until its participant lease runs out, longer on
        a busy machine); returns True when they are gone."""
        probe = self._nodes[0] if self._nodes else self.node('racecar_test_probe')

        def gone():
            seen = {f"{ns.rstrip('/')}/{n}" for n, ns in probe.get_node_names_and_namespaces()}
            return not seen & set(full_names)

        return self.spin_until(gone, timeout, step=0.1)

    def close(self):
        """Destroy every node (one that fails to destroy does not leave the others on the graph for
        the tests after it), shut the executor down, then raise the first failure, if any."""
        errors = []
        for node in reversed(self._nodes):
            try:
                self.executor.remove_node(node)
            except Exception:
                pass
            try:
                node.destroy_node()
                for waitable in list(node.waitables):  # action clients/servers: rclpy's destroy_node
                    waitable.destroy()                 # leaves them, and they keep the node on the graph
            except Exception as e:
                errors.append(e)
        self._nodes.clear()
        self.executor.shutdown(timeout_sec=1.0)
        if errors:
            raise errors[0]


class GraphGuard:
    """A probe node on its own context, alive for the session, that sees what each test file left."""

    NAME = 'racecar_test_graph_guard'

    def __init__(self, rclpy):
        from rclpy.context import Context
        from rclpy.signals import SignalHandlerOptions
        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.graph = RosGraph(self.context)
        self.probe = self.graph.node(self.NAME, enable_rosout=False, start_parameter_services=False)
        self.reported = Counter()

    def others(self):
        """Full names of the nodes on the graph but this probe, hidden ones and those an earlier
        file was already failed for (a Counter: two nodes of one name count twice)."""
        seen = Counter(f"{ns.rstrip('/')}/{n}" for n, ns in self.probe.get_node_names_and_namespaces()
                       if n != self.NAME and not n.startswith('_'))
        return seen - self.reported

    def left_behind(self, timeout=90.0):
        """Spin until the graph holds no other node; returns the full names still there after
        timeout [s] (a bound for lease expiry on a busy machine, never the condition), and counts
        them as reported so the files after this one are not failed for them."""
        self.graph.spin_until(lambda: not self.others(), timeout, step=0.1)
        left = self.others()
        self.reported += left
        return sorted(left.elements())

    def close(self):
        self.graph.close()
        self._rclpy.try_shutdown(context=self.context)


@pytest.fixture(scope='session')
def graph_guard():
    """The session's GraphGuard, or None where ROS is not available (core-only environments)."""
    try:
        import rclpy
    except ImportError:
        yield None
        return
    guard = GraphGuard(rclpy)
    try:
        yield guard
    finally:
        guard.close()


@pytest.fixture(scope='module', autouse=True)
def no_nodes_left_behind(request, graph_guard):
    """Errors the test file that leaves a node on the test graph behind it."""
    yield
    if graph_guard is not None:
        left = graph_guard.left_behind()
        if left:
            pytest.fail(f'{request.module.__name__} left nodes on the test graph: {left}', pytrace=False)


@pytest.fixture
def repo_root():
    return REPO_ROOT


@pytest.fixture
def install_base():
    return INSTALL_BASE


@pytest.fixture
def ros_env():
    """Environment for child processes: this one (ROS paths, private domain)."""
    return dict(os.environ)


@pytest.fixture
def ros_graph():
    rclpy = require_rclpy()
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions
    context = Context()
    # no signal handlers: Ctrl-C and pytest-timeout keep working as usual
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    graph = RosGraph(context)
    try:
        yield graph
    finally:
        graph.close()
        rclpy.try_shutdown(context=context)


def installed_executable(name):
    """Path of an installed executable of racecar_sim_ros, where `ros2 run` looks for it."""
    return INSTALL_BASE / PKG / 'lib' / PKG / name


class NodeProcess:
    """An installed executable running as a child process; output goes to a log file."""

    def __init__(self, exe, args, env, log_path):
        self.exe = exe
        self.log_path = log_path
        self._log = open(log_path, 'wb')
        self.proc = subprocess.Popen([str(exe), *args], env=env, stdin=subprocess.DEVNULL,
                                     stdout=self._log, stderr=subprocess.STDOUT)

    def output(self):
        return self.log_path.read_text(errors='replace')

    def wait_for_output(self, text, timeout=60.0):
        wait_until(lambda: text in self.output() or self.proc.poll() is not None, timeout, 0.05)
        return text in self.output()

    def stop(self, sig=signal.SIGINT, timeout=30.0):
        """Send sig, wait for exit; returns the exit code (kills and fails after timeout)."""
        if stop_process(self.proc, timeout, sig).killed:
            pytest.fail(f'{self.exe.name} did not exit within {timeout} s of signal {sig!r}:\n'
                        + self.output())
        self.close()
        return self.proc.returncode

    def close(self):
        """Stop the process if it still runs (SIGINT, 10 s, then SIGKILL) and close its log."""
        stop_process(self.proc, 10.0)
        self._log.close()


@pytest.fixture
def node_process(tmp_path, ros_env):
    procs = []

    def start(name, *args, env=None):
        exe = installed_executable(name)
        assert exe.is_file(), f'{exe} missing: run scripts/setup.sh'
        proc = NodeProcess(exe, args, env or ros_env, tmp_path / f'{name}-{len(procs)}.log')
        procs.append(proc)
        return proc

    yield start
    for p in procs:
        p.close()


@pytest.fixture
def python_exe():
    """The interpreter running the tests (the venv's)."""
    return sys.executable
