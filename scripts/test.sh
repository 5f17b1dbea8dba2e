#!/usr/bin/env bash
# Set everything up, then run every test: `colcon test` (each package's test/) and the
# cross-package system tests in tests/. Exits non-zero on any failure.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
# shellcheck disable=SC1091
. scripts/env.sh
# A private DDS domain for this run (override with ROS_DOMAIN_ID=N), localhost only.
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( (RANDOM % 90) + 5 ))}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
echo "== tests on ROS_DOMAIN_ID=$ROS_DOMAIN_ID"
status=0
# --timeout: a hung test fails (with its stack) after 10 min instead of holding CI (none takes 3).
( cd ros2_ws && colcon --log-base log test --event-handlers console_direct+ \
    --pytest-args -q -p no:cacheprovider --timeout 600 ) || status=1
results=$(cd ros2_ws && colcon --log-base log test-result --verbose) || status=1
echo "$results"
# A package whose tests silently ran as zero (e.g. unittest instead of pytest) must fail too.
case "$results" in *"Summary: 0 tests"*) echo "== colcon test ran no tests"; status=1 ;; esac
# System tests: real node processes over DDS. No reruns: a test that needs a quiet machine is a
# broken test (each waits for conditions with deadlines sized for a loaded 2-core machine).
python -m pytest -q -p no:cacheprovider --timeout 600 tests "$@" || status=1
if [ "$status" -ne 0 ]; then echo "== SOME TESTS FAILED"; fi
exit "$status"
