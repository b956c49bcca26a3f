#!/usr/bin/env bash
# A Foxglove WebSocket client for tests (see client.py).
# Usage: client.sh --url ws://127.0.0.1:8765 --topics robot/state,... --seconds 30 --out F
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
. "$here/venv.sh"
exec "$python" "$here/client.py" "$@"
