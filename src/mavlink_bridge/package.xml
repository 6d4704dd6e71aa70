<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mavlink_bridge</name>
  <version>0.1.0</version>
  <description>MAVLink bridge between the UAV SAR stack and PX4 / ArduPilot autopilots (setpoints out, telemetry in, geofence and terrain guard, link-loss handling, signing).</description>
  <maintainer email="maintainers@uav-sar.org">UAV SAR maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sar_interfaces</exec_depend>
  <exec_depend>sar_common</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- pip-only: custom rosdep keys (see the package README) -->
  <exec_depend>python3-pymavlink-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-mavsdk-pip</test_depend>
  <test_depend>python3-mavproxy-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
