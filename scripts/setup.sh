#!/usr/bin/env bash
# One-command setup from a fresh clone: venv with pinned ROS 2 Jazzy wheels and every
# dependency, then a colcon build of ros2_ws. Idempotent: steps whose inputs did not change
# are skipped, so a second run takes seconds.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${SAR_VENV:-$ROOT/.venv}"
PYTHON="${PYTHON:-python3}"
WS="$ROOT/ros2_ws"
log() { printf '[setup] %s\n' "$*" >&2; }

if [ -f /opt/ros/jazzy/setup.bash ] && [ -z "${SAR_FORCE_VENV:-}" ]; then
  # A real ROS 2 Jazzy install: use it, and the system's rosdep for dependencies.
  log "found /opt/ros/jazzy: building against the system ROS install"
  set +u; source /opt/ros/jazzy/setup.bash; set -u
  (cd "$WS" && colcon build --symlink-install --base-paths src --event-handlers console_cohesion- 2>&1 | tail -n 3)
  exit 0
fi

"$PYTHON" -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 is required (the ROS 2 Jazzy wheels are cp311)"' \
  || { log "error: need Python 3.11 as \$PYTHON (found $("$PYTHON" --version 2>&1))"; exit 1; }

if [ ! -x "$VENV/bin/python" ]; then
  log "creating venv $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"

req_hash="$(cat "$ROOT/requirements.txt" "$ROOT/requirements-nodeps.txt" | sha256sum | cut -c1-16)"
stamp="$VENV/.requirements-$req_hash"
if [ ! -f "$stamp" ]; then
  log "installing pinned dependencies (first run: a few minutes)"
  "$PY" -m pip install --quiet --disable-pip-version-check -r "$ROOT/requirements.txt" 2>&1 \
    | grep -v "is ignored: it is neither a file nor a directory" || true
  "$PY" -m pip install --quiet --disable-pip-version-check --no-deps -r "$ROOT/requirements-nodeps.txt" 2>&1 \
    | grep -v "is ignored: it is neither a file nor a directory" || true
  # ultralytics pulls in opencv-python (the GUI build), which installs the same cv2 package
  # over the headless one: put the headless build back.
  "$PY" -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps \
    "$(grep -E '^opencv-python-headless==' "$ROOT/requirements.txt")" 2>&1 \
    | grep -v "is ignored: it is neither a file nor a directory" || true
  "$PY" -c "import rclpy, casadi, rasterio, mcap, rosbags, pymavlink, mavsdk, cv2, ultralytics, onnxruntime, foxglove" \
    || { log "error: dependency install incomplete"; exit 1; }
  # The ROS wheels' exported CMake files name the wheel builder's Python include paths;
  # point them at this Python so CMake accepts them when building our interfaces.
  py_inc="$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
  np_inc="$("$PY" -c 'import numpy; print(numpy.get_include())')"
  grep -rl --include='*__rosidl_generator_pyExport.cmake' '/opt/python/cp311-cp311' "$VENV/share" 2>/dev/null \
    | while read -r f; do
        sed -i -e "s#/opt/python/cp311-cp311/include/python3.11#$py_inc#g" \
               -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$np_inc#g" "$f"
      done || true
  rm -f "$VENV"/.requirements-*
  touch "$stamp"
fi

# Build the workspace only when a source file changed since the last successful build.
# Python modules are symlinked into the install (--symlink-install), so only package
# structure (setup.py, package.xml, msg files, config and launch files) needs a rebuild.
src_hash="$(cd "$ROOT" && find src ros2_ws/vendor -type f -not -path '*/__pycache__/*' \( -not -name '*.py' -o -name setup.py \) -print0 | sort -z \
  | xargs -0 sha256sum | sha256sum | cut -c1-16)"
build_stamp="$WS/install/.sar-build-$src_hash"
if [ ! -f "$build_stamp" ]; then
  log "building ros2_ws with colcon"
  # --symlink-install leaves links to files that were since removed or renamed: drop them,
  # or setuptools refuses to copy the data files they stand for.
  [ -d "$WS/build" ] && find "$WS/build" -xtype l -delete
  export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export PATH="$VENV/bin:$PATH"
  # vendor/ holds interface packages the pip wheels lack (tf2_msgs); a real install has them.
  if ! (cd "$WS" && colcon build --symlink-install --base-paths src vendor --event-handlers console_cohesion- \
        --cmake-args -DPython3_EXECUTABLE="$PY" -DBUILD_TESTING=OFF > "$WS/build.log" 2>&1); then
    tail -n 40 "$WS/build.log" >&2
    log "error: colcon build failed (full log: $WS/build.log)"
    exit 1
  fi
  rm -f "$WS"/install/.sar-build-*
  touch "$build_stamp"
fi
# The live view tests' Foxglove WebSocket client: third-party npm packages pinned by
# tests/live_view/js/package-lock.json, installed (npm ci) into .cache/live_view_js, where the
# tests look for it (they install it themselves when it is missing); skipped without node/npm.
if command -v npm > /dev/null && command -v node > /dev/null; then
  "$PY" "$ROOT/tests/live_view/js_client.py" > /dev/null || { log "error: installing the Foxglove test client failed"; exit 1; }
fi
log "ready: source scripts/env.sh to use the workspace"
