#!/usr/bin/env bash
# Read teleimp recordings as ROS 2 bags with the `rosbags` package (PyPI, pure Python,
# independent of teleimp and of ROS): register the message types from the .msg files of an
# exported teleimp_msgs package (`teleimp record --export-msgs DIR`) and decode every
# message of every file. Exits non-zero unless 100 % decode and re-encode to the same
# bytes. Its virtual environment is made once, under $ROSBAGS_VENV (default
# .venv-rosbags here).
# Usage: rosbags.sh PACKAGE_DIR FILE.mcap [FILE.mcap ...]
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="${ROSBAGS_VENV:-$here/.venv-rosbags}"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import rosbags" 2>/dev/null; then
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "rosbags==0.11.9"
fi
exec "$venv/bin/python" "$here/rosbags_check.py" "$@"
