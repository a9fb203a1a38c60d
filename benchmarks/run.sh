#!/usr/bin/env bash
# One command for the benchmarks: install the peers, render the benchmark (once), run tracking, then
# the per-row counts (rows.py), then the detection-gap case (gaps.py), then process (end to end on a
# 3000-frame recording built once under the cache), print.
#   bash benchmarks/run.sh [--no-peers] [--all-cmc]
set -euo pipefail
cd "$(dirname "$0")/.."
[ -d .venv ] || python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q -e '.[bench]'
bash benchmarks/install_peers.sh >/dev/null
python benchmarks/tracking.py "$@"
python benchmarks/rows.py
python benchmarks/batch.py
python benchmarks/gaps.py $([[ " $* " == *" --no-peers "* ]] && echo --no-peers)
python benchmarks/process.py $([[ " $* " == *" --no-peers "* ]] && echo --no-peers)
