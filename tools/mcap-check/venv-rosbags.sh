# Sourced by rosbags.sh (and tools/test-venvs.sh): the venv with the pinned rosbags under
# $ROSBAGS_VENV (default .venv-rosbags next to this file, made once, see ../pyenv.sh); sets
# $python.
. "$here/../pyenv.sh"
make_venv "${ROSBAGS_VENV:-$here/.venv-rosbags}" rosbags "rosbags==0.11.9"
