"""What the ROS benchmarks share: a node of their own on a private local graph."""
from __future__ import annotations

import time


def private_graph_node(name: str, discovery_s: float = 1.0):
    """Init rclpy (no signal handlers), create node ``name`` with a SingleThreadedExecutor and spin
    ``discovery_s`` seconds; returns (node, executor, names of the other nodes already there: the
    domain is private when it is empty)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    t = time.monotonic()
    while time.monotonic() - t < discovery_s:
        executor.spin_once(timeout_sec=0.1)
    return node, executor, sorted(set(node.get_node_names()) - {name})
