#!/usr/bin/env bash
# Regenerate tests/fixtures/lwr4plus_pinocchio.json with Pinocchio (PyPI wheel "pin").
# Needs only python3 (with venv + pip) and access to PyPI.
set -euo pipefail

source "$(dirname "${BASH_SOURCE[0]}")/venv.sh"
"$python" "$here/make_fixture.py"
