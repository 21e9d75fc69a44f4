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
# Debian's docker-compose (1.29, a Python program) validates compose.yaml in
# tests/test_compose.py; no Docker engine is needed, so skip the recommended docker.io.
if ! command -v docker-compose >/dev/null; then
  SUDO=()
  [ "$EUID" -eq 0 ] || SUDO=(sudo -n)
  if ! command -v apt-get >/dev/null; then
    echo "setup.sh: warning: no apt-get to install docker-compose;" \
      "tests/test_compose.py will skip its compose.yaml checks" >&2
  elif ! log=$({ "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq \
    && "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive \
      apt-get install -y -qq --no-install-recommends docker-compose; } 2>&1); then
    printf '%s\n' "$log" | tail -n 5 >&2
    echo "setup.sh: warning: could not install docker-compose (needs root or sudo);" \
      "tests/test_compose.py will skip its compose.yaml checks" >&2
  fi
fi
