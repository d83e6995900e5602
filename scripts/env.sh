# Source this file to use the built workspace: ROS 2 Jazzy from the venv plus install/.
# (bash) source scripts/env.sh
_WAAM_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_WAAM_VENV="${WAAM_VENV:-$_WAAM_ROOT/.venv}"
export VIRTUAL_ENV="$_WAAM_VENV"
export PATH="$_WAAM_VENV/bin:$PATH"
# The venv is the ROS "underlay": its ament index must stay on the path (see
# shared notes on ROS 2 from PyPI), then install/ is the overlay.
export AMENT_PREFIX_PATH="$_WAAM_VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$_WAAM_VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
set +u
# shellcheck disable=SC1091
source "$_WAAM_ROOT/install/setup.bash"
# Keep DDS discovery on this host unless the caller chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
unset _WAAM_ROOT _WAAM_VENV
