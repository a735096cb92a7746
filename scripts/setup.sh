#!/usr/bin/env bash
# Creates .venv (if missing), installs drake_formation with its test tools and,
# where `dot` is missing and apt-get can be run as root, Graphviz.
# Usage: bash scripts/setup.sh        (PYTHON=python3.11 to choose the Python)
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$python" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet --editable '.[test]'
# Graphviz's `dot` renders the system diagrams (`drake-formation diagram`).
if ! command -v dot >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" -eq 0 ]; then
        echo "setup.sh: installing Graphviz (apt-get install graphviz)" >&2
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq >/dev/null
        apt-get install -y -qq graphviz >/dev/null
    else
        echo "setup.sh: warning: Graphviz's dot is missing; install Graphviz" \
            "(e.g. sudo apt-get install graphviz) to render diagrams" >&2
    fi
fi
