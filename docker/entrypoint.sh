#!/usr/bin/env bash
# The images' entry point (docker/Dockerfile): the ROS 2 environment, then the command.
#   docker run IMAGE ros2 run gnfactor_bringup tasks; docker compose exec SERVICE /entrypoint.sh bash
set -e
# ROS's setup scripts read unset variables, so no `set -u`. local_setup.bash for the overlays:
# setup.bash would source /opt/ros/jazzy again and put it in front of xarm_ros2's overlay.
# shellcheck disable=SC1091
source /opt/ros/jazzy/setup.bash
if [ -f /opt/xarm_ws/install/local_setup.bash ]; then  # the robot image: xarm_ros2
  # shellcheck disable=SC1091
  source /opt/xarm_ws/install/local_setup.bash
fi
# shellcheck disable=SC1091
source /ws/ros2_ws/install/local_setup.bash
# As scripts/env.sh sets them for the pip set-up.
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
# 640x480 images whole over shared memory (docs/performance.md, Recorder): 64 MiB segments per
# process, hence compose.yaml's shm_size / ipc: host.
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-/ws/ros2_ws/install/gnfactor_bringup/share/gnfactor_bringup/config/fastdds_large_data.xml}
exec "$@"
