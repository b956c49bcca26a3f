# Sourced by the Foxglove test client's script: makes the virtual environment with the
# pinned websockets and mcap-ros2-support packages once, under $FOXGLOVE_CLIENT_VENV
# (default .venv next to this file), and sets $python. Needs python3 (venv + pip), PyPI.
venv="${FOXGLOVE_CLIENT_VENV:-$here/.venv}"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
python="$venv/bin/python"
if ! "$python" -c "import websockets, mcap_ros2" 2>/dev/null; then
    "$python" -m pip install --quiet --disable-pip-version-check \
        "websockets==15.0.1" "mcap==1.6.0" "mcap-ros2-support==0.6.0"
fi
