"""The OpenAI-compatible backend against a small fake server on loopback."""

from __future__ import annotations

import asyncio
import json

import pytest
import uvicorn
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, PlainTextResponse

from txrobot.llm import BackendError, parse_response, response_schema
from txrobot.llm.backends import Message, OpenAICompatibleBackend

ANSWER = '[{"Direct": {"instructions": [{"LoomoDrivesTo": {"NamedLocation": "kitchen"}}]}}]'


def fake_openai() -> tuple[FastAPI, list[dict]]:
    """A chat-completions server whose behaviour the model name picks."""
    app = FastAPI()
    seen: list[dict] = []

    @app.post("/v1/chat/completions")
    async def complete(request: Request):
        body = await request.json()
        seen.append({"body": body, "auth": request.headers.get("authorization")})
        mode = body["model"]
        if mode == "error":
            return PlainTextResponse("model crashed", status_code=500)
        if mode == "slow":
            await asyncio.sleep(2)
        if mode == "garbage":
            return PlainTextResponse("not json at all", status_code=200)
        if mode == "no-choices":
            return JSONResponse({"choices": []})
        return JSONResponse({"choices": [{"message": {"role": "assistant", "content": ANSWER}}]})

    return app, seen


@pytest.fixture
async def server():
    app, seen = fake_openai()
    config = uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning", lifespan="off")
    instance = uvicorn.Server(config)
    instance.install_signal_handlers = lambda: None
    task = asyncio.create_task(instance.serve())
    while not instance.started:
        await asyncio.sleep(0.01)
    port = instance.servers[0].sockets[0].getsockname()[1]
    yield f"http://127.0.0.1:{port}/v1", seen
    instance.should_exit = True
    await asyncio.wait_for(task, 5)


MESSAGES = [Message("system", "You are Loomo."), Message("user", "Go to the kitchen")]


async def test_a_completion_with_a_json_schema(server):
    url, seen = server
    backend = OpenAICompatibleBackend(url, "smol", api_key="sk-test")
    try:
        text = await backend.complete(MESSAGES, temperature=0.7, max_tokens=64, schema=response_schema())
    finally:
        await backend.aclose()
    assert parse_response(text).entries
    body = seen[0]["body"]
    assert body["messages"] == [
        {"role": "system", "content": "You are Loomo."},
        {"role": "user", "content": "Go to the kitchen"},
    ]
    assert (body["temperature"], body["max_tokens"]) == (0.7, 64)
    assert body["response_format"]["json_schema"]["schema"] == json.loads(json.dumps(response_schema()))
    assert seen[0]["auth"] == "Bearer sk-test"


@pytest.mark.parametrize(
    ("model", "kind", "match"),
    [
        pytest.param("error", "status", "500", id="server-error"),
        pytest.param("garbage", "body", "not JSON", id="invalid-json"),
        pytest.param("no-choices", "body", "no choices", id="no-choices"),
        pytest.param("slow", "timeout", "in time", id="timeout"),
    ],
)
async def test_server_failures_are_backend_errors(server, model, kind, match):
    url, _ = server
    backend = OpenAICompatibleBackend(url, model, timeout=0.5)
    try:
        with pytest.raises(BackendError, match=match) as caught:
            await backend.complete(MESSAGES)
    finally:
        await backend.aclose()
    assert caught.value.kind == kind


async def test_an_unreachable_server_is_a_connection_error():
    backend = OpenAICompatibleBackend("http://127.0.0.1:9/v1", "smol", timeout=1)
    try:
        with pytest.raises(BackendError) as caught:
            await backend.complete(MESSAGES)
    finally:
        await backend.aclose()
    assert caught.value.kind == "connection"


@pytest.mark.parametrize(
    ("url", "model"),
    [pytest.param("ftp://x", "m", id="bad-url"), pytest.param("http://x", "", id="no-model")],
)
def test_bad_configuration_is_refused(url, model):
    with pytest.raises(ValueError):
        OpenAICompatibleBackend(url, model)
