#!/usr/bin/env bash
# Streams an EMG CSV file as a Lab Streaming Layer outlet with pylsl (see outlet.py).
# Usage: outlet.sh --file EMG.csv [--name N] [--type EMG] [--rate 2000] [--channels 8] ...
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
. "$here/venv.sh"
exec "$python" "$here/outlet.py" "$@"
