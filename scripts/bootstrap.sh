#!/usr/bin/env bash
# Create .venv with Python 3.10 (lava-nc needs < 3.11) and install the project with every
# extra. Idempotent: does nothing when .venv is already complete.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=.venv
STAMP=$VENV/.neuroblimp-installed

find_python() {
    local c
    for c in python3.10 "$HOME"/.pyenv/versions/3.10*/bin/python3.10; do
        if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; assert sys.version_info[:2] == (3, 10)' 2>/dev/null; then
            command -v "$c"
            return 0
        fi
    done
    return 1
}

if [ ! -x "$VENV/bin/python" ]; then
    if ! PY=$(find_python); then
        echo "error: Python 3.10 not found (looked for python3.10 on PATH and ~/.pyenv/versions/3.10*)." >&2
        echo "       lava-nc needs Python 3.10: install it, e.g. 'pyenv install 3.10', and run make again." >&2
        exit 1
    fi
    echo "creating $VENV with $PY"
    "$PY" -m venv "$VENV"
fi

if ! command -v cargo >/dev/null 2>&1; then
    echo "error: cargo not found: the CPU kernel is Rust; install it from https://rustup.rs" >&2
    exit 1
fi

if [ ! -f "$STAMP" ] || [ pyproject.toml -nt "$STAMP" ]; then
    "$VENV/bin/python" -m pip install --quiet --upgrade pip
    # One command installs every package and builds the Rust extension (maturin backend).
    "$VENV/bin/python" -m pip install -e '.[all]'
    touch "$STAMP"
fi
