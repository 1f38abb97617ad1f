<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>racecar_sim_ros</name>
  <version>0.1.0</version>
  <description>Track-side longitudinal simulation, sensitivity screening and gear-ratio optimisation for small electric prototype race cars, with ROS 2 nodes (sim_node, filter_node, optimizer_node) and a command line tool.</description>
  <maintainer email="team@racecar-sim.example.org">racecar_sim_ros team</maintainer>
  <license>MIT</license>

  <!-- every import of racecar_sim_ros/ and launch/ (test/test_package_xml.py checks both ways) -->
  <depend>rclpy</depend>
  <depend>rcl_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>std_srvs</depend>
  <depend>rosgraph_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>racecar_sim_interfaces</depend>
  <depend>lifecycle_msgs</depend>

  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-salib-pip</exec_depend>
  <exec_depend>python3-nptdms-pip</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-cantools</exec_depend>
  <exec_depend>python3-asammdf-pip</exec_depend>
  <exec_depend>python3-nidaqmx-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
