#!/usr/bin/env bash
# One-time (idempotent) set-up: .venv with the pinned requirements, then a colcon build of ros2_ws.
# Usage: scripts/setup.sh          (PYTHON=python3.12 scripts/setup.sh to choose the interpreter)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
# shellcheck disable=SC1091
. .venv/bin/activate
stamp=.venv/.requirements.sha256
want=$(sha256sum requirements.txt | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  python -m pip install --quiet --upgrade pip
  python -m pip install --quiet -r requirements.txt
  echo "$want" > "$stamp"
fi
# Interface packages that have no pip wheels (control_msgs, tf2_msgs: interfaces_pip/README.md),
# built before the workspace, and again only when their sources, the requirements or the
# interpreter change. Never with apt ROS (/opt/ros sourced): its real packages come from apt.
if [[ ":${AMENT_PREFIX_PATH:-}:" != *:/opt/ros/* ]]; then
  ifstamp=interfaces_pip/install/.sources.sha256
  ifpkgs=$(find interfaces_pip -mindepth 2 -maxdepth 2 -name package.xml -printf '%h\n')
  # shellcheck disable=SC2086
  ifwant=$( { find $ifpkgs interfaces_pip/cmake -type f | LC_ALL=C sort | xargs sha256sum
              sha256sum requirements.txt; python -VV; echo "$VIRTUAL_ENV"; } \
            | sha256sum | cut -d' ' -f1)
  if [ "$(cat "$ifstamp" 2>/dev/null)" != "$ifwant" ]; then
    command -v cmake >/dev/null || python -m pip install --quiet cmake==3.31.10
    command -v c++ >/dev/null || { echo "interfaces_pip needs a C++ compiler (g++)" >&2; exit 1; }
    rm -rf interfaces_pip/build interfaces_pip/install interfaces_pip/log
    AMENT_PREFIX_PATH=$VIRTUAL_ENV colcon --log-base interfaces_pip/log build \
        --base-paths interfaces_pip --build-base interfaces_pip/build \
        --install-base interfaces_pip/install --cmake-args -DBUILD_TESTING=OFF \
        --event-handlers console_cohesion- status- summary+ >/dev/null 2>interfaces_pip/build.err \
      || { cat interfaces_pip/build.err; echo "colcon build of interfaces_pip failed" >&2; exit 1; }
    rm -f interfaces_pip/build.err
    echo "$ifwant" > "$ifstamp"
  fi
fi
cd ros2_ws
colcon --log-base log build --event-handlers console_cohesion- status- summary+ >/dev/null 2>build.err || {
  cat build.err; echo "colcon build failed" >&2; exit 1; }
rm -f build.err
