#!/usr/bin/env bash
# Set up a fresh machine: a virtual environment in .venv with the project, its test tools and the
# notebook extra (the yield report: matplotlib, pandas, nbclient, ipykernel, nbconvert) and the detect extra
# (torch and onnxruntime, to run YOLO models; onnx, in dev, builds the tests' tiny ONNX models) and the ray
# extra (the batch's Ray engine, whose tests run a local cluster).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# torch first, pinned: 2.13.0 is the CPU build on this machine's disk; a plain "torch" requirement with no
# torch installed would pull a CUDA build of several GB. The detect extra's range is then already met.
.venv/bin/python -m pip install -q torch==2.13.0
.venv/bin/python -m pip install -q -e '.[dev,notebook,detect,ray]'
