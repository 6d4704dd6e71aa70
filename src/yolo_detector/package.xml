<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>yolo_detector</name>
  <version>0.1.0</version>
  <description>Tiled YOLO person detection on UAV images with DEM georeferencing; dataset renderer, training, recall-per-GSD evaluation and offline photo detection.</description>
  <maintainer email="maintainers@uav-sar.org">UAV SAR maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sar_interfaces</exec_depend>
  <exec_depend>sar_common</exec_depend>
  <exec_depend>coverage_tracker</exec_depend>
  <exec_depend>sim_uav</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-shapely</exec_depend>
  <!-- pip-only (custom rosdep keys, see docs): ultralytics 8.4.190 + torch 2.14.1, onnxruntime, onnx -->
  <exec_depend>python3-ultralytics-pip</exec_depend>
  <exec_depend>python3-onnxruntime-pip</exec_depend>
  <exec_depend>python3-onnx-pip</exec_depend>  <!-- quantize_detector -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
