"""Shared main() plumbing for the node executables.

Every node executable (``ros2 run racecar_sim_ros <exe>`` or ``install/racecar_sim_ros/lib/
racecar_sim_ros/<exe>``) starts through :func:`run_node`: init rclpy, build the node, spin until
SIGINT/SIGTERM, then stop cleanly in this (the main) thread: call the node's ``close()`` hook
(finish recordings etc.), destroy the node, ``rclpy.try_shutdown()``; exit code 0.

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
import signal
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

#: set when SIGINT/SIGTERM was received; long-running callbacks may poll it
stop_requested = threading.Event()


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


def spin_until_shutdown(node, executor=None, period=0.1):
    """Spin ``node`` until a stop was requested or its context was shut down."""
    executor = executor or SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not stop_requested.is_set() and node.context.ok():
            executor.spin_once(timeout_sec=period)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)


def run_node(node_factory, args=None, executor_factory=None, period=0.1):
    """Run the node returned by ``node_factory()`` until SIGINT/SIGTERM; returns an exit code.

    ``executor_factory(context)`` may give e.g. a MultiThreadedExecutor; default single-threaded.
    """
    if args is None:
        args = sys.argv
    old_handlers = install_signal_handlers()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        node = node_factory()
        executor = executor_factory(node.context) if executor_factory else None
        spin_until_shutdown(node, executor, period)
        node.get_logger().info('shutting down')
    except (KeyboardInterrupt, ExternalShutdownException):
        if node is not None:
            node.get_logger().info('shutting down')
    except Exception as exc:  # report, then exit non-zero
        if node is not None and node.context.ok():
            node.get_logger().fatal(f'{type(exc).__name__}: {exc}')
        else:
            print(f'error: {type(exc).__name__}: {exc}', file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            # a second Ctrl-C must not interrupt the finishing of recordings
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            close = getattr(node, 'close', None)
            if callable(close):
                try:
                    close()
                except Exception as exc:  # keep shutting down
                    print(f'error while closing node: {exc}', file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
        for s, h in old_handlers.items():
            signal.signal(s, h)
    return code


def node_main(node_class, executor_factory=None):
    """The ``main(args=None)`` of a node executable: :func:`run_node` of ``node_class``."""
    def main(args=None):
        return run_node(node_class, args, executor_factory)

    main.__doc__ = f"Run {node_class.__name__} until SIGINT/SIGTERM; returns the exit code."
    return main
