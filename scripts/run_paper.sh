#!/usr/bin/env bash
# Sets up a fresh machine and runs the paper's simulation (Section IV),
# synchronous and non-synchronous, writing output/paper_*.npz.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
mkdir -p output
for name in paper_sync paper_nonsync; do
    echo "== $name"
    .venv/bin/drake-formation simulate "$name" --output "output/$name.npz" --overwrite
done
