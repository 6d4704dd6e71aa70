# Source this file (bash) to get the venv and the built workspace on the path:
#   source scripts/env.sh
_SAR_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ -f /opt/ros/jazzy/setup.bash ] && [ -z "${SAR_FORCE_VENV:-}" ]; then
  source /opt/ros/jazzy/setup.bash
else
  _SAR_VENV="${SAR_VENV:-$_SAR_ROOT/.venv}"
  source "$_SAR_VENV/bin/activate"
  export AMENT_PREFIX_PATH="$_SAR_VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
fi
if [ -f "$_SAR_ROOT/ros2_ws/install/local_setup.bash" ]; then
  source "$_SAR_ROOT/ros2_ws/install/local_setup.bash"
fi
# Command-line tools (not nodes) on PATH, as `ros2 run <pkg> <tool>` shortcuts.
for _sar_pkg in sar_mission mission_recorder yolo_detector sar_live_view; do
  if [ -d "$_SAR_ROOT/ros2_ws/install/$_sar_pkg/lib/$_sar_pkg" ]; then
    export PATH="$_SAR_ROOT/ros2_ws/install/$_sar_pkg/lib/$_sar_pkg:$PATH"
  fi
done
unset _sar_pkg
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export MPLCONFIGDIR="${MPLCONFIGDIR:-$_SAR_ROOT/.cache/matplotlib}"
unset _SAR_ROOT _SAR_VENV
