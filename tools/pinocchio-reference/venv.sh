# Sourced by make_fixture.sh and make_self_motion.sh: the pinned Pinocchio venv in .venv/
# here, made if missing; sets $python to its interpreter. Needs python3 (venv + pip) and PyPI.
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venv"

if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
# pin 3.9.0's wheels were built against urdfdom 4 and tinyxml2 10; newer cmeel builds
# of those (urdfdom 6, tinyxml2 11) satisfy its loose requirements but fail to load.
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    "pin==3.9.0" "cmeel-urdfdom==4.0.1" "cmeel-tinyxml2==10.0.0" "numpy>=1.24"
python="$venv/bin/python"
