# Source me: activates .venv and the built workspace (bash).
_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# colcon's and venv's scripts read unset variables: relax `set -u` while sourcing them.
case $- in *u*) _nounset=1; set +u ;; *) _nounset= ;; esac
# shellcheck disable=SC1091
. "$_root/.venv/bin/activate"
# shellcheck disable=SC1091
. "$_root/ros2_ws/install/local_setup.bash"
[ -n "$_nounset" ] && set -u
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
unset _root _nounset
