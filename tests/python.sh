#!/usr/bin/env bash
# The Python package's tests (called by tests/all.sh): build the wheel with maturin, install
# it into a fresh virtual environment with the test dependencies from PyPI, run pytest on
# python/tests. Needs the Rust toolchain, Python >= 3.11 with pip, and the velmap binary
# (target/release/velmap, which `cargo test --release` builds) for the tests' mock.
#
# ArviZ 1.x needs Python >= 3.12: the newest such Python on the machine is used (pyenv's
# included), else python3 (3.11) with ArviZ 1.x's parts arviz-base, arviz-stats, arviz-plots.
# The Rust build goes to target/python (kept between runs, so only velmap recompiles);
# everything else lives in a temporary directory removed at exit. Each step is time-bounded.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
export CARGO_TARGET_DIR="$root/target/python"
export VELMAP_BIN="${VELMAP_BIN:-$root/target/release/velmap}"
[ -x "$VELMAP_BIN" ] || cargo build --release --bin velmap

is_py() { "$1" -c "import sys; sys.exit(0 if sys.version_info >= ($2,) else 1)" >/dev/null 2>&1; }
pick_python() {
    for c in python3.12 python3.13 python3.14; do
        if is_py "$c" "3, 12"; then command -v "$c"; return; fi
    done
    if command -v pyenv >/dev/null 2>&1; then
        for d in "$(pyenv root)"/versions/3.1[2-4]*; do
            if [ -x "$d/bin/python3" ] && is_py "$d/bin/python3" "3, 12"; then echo "$d/bin/python3"; return; fi
        done
    fi
    command -v python3
}
py=$(pick_python)
is_py "$py" "3, 11" || { echo "tests/python.sh: needs Python >= 3.11, found $("$py" --version 2>&1)" >&2; exit 2; }
echo "tests/python.sh: $("$py" --version) at $py"

work=$(mktemp -d "${TMPDIR:-/tmp}/velmap-python.XXXXXX")
trap 'rm -rf "$work"' EXIT

# A venv; Debian's python3 needs the python3-venv package for it.
mkvenv() {
    if ! "$py" -m venv "$1" >/dev/null 2>&1; then
        echo "tests/python.sh: '$py -m venv' failed; installing python3-venv" >&2
        rm -rf "$1"
        export DEBIAN_FRONTEND=noninteractive
        timeout 600 apt-get update -qq && timeout 600 apt-get install -y -qq python3-venv >/dev/null
        "$py" -m venv "$1"
    fi
}

t0=$(date +%s)
mkvenv "$work/build"
timeout 600 "$work/build/bin/pip" install -q --disable-pip-version-check "maturin>=1.7,<2"
timeout 3000 "$work/build/bin/maturin" build --release --quiet -i "$py" -o "$work/wheels"
t1=$(date +%s)

mkvenv "$work/venv"
wheel=$(ls "$work"/wheels/velmap-*.whl)
timeout 900 "$work/venv/bin/pip" install -q --disable-pip-version-check "$wheel[test]"
t2=$(date +%s)
echo "tests/python.sh: wheel built in $((t1 - t0)) s, installed with its test dependencies in $((t2 - t1)) s"

# Run from the temporary directory so that `import velmap` is the installed wheel, not python/.
cd "$work"
timeout 1800 "$work/venv/bin/python" -m pytest -q -p no:cacheprovider "$root/python/tests"
echo "tests/python.sh: pytest took $(( $(date +%s) - t2 )) s"
