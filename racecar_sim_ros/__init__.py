"""racecar_sim_ros: longitudinal race-car simulation with ROS 2 nodes and a command line tool.

The numerical core (``racecar_sim_ros.core``) imports no ROS; the node modules in
``racecar_sim_ros.nodes`` translate messages, parameters and services to core calls.
"""

__version__ = "0.1.0"
