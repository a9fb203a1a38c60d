#!/usr/bin/env bash
# Install the third-party trackers that benchmarks/peers.py runs as benchmark
# peers into the currently active Python environment (activate the venv first).
#
#   roboflow trackers 2.6.1 (Apache-2.0)  -> SORT, ByteTrack, OC-SORT, BoT-SORT
#   boxmot 25.0.0 (AGPL-3.0)              -> ByteTrack, OcSort, BotSort
#
# boxmot is an external benchmark peer only: the product never imports it.
# It is installed with --no-deps, because its declared requirements pull
# torchvision, timm, huggingface-hub, pandas, pyarrow, scikit-learn, gdown, ...
# (and with them a multi-GB CUDA build of torch). Its ByteTrack, OcSort and
# BotSort modules need only torch, lapx and rich beyond what this project
# already installs (numpy, scipy, opencv, tqdm); torchvision is not needed.
#
# torch is pinned to exactly 2.13.0 and installed first: on this project's
# machines pip resolves that pin to the CPU wheel kept on local disk, while an
# unpinned torch (asked for directly or by another package) would download a
# CUDA build of several GB.
set -euo pipefail

PY="${PYTHON:-python}"

"$PY" -m pip install torch==2.13.0
"$PY" -m pip install trackers==2.6.1
"$PY" -m pip install --no-deps boxmot==25.0.0
"$PY" -m pip install lapx==0.11.1 "rich>=15.0.0"

# Check that every peer library imports and that torch is still the pinned one.
"$PY" - <<'EOF'
from importlib.metadata import version

import torch

import boxmot
import boxmot.trackers.box.botsort.tracker
import boxmot.trackers.box.bytetrack.tracker
import boxmot.trackers.box.ocsort.tracker
import trackers

assert torch.__version__.split("+")[0] == "2.13.0", torch.__version__
print(f"peers ok: torch {torch.__version__}, trackers {version('trackers')}, boxmot {boxmot.__version__}")
EOF
