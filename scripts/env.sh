# Source me: activates .venv and the built workspace (bash).
_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# colcon's and venv's scripts read unset variables: relax `set -u` while sourcing them.
case $- in *u*) _nounset=1; set +u ;; *) _nounset= ;; esac
# shellcheck disable=SC1091
. "$_root/.venv/bin/activate"
# Interface types without pip wheels (control_msgs, tf2_msgs), where setup.sh built them.
if [ -f "$_root/interfaces_pip/install/local_setup.bash" ]; then
  # shellcheck disable=SC1091
  . "$_root/interfaces_pip/install/local_setup.bash"
fi
# shellcheck disable=SC1091
. "$_root/ros2_ws/install/local_setup.bash"
[ -n "$_nounset" ] && set -u
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
# 640x480 images whole over shared memory: with Fast DDS defaults they are UDP fragments that
# reliable publishers lose under load (docs/performance.md, Recorder).
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$_root/ros2_ws/install/gnfactor_bringup/share/gnfactor_bringup/config/fastdds_large_data.xml}
unset _root _nounset
