# Sourced by the LSL test peer's scripts: the venv with the pinned pylsl under
# $LSL_PEER_VENV (default .venv next to this file, made once, see ../pyenv.sh); sets
# $python and $liblsl, the liblsl inside pylsl's wheel (pylsl ships liblsl 1.18 for
# manylinux x86_64; nothing is built).
. "$here/../pyenv.sh"
make_venv "${LSL_PEER_VENV:-$here/.venv}" pylsl "pylsl==1.18.6" "numpy<3"
liblsl="$("$python" -c 'import os, pylsl; print(os.path.join(os.path.dirname(pylsl.__file__), "lib", "liblsl.so"))')"
