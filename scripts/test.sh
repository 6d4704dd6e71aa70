#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
set +u; source "$ROOT/scripts/env.sh"; set -u
cd "$ROOT"
# Test files in parallel (3 workers on 2 cores), each worker in its own network namespace (tests/conftest.py): the
# suite waits on DDS discovery and wall-clock links for much of its time. SAR_TEST_WORKERS=0: serial.
# --no-loadscope-reorder: the files go out in tests/conftest.py's order (the long ones first), not
# xdist's most-tests-first, which left the long two-host files to the end of the run.
exec python -m pytest -n "${SAR_TEST_WORKERS:-3}" --dist loadfile --no-loadscope-reorder "$@"
