"""Shared main() plumbing for the node executables.

Every node executable (``ros2 run racecar_sim_ros <exe>`` or ``install/racecar_sim_ros/lib/
racecar_sim_ros/<exe>``) starts through :func:`run_node`: init rclpy, build the node, spin until
SIGINT/SIGTERM (or until the node sets ``failure``: the recorder's disk refused a write), then
stop cleanly in this (the main) thread: call the node's ``close()`` hook (finish recordings etc.),
destroy the node, ``rclpy.try_shutdown()``; exit code 0 (1 when ``failure`` was set).

Start-up errors are one line ``<exe>: error: ...`` on stderr and exit code 1, no traceback: a
missing or malformed ``--params-file`` (named), a bad ``-p``/``-r`` rule or unknown ROS argument,
a parameter of the wrong type or out of range (named, with the reason), an unknown override under
one of the node's parameter prefixes (``-p car.no_such:=1.0``: rclpy itself ignores overrides of
undeclared names), a bad car file, and another node of the same full name on the graph
(:class:`NameGuard`). What a node does on its own (an autostart run, a start-up report, periodic
status) waits for that check (:func:`when_name_checked`), so a refused duplicate publishes nothing
of it. ``<exe> --help`` / ``-h`` prints the usage with every parameter (default, unit, range) and
exits 0 (:func:`print_usage`: the node is built on a graph of its own and does nothing).

Why not ``rclpy.init()`` + ``rclpy.spin(node)``: rclpy's own signal handling (Jazzy) works from
a separate thread that first wakes the executors and then shuts the contexts down. Racing with
it, a process hung on SIGTERM (the woken executor saw the context still ok and went back into
an infinite wait; ~1 in 30 runs here), failed with "RCLError: failed to initialize wait set:
context is not valid", or crashed with SIGSEGV on SIGINT while the main thread was already
destroying the guard conditions that thread still triggered. So rclpy's signal handlers are
not installed; plain Python handlers set a flag, and the executor waits with a timeout
(``period``), so the flag is seen within ``period`` seconds. A second SIGINT raises
KeyboardInterrupt (to break out of a long callback). A callback that runs long delays the
shutdown until it returns: long work belongs in a MultiThreadedExecutor (``executor_factory``)
or must poll ``stop_requested``.
"""
import difflib
import os
import re
import signal
import sys
import tempfile
import threading
import time

import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from racecar_sim_ros.logs import topics
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.nodes.infra.delivery import PARTICIPANT_LEASE_S, use_short_lease
from racecar_sim_ros.nodes.infra.qos import qos_for

#: set when SIGINT/SIGTERM was received; long-running callbacks may poll it
stop_requested = threading.Event()

#: a node of the same full name seen this soon after the start: the new node refuses to run [s]
STARTUP_WINDOW_S = 3.0
#: the environment variable that sets the start-up window for a graph known to be private [s]
#: (the main job's own domain on this host: discovery there takes a fraction of a second)
NAME_CHECK_ENV = "RACECAR_NAME_CHECK_WINDOW_S"


def startup_window_s() -> float:
    """STARTUP_WINDOW_S, or RACECAR_NAME_CHECK_WINDOW_S when set (0.1 .. 60 s; StartupError else)."""
    text = os.environ.get(NAME_CHECK_ENV)
    if text is None:
        return STARTUP_WINDOW_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.1 <= value <= 60.0:
        raise StartupError(f"{NAME_CHECK_ENV} = {text!r}: allowed a number of seconds 0.1 .. 60")
    return value


#: how often the graph is searched for a node of the same name [s]
NAME_CHECK_PERIOD_S = 0.25
#: a duplicate seen at start must last this long before the node refuses: a node of that name that
#: was just killed stays on the graph until its participant lease (delivery.PARTICIPANT_LEASE_S) runs out
DUPLICATE_CONFIRM_S = PARTICIPANT_LEASE_S + 2.0


#: actions a node defers until its name is known to be its own (None: not started by run_node)
_after_name_check: list | None = None
#: run_node is building the node only to print its parameters (--help)
_describing = False
HELP_FLAGS = ("-h", "--help")


def describing() -> bool:
    """True while a node is built only for its ``--help`` (it must not load kernels or act)."""
    return _describing


def when_name_checked(action) -> None:
    """Run ``action()`` once this process's node is known to be the only one of its name: when
    run_node's :class:`NameGuard` passed its start-up window (a duplicate refuses and never runs
    it). At once for a node built outside run_node (in-process tests); never under ``--help``."""
    if _after_name_check is None:
        action()
    else:
        _after_name_check.append(action)


class StartupError(RacecarError):
    """A start-up input (params file, ``-p`` rule, parameter, name) is wrong: the one-line reason."""


def _on_signal(signum, _frame):
    if stop_requested.is_set() and signum == signal.SIGINT:
        raise KeyboardInterrupt
    stop_requested.set()


def split_ros_args(argv):
    """(own arguments, ['--ros-args', ...]) of an executable's argv."""
    if "--ros-args" in argv:
        k = argv.index("--ros-args")
        return argv[:k], argv[k:]
    return argv, []


def install_signal_handlers():
    """SIGINT/SIGTERM set :data:`stop_requested` (see the module doc); returns the old handlers.

    For executables that are not a spun node (e.g. replay) as well as for :func:`run_node`.
    """
    stop_requested.clear()
    old_handlers = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    # `suite` starts nodes with SIGINT/SIGTERM blocked, so a stop during the (slow) imports
    # waits here instead of killing the half-started process; a no-op otherwise.
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    return old_handlers


def program_name(args) -> str:
    """The executable's name for error lines (``sim_node`` for .../sim_node and .../sim_node.py)."""
    name = os.path.basename(args[0]) if args else ""
    return name.removesuffix(".py") or "node"


def _ros_arg_values(args, flag: str) -> list[str]:
    """The values of ``flag`` (e.g. --params-file) inside the ``--ros-args ... [--]`` sections."""
    out, inside = [], False
    for k, a in enumerate(args):
        if a == "--ros-args":
            inside = True
        elif a == "--":
            inside = False
        elif inside and a == flag and k + 1 < len(args):
            out.append(args[k + 1])
    return out


def check_params_files(args) -> None:
    """Every ``--params-file`` exists and is YAML (StartupError naming the file and the line);
    the ROS structure is checked by rcl at init."""
    for path in _ros_arg_values(args, "--params-file"):
        check_params_file(path)


def check_params_file(path: str) -> None:
    """``path`` exists and is YAML, else StartupError naming the file (and the line)."""
    import yaml

    if not os.path.isfile(path):
        raise StartupError(f"params file {path}: no such file")
    try:
        with open(path, encoding="utf-8") as f:
            yaml.safe_load(f)
    except OSError as e:
        raise StartupError(f"params file {path}: cannot be read ({e.strerror})") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise StartupError(f"params file {path}: not valid YAML: {problem}{where}") from None


def _rcl_reason(exc: Exception) -> str:
    """rcl's init error (``failed to initialize rcl: Couldn't parse ...``) as one short line."""
    if type(exc).__name__ == "UnknownROSArgsError":  # str() is the list: "['--foo', '--bar']"
        names = re.findall(r"'([^']*)'", str(exc))
        return f"unknown ROS argument(s): {' '.join(names) if names else exc}"
    msg = re.sub(r",? at /\S+:\d+", "", str(exc)).removeprefix("failed to initialize rcl: ").strip()
    m = re.match(r"Couldn't parse params file: '--params-file (.*)'\. Error: (.*)", msg)
    if m:
        return f"params file {m[1]}: {m[2]} (a ROS params file: <node or /**>: ros__parameters: name: value)"
    m = re.match(r"Couldn't parse parameter override rule: '(.*)'\. Error: .*", msg)
    if m:
        return f"parameter override '{m[1]}': expected -p NAME:=VALUE (VALUE in YAML, e.g. car.m0:=250.0)"
    m = re.match(r"Couldn't parse remap rule: '(.*)'\. Error: .*", msg)
    if m:
        hint = " (a namespace is absolute: __ns:=/car1)" if "__ns:=" in m[1] else " (expected -r FROM:=TO)"
        return f"remap rule '{m[1]}' is malformed{hint}"
    return msg


def init_rclpy(args) -> None:
    """``rclpy.init`` without rclpy's signal handlers; a bad argument raises StartupError (one
    line). rcl also logs "Failed to parse global arguments" to stderr: that is dropped on failure
    and passed through on success."""
    check_params_files(args)
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            ok = True
        except Exception as exc:  # RCLError, UnknownROSArgsError (rclpy._rclpy_pybind11)
            ok, error = False, exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        if not ok:
            raise StartupError(_rcl_reason(error)) from None
        captured.seek(0)
        text = captured.read()
        if text:
            os.write(2, text)


def misplaced_sections(node, args) -> list[str]:
    """Warnings for params-file sections named like this node without its namespace (``sim_node:``
    means ``/sim_node``, which a node in ``/racecar`` does not read: ``/**/sim_node:`` does)."""
    import yaml

    out = []
    if node.get_namespace() == "/":
        return out
    for path in _ros_arg_values(args, "--params-file"):
        with open(path, encoding="utf-8") as f:
            doc = yaml.safe_load(f)
        for key in doc if isinstance(doc, dict) else ():
            if isinstance(key, str) and key.lstrip("/") == node.get_name():
                out.append(f"params file {path}: section '{key}' is for /{node.get_name()}, not this node "
                           f"({node.get_fully_qualified_name()}): name it '/**/{node.get_name()}' or "
                           f"'{node.get_fully_qualified_name()}'")
    return out


def startup_reason(exc: BaseException) -> str:
    """One line for an exception raised while a node is built (parameters, car file, ...)."""
    text = str(exc)
    if isinstance(exc, InvalidParameterTypeException):
        m = re.match(r"Trying to set parameter '(.*?)' to '(.*)' of type '(\w+)', expecting type '(?:Type\.)?(\w+)'",
                     text)
        if m:
            return f"parameter {m[1]}: {m[2]!r} is of type {m[3].lower()}, expected a {m[4].lower()}"
    if isinstance(exc, InvalidParameterValueException):
        m = re.search(r"Reason: (parameter .*): \S+$", text, re.S)
        if m:  # param_checks' one line (a range refusal)
            return " ".join(m[1].split())
        m = re.match(r"Invalid parameter value \((.*)\) for parameter\. Reason: (.*): (\S+)$", text, re.S)
        if m:
            r = re.match(r"Parameter \S+ out of range Min: (\S+), Max: (\S+), value", m[2])
            why = f"out of range {r[1]} .. {r[2]}" if r else " ".join(m[2].split())
            return f"parameter {m[3]} = {m[1]}: {why}"
    if isinstance(exc, (ParameterException, RacecarError, ValueError, OSError)):
        return " ".join(text.split())
    return f"{type(exc).__name__}: {' '.join(text.split())}"


def unknown_overrides(node) -> list[str]:
    """Overrides (params file, ``-p``) of names the node did not declare, under one of the dotted
    prefixes it did declare (``car.``, ``event.``): typos. Other undeclared names may be meant
    for another node of a shared params file (``/**``) and are left alone."""
    overrides = getattr(node, "_parameter_overrides", {})  # rclpy keeps them there (Jazzy)
    declared = set(node._parameters)
    prefixes = {n.rsplit(".", 1)[0] + "." for n in declared if "." in n}
    return sorted(n for n in overrides if n not in declared and any(n.startswith(p) for p in prefixes))


def check_overrides(node) -> None:
    """StartupError for an unknown override under the node's prefixes, with the closest names."""
    unknown = unknown_overrides(node)
    if not unknown:
        return
    declared = sorted(node._parameters)
    hints = []
    for n in unknown:
        close = difflib.get_close_matches(n, declared, n=2)
        hints.append(n + (f" (did you mean {' or '.join(close)}?)" if close else ""))
    raise StartupError(f"unknown parameter{'s' if len(unknown) > 1 else ''} of {node.get_fully_qualified_name()}: "
                       + ", ".join(hints))


class NameGuard:
    """Watches the graph for another node of this node's full name (namespace + name).

    Found within ``window_s`` of the start and still there after DUPLICATE_CONFIRM_S (a node of that
    name killed just before is gone by then): :attr:`refusal` is set (run_node then exits 1 with it).
    Found later (discovery can be slower than the window on a busy machine, or the other node
    started later): an ERROR on ``/diagnostics`` every check while it lasts, one OK when it is gone,
    and an error in the log. Logs once when the window passed without a duplicate."""

    def __init__(self, node, window_s: float = STARTUP_WINDOW_S, period_s: float = NAME_CHECK_PERIOD_S):
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = node
        self.name = node.get_fully_qualified_name()
        self.window_s = window_s
        self.refusal: str | None = None
        self.duplicate = False
        self._t0 = time.monotonic()
        self._in_window = True
        self._dup_since: float | None = None
        self._pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, qos_for(topics.DIAGNOSTICS))
        self._timer = node.create_timer(period_s, self.check, callback_group=MutuallyExclusiveCallbackGroup())
        global _after_name_check
        self._deferred, _after_name_check = _after_name_check or [], None

    def _run_deferred(self) -> None:
        """What the node deferred until its name was checked (when_name_checked), in order."""
        deferred, self._deferred = self._deferred, []
        for action in deferred:
            action()

    def others(self) -> int:
        """How many other nodes of this full name the graph shows."""
        same = sum(1 for n, ns in self.node.get_node_names_and_namespaces()
                   if f"{ns.rstrip('/')}/{n}" == self.name)
        return max(0, same - 1)  # the node itself is in the list

    def check(self) -> None:
        n = self.others()
        domain = os.environ.get("ROS_DOMAIN_ID", "0")
        if self._in_window:
            now = time.monotonic()
            if n and self._dup_since is None:
                self._dup_since = now  # it may be a node of this name that was just killed: wait out its lease
            elif not n:
                self._dup_since = None
            if n and now - self._dup_since >= DUPLICATE_CONFIRM_S:
                self.refusal = (f"another node named {self.name} is already running on this ROS graph "
                                f"(ROS_DOMAIN_ID {domain}): stop it, or start this one under another namespace "
                                f"(--ros-args -r __ns:=/car2) or name (-r __node:=NAME)")
                return
            if n or now - self._t0 < self.window_s:
                return
            self._in_window = False
            self.node.get_logger().info(f"no other node named {self.name} on the graph")
            self._run_deferred()
        if n and not self.duplicate:
            self.node.get_logger().error(f"{n} other node(s) named {self.name} appeared on the graph "
                                         f"(ROS_DOMAIN_ID {domain}): parameters, services and topics are ambiguous")
        if n or self.duplicate:
            self._publish(n)
        self.duplicate = bool(n)

    def _publish(self, n: int) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus

        from racecar_sim_ros.nodes.infra.conversions import diagnostic_array

        arr = diagnostic_array({"node": self.name, "others": n}, name=f"racecar_sim: {self.name} name",
                               hardware_id="", ok=not n, stamp=self.node.get_clock().now().to_msg(),
                               message=(f"{n} other node(s) named {self.name} on the graph" if n
                                        else f"no other node named {self.name} any more"))
        if n:
            arr.status[0].level = DiagnosticStatus.ERROR
        self._pub.publish(arr)


_warmed_up = False


def warm_up_kernels(paths: bool = False) -> float:
    """Load the model's compiled kernels once per process (numba's on-disk cache, which
    scripts/setup.sh fills; compiled and cached here if it is missing or stale): a short run, a
    serial, a parallel and a lockstep batch. So the node's first request costs what later ones do (numba's
    own first-use set-up, ~1 s, is paid here too; RecordingNode calls it before the node offers
    any service). ``paths``: also the filter node's screen,
    the optimizer node's default request on the default car and the lap batches (what setup.sh runs). Stops early
    when a stop was requested. Returns the seconds it took."""
    global _warmed_up
    t0 = time.perf_counter()
    if _warmed_up and not paths:
        return 0.0
    from racecar_sim_ros.model import Car, Event, load_car, simulate, simulate_batch
    from racecar_sim_ros.model.sim import LANES_MIN_ROWS, PARALLEL_MIN_ROWS

    car = load_car()
    event = Event.duration(0.05)
    steps = [lambda: simulate(car.params, event), lambda: simulate_batch([car.params], event),
             lambda: simulate_batch([car.params] * PARALLEL_MIN_ROWS, event, sample_t=[0.0, 0.01]),
             lambda: simulate_batch([car.params] * LANES_MIN_ROWS, event)]
    if paths:
        from racecar_sim_ros.analysis.optimize import optimize_gear_ratio
        from racecar_sim_ros.analysis.sensitivity import screen
        from racecar_sim_ros.model.laps import Driver, simulate_laps
        from racecar_sim_ros.model.track import track_from_dict

        short = track_from_dict({"segments": [{"straight_m": 5}]}, "warm-up")
        steps += [lambda: screen(Car(car.params, car.uncertainty, car.name), event=Event.speed_kmh(40.0)),
                  lambda: optimize_gear_ratio(car.params, "time_to_speed", None, (3.0, 5.0), "exact"),
                  lambda: simulate_laps(car.params, short, Driver(), [4.0]),  # a lap per thread, and in lockstep
                  lambda: simulate_laps(car.params, short, Driver(), [4.0] * LANES_MIN_ROWS)]
    for step in steps:
        if stop_requested.is_set():
            return time.perf_counter() - t0
        step()
    _warmed_up = True
    return time.perf_counter() - t0


def spin_until_shutdown(node, executor=None, period=0.1, done=None):
    """Spin ``node`` until a stop was requested, its context was shut down or ``done()``."""
    executor = executor or SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not stop_requested.is_set() and node.context.ok() and not (done and done()):
            executor.spin_once(timeout_sec=period)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)


def _close(node) -> None:
    """The node's close() hook (finish recordings), then destroy it."""
    # a second Ctrl-C must not interrupt the finishing of recordings
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    close = getattr(node, 'close', None)
    if callable(close):
        try:
            close()
        except Exception as exc:  # keep shutting down
            print(f'error while closing node: {exc}', file=sys.stderr)
    node.destroy_node()


def run_node(node_factory, args=None, executor_factory=None, period=0.1):
    """Run the node returned by ``node_factory()`` until SIGINT/SIGTERM; returns an exit code
    (0; 1 after a start-up error, printed as one line ``<exe>: error: ...``). A node that sets its
    attribute ``failure`` (a reason, e.g. the recorder's disk is full) is stopped and closed as on
    SIGINT, and the exit code is 1 (also when ``close()`` sets it).

    ``executor_factory(context)`` may give e.g. a MultiThreadedExecutor; default single-threaded.
    """
    if args is None:
        args = sys.argv
    prog = program_name(args)
    if any(a in HELP_FLAGS for a in split_ros_args(list(args))[0][1:]):
        return print_usage(node_factory, args, prog)
    old_handlers = install_signal_handlers()
    node = None
    code = 0
    try:
        use_short_lease()  # a killed peer is dropped in ~3 s: it must not stall this node's writers
        init_rclpy(args)
        if stop_requested.is_set():  # stopped while starting (e.g. suite stopped at once): nothing to build
            return code
        window_s = startup_window_s()  # a bad RACECAR_NAME_CHECK_WINDOW_S: refused before the node is built
        global _after_name_check
        _after_name_check = []  # the node's actions wait for the NameGuard below
        try:
            node = node_factory()
            check_overrides(node)
            for warning in misplaced_sections(node, args):
                node.get_logger().warn(warning)
        except (KeyboardInterrupt, ExternalShutdownException):
            raise
        except Exception as exc:
            raise StartupError(startup_reason(exc)) from None
        guard = NameGuard(node, window_s=window_s)
        executor = executor_factory(node.context) if executor_factory else None
        spin_until_shutdown(node, executor, period,
                            done=lambda: guard.refusal is not None or getattr(node, 'failure', None) is not None)
        if guard.refusal is not None:
            raise StartupError(guard.refusal)
        node.get_logger().info('shutting down')
    except StartupError as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        if node is not None:
            node.get_logger().info('shutting down')
    except Exception as exc:  # report, then exit non-zero
        if node is not None and node.context.ok():
            node.get_logger().fatal(f'{type(exc).__name__}: {exc}')
        else:
            print(f'{prog}: error: {type(exc).__name__}: {exc}', file=sys.stderr)
        code = 1
    finally:
        _after_name_check = None
        if node is not None:
            _close(node)
            if getattr(node, 'failure', None) is not None and code == 0:
                code = 1
        rclpy.try_shutdown()
        for s, h in old_handlers.items():
            signal.signal(s, h)
    return code


def usage_text(node, prog: str) -> str:
    """``<prog> --help``: how to run it and every parameter of ``node`` with its default, its
    description (unit) and its range."""
    from rclpy.parameter import parameter_value_to_python

    lines = [f"usage: {prog} [-h] [--ros-args [-r __ns:=/NAMESPACE] [-p NAME:=VALUE ...] [--params-file FILE]]",
             "", f"{node.get_fully_qualified_name()}: parameters (name = default: description [unit], range):"]
    for name in sorted(node._parameters):
        if name == "use_sim_time":
            continue
        d = node.describe_parameter(name)
        value = parameter_value_to_python(node.get_parameter(name).get_parameter_value())
        text = f"  {name} = {value!r}: {' '.join(d.description.split())}"
        for r in (*d.floating_point_range, *d.integer_range):
            text += "" if "allowed" in d.description else f"; {r.from_value} .. {r.to_value}"
        if d.read_only and "start-up" not in d.description:
            text += "; read at start-up"
        lines.append(text)
    return "\n".join(lines)


def print_usage(node_factory, args, prog: str) -> int:
    """Build the node on a graph of its own (no discovery), print :func:`usage_text`, exit 0;
    the node neither loads kernels nor acts. A bad ROS argument is the usual one-line error."""
    global _describing, _after_name_check
    _describing, _after_name_check = True, []
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    os.environ.pop("ROS_STATIC_PEERS", None)
    node = None
    try:
        init_rclpy([a for a in args if a not in HELP_FLAGS] + ["--ros-args", "--log-level", "fatal"])
        node = node_factory()
        print(usage_text(node, prog))
        return 0
    except Exception as exc:
        reason = exc if isinstance(exc, StartupError) else startup_reason(exc)
        print(f"{prog}: error: {reason}", file=sys.stderr)
        return 1
    finally:
        _describing, _after_name_check = False, None
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def node_main(factory, parser=None, executor_factory=None):
    """The ``main(argv=None)`` of every node executable (``argv``: the arguments after the program
    name; None: ``sys.argv[1:]``), run by :func:`run_node`: ``factory()`` builds the node, or, with
    ``parser()`` (an argparse parser of the executable's own arguments, those before
    ``--ros-args``), ``factory(args)`` from the parsed ones (a bad one: argparse's usage line,
    exit 2). After the node has shut down the process only exits: the objects left are frozen out
    of the garbage collector first, so the interpreter's final collections over the compiled
    model's (numba/llvmlite) objects do not take 0.5 s (1-1.5 s on a busy machine) of the 2 s a
    stop may take. Not for in-process use."""
    import gc

    def main(argv=None):
        prog = program_name(sys.argv)
        argv = list(sys.argv[1:] if argv is None else argv)
        if parser is None:
            code = run_node(factory, [prog, *argv], executor_factory)
        else:
            own, ros_args = split_ros_args(argv)
            args = parser().parse_args(own)
            code = run_node(lambda: factory(args), [prog, *ros_args], executor_factory)
        gc.freeze()
        return code

    main.__doc__ = f"Run {getattr(factory, '__name__', 'the node')} until SIGINT/SIGTERM; returns the exit code."
    return main
