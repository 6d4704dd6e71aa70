# rosdep keys for pip-only dependencies (not in rosdistro). Pins match requirements.txt.
# Install: copy to /etc/ros/rosdep/ and list it in /etc/ros/rosdep/sources.list.d (see README).
python3-casadi-pip:
  ubuntu:
    pip:
      packages: [casadi==3.8.2]
  debian:
    pip:
      packages: [casadi==3.8.2]
python3-rasterio-pip:
  ubuntu:
    pip:
      packages: [rasterio==1.4.4]
  debian:
    pip:
      packages: [rasterio==1.4.4]
python3-pymap3d-pip:
  ubuntu:
    pip:
      packages: [pymap3d==3.2.0]
  debian:
    pip:
      packages: [pymap3d==3.2.0]
python3-mcap-pip:
  ubuntu:
    pip:
      packages: [mcap==1.6.0]
  debian:
    pip:
      packages: [mcap==1.6.0]
python3-mcap-ros2-support-pip:
  ubuntu:
    pip:
      packages: [mcap-ros2-support==0.6.0]
  debian:
    pip:
      packages: [mcap-ros2-support==0.6.0]
python3-zstandard-pip:
  ubuntu:
    pip:
      packages: [zstandard==0.26.0]
  debian:
    pip:
      packages: [zstandard==0.26.0]
python3-rosbags-pip:
  ubuntu:
    pip:
      packages: [rosbags==0.11.9]
  debian:
    pip:
      packages: [rosbags==0.11.9]
python3-pymavlink-pip:
  ubuntu:
    pip:
      packages: [pymavlink==2.4.50]
  debian:
    pip:
      packages: [pymavlink==2.4.50]
python3-mavsdk-pip:
  ubuntu:
    pip:
      packages: [mavsdk==4.1.0]
  debian:
    pip:
      packages: [mavsdk==4.1.0]
python3-mavproxy-pip:
  ubuntu:
    pip:
      packages: [mavproxy==1.8.75]
  debian:
    pip:
      packages: [mavproxy==1.8.75]
python3-ultralytics-pip:
  ubuntu:
    pip:
      packages: [ultralytics==8.4.190]
  debian:
    pip:
      packages: [ultralytics==8.4.190]
python3-onnxruntime-pip:
  ubuntu:
    pip:
      packages: [onnxruntime==1.32.0]
  debian:
    pip:
      packages: [onnxruntime==1.32.0]
python3-onnx-pip:
  ubuntu:
    pip:
      packages: [onnx==1.23.2]
  debian:
    pip:
      packages: [onnx==1.23.2]
python3-foxglove-sdk-pip:
  ubuntu:
    pip:
      packages: [foxglove-sdk==0.30.3]
  debian:
    pip:
      packages: [foxglove-sdk==0.30.3]
python3-threadpoolctl-pip:
  ubuntu:
    pip:
      packages: [threadpoolctl==3.8.0]
  debian:
    pip:
      packages: [threadpoolctl==3.8.0]
