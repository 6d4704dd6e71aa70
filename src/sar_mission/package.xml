<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sar_mission</name>
  <version>0.1.0</version>
  <description>Scripted mission harness: starts every node in its own process from a parameters YAML, runs a scenario to its end condition, records it and writes the report.</description>
  <maintainer email="maintainers@uav-sar.org">UAV SAR maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sar_interfaces</exec_depend>
  <exec_depend>sar_common</exec_depend>
  <exec_depend>terrain_server</exec_depend>
  <exec_depend>coverage_tracker</exec_depend>
  <exec_depend>hedac_planner</exec_depend>
  <exec_depend>sim_uav</exec_depend>
  <exec_depend>mpc_controller</exec_depend>
  <exec_depend>mission_recorder</exec_depend>
  <exec_depend>yolo_detector</exec_depend>
  <exec_depend>mavlink_bridge</exec_depend>
  <exec_depend>sar_live_view</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-shapely</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
