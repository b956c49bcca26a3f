# Sourced by the scripts that run a Python tool (the tests' peers and checkers):
#   make_venv VENV "MODULE[, MODULE...]" PACKAGE==VERSION...
# makes the virtual environment VENV with the pinned PACKAGEs unless it can already import
# the MODULEs, and sets $python to its interpreter. Under a lock (VENV-lock), so that tests
# running in parallel never build one venv twice at once; a venv left without pip by an
# interrupted run is made again. Needs python3 (venv + pip) and PyPI.
make_venv() {
    local venv="$1" modules="$2"
    shift 2
    mkdir -p "$(dirname "$venv")"
    (
        flock 9
        if ! "$venv/bin/python" -c "import $modules" 2>/dev/null; then
            if ! "$venv/bin/python" -m pip --version >/dev/null 2>&1; then
                python3 -m venv --clear "$venv"
            fi
            "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$@"
        fi
    ) 9>"$venv-lock"
    python="$venv/bin/python"
}
