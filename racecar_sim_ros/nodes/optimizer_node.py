"""optimizer_node: answers gear-ratio queries (racecar_sim_interfaces/srv/OptimizeGearRatio).

Foundation version: a real rclpy node serving ``optimize_gear_ratio`` that answers
success=False with the reason until the optimisation core is wired in.
"""
import sys

from rclpy.node import Node

from racecar_sim_interfaces.srv import OptimizeGearRatio
from racecar_sim_ros import __version__
from racecar_sim_ros.nodes._runner import run_node


class OptimizerNode(Node):
    def __init__(self, **kwargs):
        super().__init__('optimizer_node', **kwargs)
        self._srv = self.create_service(OptimizeGearRatio, 'optimize_gear_ratio',
                                        self._on_optimize)
        self.get_logger().info(f'optimizer_node {__version__} started')

    def _on_optimize(self, request, response):
        response.success = False
        response.message = (f'optimize_gear_ratio(task={request.task!r}): the optimiser is not '
                            'available in this version of optimizer_node')
        return response

    def close(self):
        """Stop running searches before the node is destroyed."""


def main(args=None):
    return run_node(OptimizerNode, args)


if __name__ == '__main__':
    sys.exit(main())
