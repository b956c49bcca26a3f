# Sourced by the Foxglove test client's script: the venv with the pinned websockets and
# mcap-ros2-support under $FOXGLOVE_CLIENT_VENV (default .venv next to this file, made
# once, see ../pyenv.sh); sets $python.
. "$here/../pyenv.sh"
make_venv "${FOXGLOVE_CLIENT_VENV:-$here/.venv}" "websockets, mcap_ros2" \
    "websockets==15.0.1" "mcap==1.6.0" "mcap-ros2-support==0.6.0"
