#!/usr/bin/env bash
# Check MCAP files against the MCAP container specification with pymcap-cli's `doctor`
# (PyPI, independent of teleimp): print every finding and a summary per file, and exit
# non-zero if any file has an error or a warning (info findings are printed only). Its
# virtual environment is made once, under $MCAP_DOCTOR_VENV (default .venv-doctor here).
# Usage: doctor.sh FILE.mcap [FILE.mcap ...]
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
. "$here/venv-doctor.sh"
exec "$python" "$here/doctor.py" "$(dirname "$python")/pymcap-cli" "$@"
