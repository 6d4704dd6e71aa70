# The UAV SAR stack on the official ROS 2 Jazzy image: rosdep installs the dependencies
# (apt keys from rosdistro, pip-only keys from docker/rosdep.yaml), colcon builds ros2_ws.
#   docker build -f docker/Dockerfile -t uav-sar .
#   docker run --rm -v "$PWD/runs:/data" uav-sar                       # default mission
#   docker run --rm -it uav-sar ros2 run terrain_server terrain_server   # any single node
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PIP_BREAK_SYSTEM_PACKAGES=1 \
    MPLCONFIGDIR=/tmp/matplotlib

RUN apt-get update \
 && apt-get install -y --no-install-recommends python3-pip python3-colcon-common-extensions \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/uav_sar
COPY docker/rosdep.yaml /etc/ros/rosdep/uav_sar.yaml
RUN echo "yaml file:///etc/ros/rosdep/uav_sar.yaml" > /etc/ros/rosdep/sources.list.d/50-uav-sar.list \
 && rosdep update --rosdistro jazzy

COPY src ./src
COPY ros2_ws ./ros2_ws
RUN apt-get update \
 && rosdep install --rosdistro jazzy --from-paths ros2_ws/src --ignore-src -y \
 && rm -rf /var/lib/apt/lists/*

RUN source /opt/ros/jazzy/setup.bash \
 && cd ros2_ws \
 && colcon build --base-paths src --event-handlers console_cohesion-

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "run", "sar_mission", "run_mission", "--out", "/data/default"]
