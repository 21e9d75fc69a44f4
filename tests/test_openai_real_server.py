"""The OpenAI-compatible backend against a real server: llama-cpp-python's, serving the embedded GGUF.

The server is started once for the module on a free loopback port (``python -m llama_cpp.server``,
one thread) and killed at the end. It takes a schema only as ``{"type": "json_object", "schema"}``
and ignores ``n``, which is what these tests check the backend copes with. The first request
with the full system prompt evaluates ~2,400 prompt tokens (~20-40 s here); later ones reuse the
server's cached prefix.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from txrobot._llm_setup import add_llm_arguments, backend_of
from txrobot.llm import BackendError, Environment, parse_response, response_schema
from txrobot.llm.backends import GenerationRequest, LocalModelConfig, Message, OpenAICompatibleBackend
from txrobot.llm.choices import ChoiceSettings, chat_for
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.services.parameters import DEFAULT_LOCATIONS

from conftest import TOKEN

#: The cold system prompt alone takes ~40 s on one busy thread: whichever test comes first pays it.
pytestmark = pytest.mark.timeout(300)

MODEL = "smollm2"
#: How long the server may take to load the model and answer /v1/models.
START_TIMEOUT = 120.0
#: Generous per-request timeout: the one-thread server queues concurrent requests.
REQUEST_TIMEOUT = 240.0

ENVIRONMENT = Environment.of(DEFAULT_LOCATIONS)
SCHEMA = response_schema(bounded=True, locations=ENVIRONMENT.locations)
#: The system prompt and a request, as the LLM service sends them (so the server's prefix cache is shared).
CHAT = list(chat_for("drive to the kitchen", ENVIRONMENT, ChoiceSettings()))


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


@pytest.fixture(scope="module")
def server_url(tmp_path_factory) -> Iterator[str]:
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


async def test_an_explicit_dialect_the_server_refuses_is_a_clear_error(server_url):
    backend = OpenAICompatibleBackend(server_url, MODEL, dialect="json_schema", timeout=REQUEST_TIMEOUT)
    try:
        with pytest.raises(BackendError, match="refused the 'json_schema' dialect") as caught:
            await backend.complete(CHAT, max_tokens=8, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert "Input should be 'text' or 'json_object'" in caught.value.message
    assert "--llm-dialect" in caught.value.message


async def test_auto_detection_picks_json_object_schema_and_answers_parse(server_url):
    backend = OpenAICompatibleBackend(server_url, MODEL, timeout=REQUEST_TIMEOUT)
    try:
        text = await backend.complete(CHAT, max_tokens=384, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert backend.dialect == "json_object_schema"
    assert backend.structured_output["constrained"] is True
    assert parse_response(text).entries


async def test_n_answers_are_parallel_requests_since_the_server_ignores_n(server_url):
    backend = OpenAICompatibleBackend(
        server_url, MODEL, dialect="json_object_schema", timeout=REQUEST_TIMEOUT
    )
    requests = [GenerationRequest(tuple(CHAT), t) for t in (0.0, 0.9, 0.9)]
    try:
        answers = await backend.complete_many(requests, max_tokens=48, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert len(answers) == 3 and all(isinstance(a, str) and a for a in answers)
    assert backend.honours_n is False


async def test_txrobot_up_with_the_server_answers_a_request_with_choices(server_url, plane, tmp_path):
    parser = argparse.ArgumentParser()
    add_llm_arguments(parser)
    args = parser.parse_args(["--llm", "openai", "--llm-url", server_url, "--llm-model", MODEL])
    backend = backend_of(args)
    service = plane.add_llm(backend)
    config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path)
    headers = {"Authorization": f"Bearer {TOKEN}"}
    try:
        async with (
            Gateway(plane, config) as gateway,
            httpx.AsyncClient(base_url=gateway.url, headers=headers, timeout=REQUEST_TIMEOUT) as http,
        ):
            response = await http.post("/llm/requests", json={"text": "drive to the kitchen", "n": 2})
            status = (await http.get("/llm")).json()
    finally:
        await service.stop()
        await backend.aclose()
    assert response.status_code == 201, response.text
    record = response.json()
    assert record["state"] == "ready", record
    assert record["choices"] and all(choice["sentences"] for choice in record["choices"])
    assert (status["dialect"], status["constrained"], status["note"]) == ("json_object_schema", True, None)


async def test_a_tiny_client_timeout_is_the_timeout_error(server_url):
    backend = OpenAICompatibleBackend(server_url, MODEL, timeout=0.05)
    try:
        with pytest.raises(BackendError, match="did not answer in time") as caught:
            await backend.complete([*CHAT[:-1], Message("user", "say hello")], max_tokens=8)
    finally:
        await backend.aclose()
    assert caught.value.kind == "timeout"
