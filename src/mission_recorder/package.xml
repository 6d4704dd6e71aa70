<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mission_recorder</name>
  <version>0.1.0</version>
  <description>Records every topic of a run to a ROS 2 MCAP file (raw CDR, ros2msg schemas, zstd chunks, periodic flush) and recovers files left by a crashed recording.</description>
  <maintainer email="maintainers@uav-sar.org">UAV SAR maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sar_common</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
