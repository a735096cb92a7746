#!/usr/bin/env bash
# Sets up a fresh machine, lints, and runs every test (slow ones included).
# Usage: bash scripts/test.sh [extra pytest arguments, e.g. -m "not slow"]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/python -m pytest "$@"
