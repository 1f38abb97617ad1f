"""ROS 2 node modules of racecar_sim_ros (thin wrappers around the core)."""
