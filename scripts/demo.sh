#!/usr/bin/env bash
# Set everything up, then run the main job headless: the shipped GNFactor checkpoint acting in
# simulation (sim + voxelizer + act + trajectory), printing each keyframe and the outcome; the
# GIF and results land in out/demo/<time>/.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
# shellcheck disable=SC1091
. scripts/env.sh
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( (RANDOM % 90) + 5 ))}
exec "$(pwd)/ros2_ws/install/gnfactor_bringup/lib/gnfactor_bringup/demo" "$@"
