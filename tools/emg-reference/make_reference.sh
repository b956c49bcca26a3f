#!/usr/bin/env bash
# Regenerate tests/fixtures/emg_filters_scipy.json with scipy.signal.
# Needs only python3 (with venv + pip) and access to PyPI.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venv"

if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    "scipy==1.17.1" "numpy==2.4.6"

"$venv/bin/python" "$here/make_reference.py"
