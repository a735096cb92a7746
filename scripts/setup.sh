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
# apt-get, waiting up to 10 minutes while another apt-get (e.g. a new
# machine's first upgrades) holds its locks: `update` fails at once on a held
# lock, whatever DPkg::Lock::Timeout says.
apt_get() {
    local err
    for _ in $(seq 60); do
        if err=$(apt-get -o DPkg::Lock::Timeout=10 "$@" 2>&1 >/dev/null); then
            return 0
        fi
        case $err in
            *"Could not get lock"*) sleep 10 ;;
            *) echo "$err" >&2; return 1 ;;
        esac
    done
    echo "$err" >&2
    return 1
}
# Graphviz's `dot` renders the system diagrams (`drake-formation diagram`).
if ! command -v dot >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" -eq 0 ]; then
        echo "setup.sh: installing Graphviz (apt-get install graphviz)" >&2
        export DEBIAN_FRONTEND=noninteractive
        apt_get update -qq
        apt_get install -y -qq graphviz
    else
        echo "setup.sh: warning: Graphviz's dot is missing; install Graphviz" \
            "(e.g. sudo apt-get install graphviz) to render diagrams" >&2
    fi
fi
