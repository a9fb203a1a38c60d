#!/usr/bin/env bash
# Set up a fresh machine: a virtual environment in .venv with the project, its test tools and the
# notebook extra (the yield report: matplotlib, pandas, nbclient, ipykernel, nbconvert) and the detect extra
# (torch and onnxruntime, to run YOLO models; onnx, in dev, builds the tests' tiny ONNX models) and the ray
# extra (the batch's Ray engine, whose tests run a local cluster), and TrackEval without its dependencies.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# torch first, pinned: 2.13.0 is the CPU build on this machine's disk; a plain "torch" requirement with no
# torch installed would pull a CUDA build of several GB. The detect extra's range is then already met.
.venv/bin/python -m pip install -q torch==2.13.0
.venv/bin/python -m pip install -q -e '.[dev,notebook,detect,ray]'
# TrackEval (the `eval` scores) without its dependencies: its wheel requires the GUI opencv-python, which
# installs beside opencv-python-headless, takes over cv2 and needs libGL.so.1 (absent on headless servers).
# What it imports is declared by this project (numpy, scipy, pycocotools, tabulate). A .venv set up before
# this line existed has the GUI build: remove it and put the headless build's files back.
.venv/bin/python -m pip install -q --no-deps trackeval==1.3.0
if .venv/bin/python -m pip show -q opencv-python >/dev/null 2>&1; then
    .venv/bin/python -m pip uninstall -q -y opencv-python
    headless=$(.venv/bin/python -c 'import importlib.metadata as m; print(m.version("opencv-python-headless"))')
    .venv/bin/python -m pip install -q --force-reinstall --no-deps "opencv-python-headless==$headless"
fi
