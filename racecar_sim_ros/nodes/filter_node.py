"""filter_node: consumes measured battery-voltage streams and publishes the voltage estimate.

Foundation version: a real rclpy node serving ``run_filter`` (racecar_sim_interfaces/srv/
RunFilter) that answers success=False with the reason until the filtering core is wired in.
"""
import sys

from rclpy.node import Node

from racecar_sim_interfaces.srv import RunFilter
from racecar_sim_ros import __version__
from racecar_sim_ros.nodes._runner import run_node


class FilterNode(Node):
    def __init__(self, **kwargs):
        super().__init__('filter_node', **kwargs)
        self._srv = self.create_service(RunFilter, 'run_filter', self._on_run_filter)
        self.get_logger().info(f'filter_node {__version__} started')

    def _on_run_filter(self, request, response):
        response.success = False
        response.message = (f'run_filter(output={request.output!r}): the filtering process is '
                            'not available in this version of filter_node')
        return response

    def close(self):
        """Flush state before the node is destroyed."""


def main(args=None):
    return run_node(FilterNode, args)


if __name__ == '__main__':
    sys.exit(main())
