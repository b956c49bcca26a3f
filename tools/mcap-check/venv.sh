# Sourced by check.sh and make_golden.sh: the venv with the pinned mcap and
# mcap-ros2-support packages under $MCAP_CHECK_VENV (default .venv next to this file, made
# once, see ../pyenv.sh); sets $python.
. "$here/../pyenv.sh"
make_venv "${MCAP_CHECK_VENV:-$here/.venv}" "mcap, mcap_ros2" "mcap==1.6.0" "mcap-ros2-support==0.6.0"
