#!/usr/bin/env bash
# One command for the tracking benchmark: install the peers, render the benchmark (once), run, print.
#   bash benchmarks/run.sh [--no-peers] [--all-cmc]
set -euo pipefail
cd "$(dirname "$0")/.."
[ -d .venv ] || python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q -e '.[bench]'
bash benchmarks/install_peers.sh >/dev/null
python benchmarks/tracking.py "$@"
