#!/usr/bin/env bash
# Builds and installs llama-cpp-python (the local model's default engine) into .venv from its
# PyPI source, with its [server] extra (python -m llama_cpp.server: tests/test_openai_real_server.py
# runs it). Idempotent: when that version is already importable and was built with the flags this
# run would use (the stamp .venv/llamacpp-build.txt records version and flags), only the extra's
# pure-Python packages are added if missing; a build with other flags (or without a stamp: built
# before the stamp existed) is rebuilt, and pip swaps the new build in only once it is built.
#
# The build flags follow this CPU's /proc/cpuinfo: llama.cpp's default native build
# (-DGGML_NATIVE=ON: AMX int8 and weight repacking) crashes with a segmentation fault on any
# evaluation of more than one token on the AVX-512/AMX CPUs this project runs on, so x86 builds
# name each instruction set instead, AVX-512 only where the CPU has it and never AMX.
# OpenMP stays on: -DGGML_OPENMP=OFF (ggml's own thread pool) was measured and not faster
# (docs/benchmarks.md, issue 17, fifth run).
# TXROBOT_LLAMA_CMAKE_ARGS replaces the chosen flags. Takes ~4-6 minutes on 2 cores.
# --print-flags: print the flags this CPU gets and exit.
set -euo pipefail
cd "$(dirname "$0")/.."
VERSION=0.3.36
PY=.venv/bin/python
has() { grep -qw "$1" /proc/cpuinfo 2>/dev/null; }
cmake_args() {
  if [ -n "${TXROBOT_LLAMA_CMAKE_ARGS:-}" ]; then
    echo "$TXROBOT_LLAMA_CMAKE_ARGS"
    return
  fi
  case "$(uname -m)" in
    x86_64 | amd64) ;;
    *) echo "-DGGML_NATIVE=ON"; return ;;
  esac
  local args="-DGGML_NATIVE=OFF -DGGML_AMX_INT8=OFF"
  local flag
  for flag in avx:AVX avx2:AVX2 fma:FMA f16c:F16C; do
    if has "${flag%%:*}"; then args+=" -DGGML_${flag#*:}=ON"; else args+=" -DGGML_${flag#*:}=OFF"; fi
  done
  if has avx512f && has avx512bw && has avx512vl && has avx512dq && has avx512cd; then
    args+=" -DGGML_AVX512=ON"
    if has avx512_vnni; then args+=" -DGGML_AVX512_VNNI=ON"; else args+=" -DGGML_AVX512_VNNI=OFF"; fi
  else
    args+=" -DGGML_AVX512=OFF -DGGML_AVX512_VNNI=OFF"
  fi
  echo "$args"
}
if [ "${1:-}" = "--print-flags" ]; then
  cmake_args
  exit 0
fi
PACKAGE="llama-cpp-python[server]==$VERSION"
ARGS=$(cmake_args)
STAMP=.venv/llamacpp-build.txt
WANT="llama-cpp-python $VERSION CMAKE_ARGS=$ARGS"
installed=false
if "$PY" -c "import sys, llama_cpp; sys.exit(llama_cpp.__version__ != '$VERSION')" 2>/dev/null; then
  installed=true
  if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$WANT" ]; then
    if ! "$PY" -c "import llama_cpp.server.app" 2>/dev/null; then
      # the installed build satisfies the pin, so this adds the server's packages and builds nothing
      "$PY" -m pip --disable-pip-version-check -q install "$PACKAGE"
    fi
    exit 0
  fi
fi
if ! command -v c++ >/dev/null && ! command -v g++ >/dev/null; then
  if $installed; then
    echo "install-llamacpp.sh: no C++ compiler (apt-get install g++ cmake); keeping the installed build" \
      "(wanted: $WANT)" >&2
  else
    echo "install-llamacpp.sh: no C++ compiler (apt-get install g++ cmake); the local model falls back to" \
      "the transformers engine" >&2
  fi
  exit 0
fi
PIP=("$PY" -m pip --disable-pip-version-check -q install --no-cache-dir)
if $installed; then
  # built with other flags (see $STAMP): rebuild only the package; its dependencies stay
  echo "install-llamacpp.sh: rebuilding llama-cpp-python $VERSION (was: $(cat "$STAMP" 2>/dev/null ||
    echo "no stamp, flags unknown"))" >&2
  PIP+=(--force-reinstall --no-deps)
fi
echo "install-llamacpp.sh: building llama-cpp-python $VERSION with CMAKE_ARGS=\"$ARGS\" (a few minutes)" >&2
started=$(date +%s)
# --no-cache-dir: a wheel cached from a build with other flags must not be reused
CMAKE_ARGS="$ARGS" CMAKE_BUILD_PARALLEL_LEVEL="$(nproc 2>/dev/null || echo 2)" "${PIP[@]}" "$PACKAGE"
if $installed && ! "$PY" -c "import llama_cpp.server.app" 2>/dev/null; then
  "$PY" -m pip --disable-pip-version-check -q install "$PACKAGE"
fi
echo "$WANT" >"$STAMP"
echo "install-llamacpp.sh: built in $(($(date +%s) - started)) s" >&2
