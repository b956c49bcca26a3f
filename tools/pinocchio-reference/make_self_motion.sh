#!/usr/bin/env bash
# Write tests/fixtures/paper1_self_motion.json: a Pinocchio reference for experiment 1 (self-motion,
# minimum effort C_g and stiffness error along the self-motion) from the report.json of one run
# of `teleimp experiment paper-1 --out DIR`.
# Usage: make_self_motion.sh DIR/report.json
# Needs only python3 (with venv + pip) and access to PyPI; shares the venv of make_fixture.sh.
set -euo pipefail

if [ "$#" -ne 1 ]; then
    echo "usage: $0 DIR/report.json" >&2
    exit 2
fi
input="$(cd "$(dirname "$1")" && pwd)/$(basename "$1")"

source "$(dirname "${BASH_SOURCE[0]}")/venv.sh"
"$python" "$here/make_self_motion.py" "$input"
