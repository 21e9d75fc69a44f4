#!/usr/bin/env bash
# Installs everything into .venv (idempotent): torch first (CPU build), then
# txrobot with its development tools, then the embedded model file.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
PIP=(.venv/bin/python -m pip --disable-pip-version-check -q)
# torch before anything else: a plain 'torch' requirement would pull a CUDA build.
"${PIP[@]}" install 'torch==2.13.0'
"${PIP[@]}" install -e '.[dev]'
bash scripts/fetch-model.sh
