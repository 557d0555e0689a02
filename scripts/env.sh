# shellcheck shell=bash
# Source me: activates the etoc venv and the ros_ws overlay (scripts/setup.sh makes both).
# Sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the caller chose a range.
_etoc_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -x "$_etoc_root/.venv/bin/python" ] || [ ! -f "$_etoc_root/ros_ws/install/local_setup.bash" ]; then
  echo "etoc: not set up yet: run $_etoc_root/scripts/setup.sh" >&2
  return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
source "$_etoc_root/.venv/bin/activate"
export AMENT_PREFIX_PATH="$_etoc_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
# colcon's scripts reference unset variables; keep the caller's `set -u` intact.
case $- in *u*) _etoc_nounset=1; set +u ;; *) _etoc_nounset=0 ;; esac
# shellcheck disable=SC1091
source "$_etoc_root/ros_ws/install/local_setup.bash"
[ "$_etoc_nounset" = 1 ] && set -u
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# scripts/bin first: its fast-discovery-server runs the venv's binary with its libraries.
# Ahead of the venv's bin/ also when sourced again (activate puts that first): moved, not repeated.
_etoc_path=":$PATH:"
_etoc_path="${_etoc_path//:$_etoc_root\/scripts\/bin:/:}"
_etoc_path="${_etoc_path#:}"
export PATH="$_etoc_root/scripts/bin:${_etoc_path%:}"
export ETOC_ROOT="$_etoc_root"
unset _etoc_root _etoc_nounset _etoc_path
