#!/usr/bin/env bash
# Set up (idempotent) and fly the built-in default search mission; extra arguments go to
# run_mission (e.g. --out DIR, --compare, --planner lawnmower, --config FILE).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
set +u; source "$ROOT/scripts/env.sh"; set -u
cd "$ROOT"
exec "$ROOT/ros2_ws/install/sar_mission/lib/sar_mission/run_mission" "$@"
