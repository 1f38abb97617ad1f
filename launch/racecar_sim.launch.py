"""Launch sim_node, filter_node and optimizer_node (for ROS installs that have `ros2 launch`).

    ros2 launch racecar_sim_ros racecar_sim.launch.py [params_file:=/path/params.yaml] [namespace:=/car1]

Every node, topic and service of the suite lives in ``namespace`` (default /racecar, as with the
`suite` executable and the main job): two launches with two namespaces are two cars on one graph.
A ``params_file`` that is missing or not YAML stops the launch with one line naming it
(racecar_sim_ros.nodes.suite.launch_nodes, which says what is started).
Without ros2 launch (ROS 2 from PyPI) use the equivalent `suite` executable:
    install/racecar_sim_ros/lib/racecar_sim_ros/suite [--namespace /car1] [--ros-args --params-file FILE]
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from racecar_sim_ros.logs.topics import NAMESPACE  # the suite's default namespace
from racecar_sim_ros.nodes.suite import launch_nodes  # the same three nodes as the `suite` executable


def _nodes(context):
    """The nodes, once the arguments are known (a bad params file raises: launch says it in one line)."""
    return [Node(**spec) for spec in launch_nodes(LaunchConfiguration('params_file').perform(context),
                                                  LaunchConfiguration('namespace').perform(context))]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value='', description='ROS parameter YAML passed to every node'),
        DeclareLaunchArgument('namespace', default_value=NAMESPACE,
                              description='namespace of every node, topic and service (one per car)'),
        OpaqueFunction(function=_nodes),
    ])
