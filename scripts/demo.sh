#!/usr/bin/env bash
# Set everything up, then run the main job headless: for now the simulated xArm executing a
# keyframe tour through the motion node (prints each keyframe; GIF and summary in out/demo/).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
# shellcheck disable=SC1091
. scripts/env.sh
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( (RANDOM % 90) + 5 ))}
exec "$(pwd)/ros2_ws/install/gnfactor_bringup/lib/gnfactor_bringup/demo" "$@"
