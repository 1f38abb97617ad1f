"""Launch sim_node, filter_node and optimizer_node (for ROS installs that have `ros2 launch`).

    ros2 launch racecar_sim_ros racecar_sim.launch.py [params_file:=/path/params.yaml] [namespace:=/car1]

Every node, topic and service of the suite lives in ``namespace`` (default /racecar, as with the
`suite` executable and the main job): two launches with two namespaces are two cars on one graph.
Without ros2 launch (ROS 2 from PyPI) use the equivalent `suite` executable:
    install/racecar_sim_ros/lib/racecar_sim_ros/suite [--namespace /car1] [--ros-args --params-file FILE]
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from racecar_sim_ros.logs.topics import NAMESPACE  # the suite's default namespace
from racecar_sim_ros.nodes.suite import NODES  # the same three nodes as the `suite` executable


def generate_launch_description():
    params_file = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    has_params = PythonExpression(["'", params_file, "' != ''"])
    actions = [DeclareLaunchArgument('params_file', default_value='',
                                     description='ROS parameter YAML passed to every node'),
               DeclareLaunchArgument('namespace', default_value=NAMESPACE,
                                     description='namespace of every node, topic and service (one per car)')]
    for name in NODES:
        actions.append(Node(package='racecar_sim_ros', executable=name, name=name, namespace=namespace,
                            output='screen', parameters=[params_file], condition=IfCondition(has_params)))
        actions.append(Node(package='racecar_sim_ros', executable=name, name=name, namespace=namespace,
                            output='screen', condition=UnlessCondition(has_params)))
    return LaunchDescription(actions)
