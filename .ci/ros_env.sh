# Source me (bash): the project's venv, loopback-only DDS and the colcon install tree.
#   source .ci/ros_env.sh
# Every DDS participant started from this shell keeps to 127.0.0.1 (+ shared memory).
_stable_vf_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck disable=SC1091
source "${STABLE_VF_VENV:-$_stable_vf_root/.venv}/bin/activate"
# Fast DDS 2.14 (Jazzy) reads FASTRTPS_DEFAULT_PROFILES_FILE; Fast DDS 3 reads FASTDDS_...
export FASTDDS_DEFAULT_PROFILES_FILE="$_stable_vf_root/config/fastdds_loopback.xml"
export FASTRTPS_DEFAULT_PROFILES_FILE="$FASTDDS_DEFAULT_PROFILES_FILE"
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
# A domain of this shell's own unless the caller chose one.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$((30 + $$ % 190))}"
unset ROS_LOCALHOST_ONLY
# colcon's setup scripts read unset variables.
set +u
# shellcheck disable=SC1091
source "$_stable_vf_root/install/setup.bash"
unset _stable_vf_root
