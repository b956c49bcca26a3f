# Sourced by the LSL test peer's scripts: makes the virtual environment with the pinned
# pylsl once, under $LSL_PEER_VENV (default .venv next to this file), and sets $python to
# its interpreter and $liblsl to the liblsl inside pylsl's wheel (pylsl ships liblsl 1.18
# for manylinux x86_64; nothing is built). Needs python3 (venv + pip) and PyPI.
venv="${LSL_PEER_VENV:-$here/.venv}"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
python="$venv/bin/python"
if ! "$python" -c "import pylsl" 2>/dev/null; then
    "$python" -m pip install --quiet --disable-pip-version-check "pylsl==1.18.6" "numpy<3"
fi
liblsl="$("$python" -c 'import os, pylsl; print(os.path.join(os.path.dirname(pylsl.__file__), "lib", "liblsl.so"))')"
