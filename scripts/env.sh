# Source me (after scripts/setup.sh): the venv plus the built workspace, localhost-only DDS.
# shellcheck disable=SC1091
_twolink_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$_twolink_root/.venv/bin/activate"
# colcon's generated setup scripts read unset variables; relax nounset while sourcing.
case $- in *u*) _twolink_nounset=1; set +u ;; *) _twolink_nounset= ;; esac
source "$_twolink_root/ros2_ws/install/setup.bash"
[ -n "$_twolink_nounset" ] && set -u
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
unset _twolink_root _twolink_nounset
