# Sourced by doctor.sh (and tools/test-venvs.sh): the venv with the pinned pymcap-cli under
# $MCAP_DOCTOR_VENV (default .venv-doctor next to this file, made once, see ../pyenv.sh);
# sets $python.
. "$here/../pyenv.sh"
make_venv "${MCAP_DOCTOR_VENV:-$here/.venv-doctor}" pymcap_cli "pymcap-cli==0.34.0"
