"""llama-cpp-python's real OpenAI-compatible server, serving the embedded GGUF on loopback, for the tests.

The fixture ``llama_server`` (import :func:`serve_llama` into the test module) starts
``python -m llama_cpp.server`` once per test module on a free loopback port (one thread, a
4,096-token context, seed 0), yields the base URL (``http://127.0.0.1:PORT/v1``), serving the
model as :data:`MODEL`, and kills it at the end. It skips when llama_cpp.server cannot be
imported or the embedded model is missing. The first request with the full system prompt
evaluates ~2,400 prompt tokens (~20-40 s on one busy thread); later ones reuse the server's
cached prefix.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from txrobot.llm.backends import LocalModelConfig

__all__ = ["MODEL", "REQUEST_TIMEOUT", "START_TIMEOUT", "serve_llama"]

MODEL = "smollm2"
#: How long the server may take to load the model and answer /v1/models.
START_TIMEOUT = 120.0
#: Generous per-request timeout: the one-thread server queues concurrent requests.
REQUEST_TIMEOUT = 240.0


def _embedded_gguf() -> Path:
    config = LocalModelConfig(adapter=None)
    return config.model_dir / config.gguf_file


def _server_missing() -> str | None:
    """Why llama-cpp-python's server cannot run here, or None."""
    probe = subprocess.run(
        [sys.executable, "-c", "import llama_cpp.server.app"], capture_output=True, text=True, timeout=60
    )
    if probe.returncode != 0:
        last = (probe.stderr.strip().splitlines() or ["?"])[-1]
        return f"llama_cpp.server cannot be imported ({last}); bash scripts/install-llamacpp.sh installs it"
    return None


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _wait_until_serving(url: str, process: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + START_TIMEOUT
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(
                f"llama_cpp.server exited with {process.returncode}:\n{log.read_text()[-2000:]}"
            )
        try:
            if httpx.get(f"{url}/models", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.25)
    raise RuntimeError(f"llama_cpp.server did not serve in {START_TIMEOUT} s:\n{log.read_text()[-2000:]}")


@pytest.fixture(scope="module", name="llama_server")
def serve_llama(tmp_path_factory) -> Iterator[str]:
    """The base URL of a llama-cpp-python server serving the embedded GGUF as :data:`MODEL`."""
    why = _server_missing()
    if why:
        pytest.skip(why)
    gguf = _embedded_gguf()
    if not gguf.is_file():
        pytest.skip(f"the embedded model {gguf} is missing (bash scripts/setup.sh extracts it)")
    port = _free_port()
    log = tmp_path_factory.mktemp("llama-server") / "server.log"
    command = [
        sys.executable, "-m", "llama_cpp.server", "--model", str(gguf), "--model_alias", MODEL,
        "--host", "127.0.0.1", "--port", str(port), "--n_threads", "1", "--n_threads_batch", "1",
        "--n_ctx", "4096", "--seed", "0", "--verbose", "false",
    ]  # fmt: skip
    with log.open("wb") as output:
        process = subprocess.Popen(command, stdout=output, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}/v1"
    try:
        _wait_until_serving(url, process, log)
        yield url
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(10)
