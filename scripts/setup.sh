#!/usr/bin/env bash
# Set up a fresh machine: a virtual environment in .venv with the project, its test tools and the
# notebook extra (the yield report: matplotlib, pandas, nbclient, ipykernel, nbconvert).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[dev,notebook]'
