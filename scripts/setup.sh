#!/usr/bin/env bash
# Installs everything into .venv (idempotent): torch first (CPU build), then
# txrobot with its development tools, then llama-cpp-python (built from source
# for this CPU, the embedded model's default engine), then the embedded model file.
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
bash scripts/install-llamacpp.sh
bash scripts/fetch-model.sh
# the llama.cpp engine's caches (the adapter merged into a GGUF, the system prompt's state), so the
# first 'txrobot up' is warm too; seconds when they exist
if .venv/bin/python -c "import llama_cpp" 2>/dev/null; then
  .venv/bin/python -m txrobot.llm.backends.llamacpp || echo "setup.sh: warning: the llama.cpp warm-up failed" >&2
fi
# apt_install WHAT_SKIPS PACKAGE...: Debian packages as root or with sudo; a warning (not a failure)
# when neither works, naming the tests that will skip.
apt_install() {
  local skips=$1 log
  shift
  local SUDO=()
  [ "$EUID" -eq 0 ] || SUDO=(sudo -n)
  if ! command -v apt-get >/dev/null; then
    echo "setup.sh: warning: no apt-get to install $*; $skips" >&2
  elif ! log=$({ "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq \
    && "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive \
      apt-get install -y -qq --no-install-recommends "$@"; } 2>&1); then
    printf '%s\n' "$log" | tail -n 5 >&2
    echo "setup.sh: warning: could not install $* (needs root or sudo); $skips" >&2
  fi
}
# Debian's docker-compose (1.29, a Python program) validates compose.yaml in
# tests/test_compose.py; no Docker engine is needed, so skip the recommended docker.io.
if ! command -v docker-compose >/dev/null; then
  apt_install "tests/test_compose.py will skip its compose.yaml checks" docker-compose
fi
# Debian's Chromium for the browser tests of webui/ (tests/test_webui_*.py): Playwright drives it through
# executable_path, so no browser is downloaded; chromium-driver serves Selenium users.
if ! command -v chromium >/dev/null; then
  apt_install "tests/test_webui_*.py will skip" chromium chromium-driver
fi
