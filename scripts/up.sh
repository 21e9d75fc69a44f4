#!/usr/bin/env bash
# Installs everything, then starts the whole system on its embedded defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/txrobot up "$@"
