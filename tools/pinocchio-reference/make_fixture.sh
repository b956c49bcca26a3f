#!/usr/bin/env bash
# Regenerate tests/fixtures/lwr4plus_pinocchio.json with Pinocchio (PyPI wheel "pin").
# Needs only python3 (with venv + pip) and access to PyPI.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venv"

if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
# pin 3.9.0's wheels were built against urdfdom 4 and tinyxml2 10; newer cmeel builds
# of those (urdfdom 6, tinyxml2 11) satisfy its loose requirements but fail to load.
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    "pin==3.9.0" "cmeel-urdfdom==4.0.1" "cmeel-tinyxml2==10.0.0" "numpy>=1.24"

"$venv/bin/python" "$here/make_fixture.py"
