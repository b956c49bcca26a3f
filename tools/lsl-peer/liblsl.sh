#!/usr/bin/env bash
# Prints the path of the liblsl inside pylsl's wheel (making the venv on first use), for
# `emg-acquisition --source lsl --liblsl PATH`.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
. "$here/venv.sh"
echo "$liblsl"
