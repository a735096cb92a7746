#!/usr/bin/env bash
# Creates .venv (if missing) and installs drake_formation with its test tools.
# Usage: bash scripts/setup.sh        (PYTHON=python3.11 to choose the Python)
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$python" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet --editable '.[test]'
