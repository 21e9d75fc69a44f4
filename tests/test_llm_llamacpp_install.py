"""scripts/install-llamacpp.sh decides when to build: a fake interpreter records what pip was asked.

The fake ``.venv/bin/python`` answers the script's import checks as told (``FAKE_VERSION``: the
installed llama_cpp version, empty for none) and logs every ``-m pip`` call with its CMAKE_ARGS,
so no build runs and nothing is downloaded.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "install-llamacpp.sh"
VERSION = next(
    line.split("=", 1)[1] for line in SCRIPT.read_text().splitlines() if line.startswith("VERSION=")
)

FAKE_PYTHON = """#!/usr/bin/env bash
if [ "$1" = "-m" ] && [ "$2" = "pip" ]; then
  echo "CMAKE_ARGS=${CMAKE_ARGS:-} | ${*:3}" >>"$PIP_LOG"
  exit 0
fi
case "$2" in
  *"llama_cpp.__version__"*) [ -n "$FAKE_VERSION" ] && [ "$FAKE_VERSION" = "$WANT_VERSION" ] ;;
  *"llama_cpp.server.app"*) [ -n "$FAKE_VERSION" ] ;;
  *) exit 3 ;;
esac
"""


@pytest.fixture
def project(tmp_path: Path) -> Path:
    if shutil.which("c++") is None and shutil.which("g++") is None:
        pytest.skip("the script builds nothing without a C++ compiler")
    (tmp_path / "scripts").mkdir()
    shutil.copy(SCRIPT, tmp_path / "scripts" / SCRIPT.name)
    python = tmp_path / ".venv" / "bin" / "python"
    python.parent.mkdir(parents=True)
    python.write_text(FAKE_PYTHON)
    python.chmod(0o755)
    return tmp_path


def run(project: Path, installed: str) -> list[str]:
    """The pip calls of one run of the script, with ``installed`` as the importable version."""
    log = project / "pip.log"
    log.unlink(missing_ok=True)
    env = {
        **os.environ,
        "FAKE_VERSION": installed,
        "WANT_VERSION": VERSION,
        "PIP_LOG": str(log),
        "TXROBOT_LLAMA_CMAKE_ARGS": "-DGGML_NATIVE=OFF -DGGML_OPENMP=OFF",
    }
    subprocess.run(["bash", str(project / "scripts" / SCRIPT.name)], env=env, check=True, timeout=60,
                   capture_output=True)  # fmt: skip
    return log.read_text().splitlines() if log.exists() else []


def stamp(project: Path) -> Path:
    return project / ".venv" / "llamacpp-build.txt"


def test_a_fresh_venv_gets_a_build_with_the_flags_and_a_stamp_naming_them(project: Path):
    calls = run(project, installed="")
    assert len(calls) == 1
    assert calls[0].startswith("CMAKE_ARGS=-DGGML_NATIVE=OFF -DGGML_OPENMP=OFF | ")
    assert "install --no-cache-dir llama-cpp-python[server]==" in calls[0]
    assert "--force-reinstall" not in calls[0]
    assert stamp(project).read_text().strip() == (
        f"llama-cpp-python {VERSION} CMAKE_ARGS=-DGGML_NATIVE=OFF -DGGML_OPENMP=OFF"
    )


def test_a_build_with_the_same_flags_is_kept(project: Path):
    run(project, installed="")
    assert run(project, installed=VERSION) == []


@pytest.mark.parametrize(
    "old_stamp",
    [
        pytest.param(None, id="no-stamp-built-before-stamps"),
        pytest.param(f"llama-cpp-python {VERSION} CMAKE_ARGS=-DGGML_NATIVE=OFF", id="other-flags"),
    ],
)
def test_a_build_with_other_or_unknown_flags_is_rebuilt_in_place(project: Path, old_stamp: str | None):
    if old_stamp is not None:
        stamp(project).write_text(old_stamp + "\n")
    calls = run(project, installed=VERSION)
    assert len(calls) == 1
    assert "install --no-cache-dir --force-reinstall --no-deps llama-cpp-python[server]==" in calls[0]
    assert calls[0].startswith("CMAKE_ARGS=-DGGML_NATIVE=OFF -DGGML_OPENMP=OFF |")
    assert "-DGGML_OPENMP=OFF" in stamp(project).read_text()
    assert run(project, installed=VERSION) == []  # and then kept
