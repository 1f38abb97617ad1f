<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>racecar_sim_interfaces</name>
  <version>0.1.0</version>
  <description>Messages and services of racecar_sim_ros: full vehicle state, batched logger voltage samples, voltage estimate, sensitivity report, optimiser progress, gear-ratio and filter services and actions.</description>
  <maintainer email="team@racecar-sim.example.org">racecar_sim_ros team</maintainer>
  <license>MIT</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>action_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
