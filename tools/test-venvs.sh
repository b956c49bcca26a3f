#!/usr/bin/env bash
# Makes (once) every Python virtual environment the tests use: the Foxglove client's, the
# LSL peer's, and the MCAP doctor's and rosbags' checkers. The tests make them themselves
# when missing; .ci/run calls this while cargo compiles, so that on a fresh clone pip does
# not install next to the 1 kHz loop tests (on a 2-core machine it made the robot drop out
# of command mode in one of them, and a test's reader miss a second of traces).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
for v in foxglove/venv.sh lsl-peer/venv.sh mcap-check/venv-doctor.sh mcap-check/venv-rosbags.sh; do
    here="$root/tools/$(dirname "$v")"
    . "$root/tools/$v"
    echo "test venv ready: $python"
done
