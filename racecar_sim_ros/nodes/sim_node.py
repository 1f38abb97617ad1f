"""sim_node: runs an event for the configured car and publishes the simulated signals.

Foundation version: a real rclpy node that starts, logs and spins; the simulation itself
(publishing VehicleState, /clock, standard-typed signals) is added on top of the core.
"""
import sys

from rclpy.node import Node

from racecar_sim_ros import __version__
from racecar_sim_ros.nodes._runner import run_node


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__('sim_node', **kwargs)
        self.get_logger().info(f'sim_node {__version__} started')

    def close(self):
        """Finish outputs (recordings) before the node is destroyed."""


def main(args=None):
    return run_node(SimNode, args)


if __name__ == '__main__':
    sys.exit(main())
