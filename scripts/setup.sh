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
cd ros2_ws
colcon --log-base log build --event-handlers console_cohesion- status- summary+ >/dev/null 2>build.err || {
  cat build.err; echo "colcon build failed" >&2; exit 1; }
rm -f build.err
