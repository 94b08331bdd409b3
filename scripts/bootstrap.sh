#!/usr/bin/env bash
# Make this checkout runnable: the system library open3d needs, a virtual environment in .venv,
# and the package with its test and batch extras at the exact versions of constraints.txt.
# Idempotent: a second call only checks.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"

# open3d loads libusb-1.0 at import time.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
    echo "omip-py setup: installing the system library libusb-1.0-0 (needed by open3d)" >&2
    if [ "$(id -u)" = 0 ]; then
        apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null
    elif command -v sudo >/dev/null; then
        sudo apt-get update -qq && sudo apt-get install -y -qq libusb-1.0-0 >/dev/null
    else
        echo "omip-py setup: cannot install libusb-1.0-0 without root; ask for it (apt-get install libusb-1.0-0)" >&2
        exit 1
    fi
fi

PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    echo "omip-py setup: creating the virtual environment .venv" >&2
    "$PYTHON" -m venv .venv
fi
stamp=.venv/.omip-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ]; then
    echo "omip-py setup: installing omip-py and its dependencies into .venv (a few minutes)" >&2
    .venv/bin/python -m pip install -q --disable-pip-version-check -c constraints.txt -e ".[test,batch]"
    touch "$stamp"
fi
