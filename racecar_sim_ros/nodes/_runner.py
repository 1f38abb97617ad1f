"""Shared main() plumbing for the node executables.

Every node executable (``ros2 run racecar_sim_ros <exe>`` or ``install/racecar_sim_ros/lib/
racecar_sim_ros/<exe>``) starts through :func:`run_node`: init rclpy, build the node, spin, and on
SIGINT (KeyboardInterrupt) or SIGTERM (rclpy raises ExternalShutdownException) stop cleanly:
call the node's ``close()`` hook (finish recordings etc.), destroy the node, ``try_shutdown``.
"""
import sys

import rclpy
from rclpy.executors import ExternalShutdownException


def run_node(node_factory, args=None):
    """Run the node returned by ``node_factory()`` until shutdown. Returns a process exit code."""
    if args is None:
        args = sys.argv
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = node_factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        if node is not None:
            node.get_logger().info('shutting down')
    except Exception as exc:  # report, then exit non-zero (never a bare traceback-less exit)
        if node is not None:
            node.get_logger().fatal(f'{type(exc).__name__}: {exc}')
        else:
            print(f'error: {type(exc).__name__}: {exc}', file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if callable(close):
                try:
                    close()
                except Exception as exc:  # keep shutting down
                    print(f'error while closing node: {exc}', file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
    return code
