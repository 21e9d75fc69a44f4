"""The OpenAI-compatible backend against a real server: llama-cpp-python's, serving the embedded GGUF.

The server (tests/_llama_server.py) is started once for the module on a free loopback port and
killed at the end. It takes a schema only as ``{"type": "json_object", "schema"}`` and ignores
``n``, which is what these tests check the backend copes with.
"""

from __future__ import annotations

import argparse

import httpx
import pytest
from _llama_server import MODEL, REQUEST_TIMEOUT, serve_llama  # noqa: F401

from txrobot._llm_setup import add_llm_arguments, backend_of
from txrobot.llm import BackendError, Environment, parse_response, response_schema
from txrobot.llm.backends import GenerationRequest, Message, OpenAICompatibleBackend
from txrobot.llm.choices import ChoiceSettings, chat_for
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.services.parameters import DEFAULT_LOCATIONS

from conftest import TOKEN

#: The cold system prompt alone takes ~40 s on one busy thread: whichever test comes first pays it.
pytestmark = pytest.mark.timeout(300)

ENVIRONMENT = Environment.of(DEFAULT_LOCATIONS)
SCHEMA = response_schema(bounded=True, locations=ENVIRONMENT.locations)
#: The system prompt and a request, as the LLM service sends them (so the server's prefix cache is shared).
CHAT = list(chat_for("drive to the kitchen", ENVIRONMENT, ChoiceSettings()))


async def test_an_explicit_dialect_the_server_refuses_is_a_clear_error(llama_server):
    backend = OpenAICompatibleBackend(llama_server, MODEL, dialect="json_schema", timeout=REQUEST_TIMEOUT)
    try:
        with pytest.raises(BackendError, match="refused the 'json_schema' dialect") as caught:
            await backend.complete(CHAT, max_tokens=8, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert "Input should be 'text' or 'json_object'" in caught.value.message
    assert "--llm-dialect" in caught.value.message


async def test_auto_detection_picks_json_object_schema_and_answers_parse(llama_server):
    backend = OpenAICompatibleBackend(llama_server, MODEL, timeout=REQUEST_TIMEOUT)
    try:
        text = await backend.complete(CHAT, max_tokens=384, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert backend.dialect == "json_object_schema"
    assert backend.structured_output["constrained"] is True
    assert parse_response(text).entries


async def test_n_answers_are_parallel_requests_since_the_server_ignores_n(llama_server):
    backend = OpenAICompatibleBackend(
        llama_server, MODEL, dialect="json_object_schema", timeout=REQUEST_TIMEOUT
    )
    requests = [GenerationRequest(tuple(CHAT), t) for t in (0.0, 0.9, 0.9)]
    try:
        answers = await backend.complete_many(requests, max_tokens=48, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert len(answers) == 3 and all(isinstance(a, str) and a for a in answers)
    assert backend.honours_n is False


async def test_txrobot_up_with_the_server_answers_a_request_with_choices(llama_server, plane, tmp_path):
    parser = argparse.ArgumentParser()
    add_llm_arguments(parser)
    args = parser.parse_args(["--llm", "openai", "--llm-url", llama_server, "--llm-model", MODEL])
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


async def test_a_tiny_client_timeout_is_the_timeout_error(llama_server):
    backend = OpenAICompatibleBackend(llama_server, MODEL, timeout=0.05)
    try:
        with pytest.raises(BackendError, match="did not answer in time") as caught:
            await backend.complete([*CHAT[:-1], Message("user", "say hello")], max_tokens=8)
    finally:
        await backend.aclose()
    assert caught.value.kind == "timeout"
