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
. "$here/venv-rosbags.sh"
exec "$python" "$here/rosbags_check.py" "$@"
