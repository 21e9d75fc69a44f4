"""The OpenAI-compatible backend against a small fake server on loopback (fast; the real server is in
``test_openai_real_server.py``)."""

from __future__ import annotations

import argparse
import asyncio
import json

import httpx
import pytest
import uvicorn
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, PlainTextResponse

from txrobot._llm_setup import LLM_DIALECTS, add_llm_arguments, backend_of
from txrobot.llm import BackendError, parse_response, response_schema
from txrobot.llm.backends import GenerationRequest, Message, OpenAICompatibleBackend, make_backend
from txrobot.llm.backends._dialects import AUTO, DIALECTS
from txrobot.services.gateway import Gateway, GatewayConfig

from conftest import TOKEN

SCHEMA = response_schema()
#: llama-cpp-python 0.3.36's server's answer to a json_schema response_format (seen on a real one).
LLAMA_CPP_PYTHON_REFUSAL = (
    "1 validation error:\n  {'type': 'literal_error', 'loc': ('body', 'response_format', 'type'), "
    "'msg': \"Input should be 'text' or 'json_object'\", 'input': 'json_schema'}"
)


def _speaks(text: str) -> str:
    return json.dumps([{"Direct": {"instructions": [{"LoomoSpeaks": text}]}}])


def _error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": {"message": message, "type": "invalid_request_error"}}, status_code=status)


def _refusal(model: str, body: dict) -> JSONResponse | None:
    """The server's refusal of the request's response_format, if its kind of server refuses it."""
    kind = (body.get("response_format") or {}).get("type")
    if model == "llamacpp-py" and kind not in (None, "text", "json_object"):
        return _error(500, LLAMA_CPP_PYTHON_REFUSAL)
    if model == "no-schema" and kind is not None:
        return _error(400, "response_format is not supported by this server")
    return None


def fake_openai() -> tuple[FastAPI, list[dict]]:
    """A chat-completions server whose behaviour the model name picks.

    smol: OpenAI (json_schema, honours n); llamacpp-py: llama-cpp-python's server (refuses
    json_schema, ignores n); no-schema: refuses any response_format; one-choice: refuses n != 1
    (llama.cpp's server); error, slow, garbage, no-choices: failures. Answers say which choice
    of which temperature they are, as text for LoomoSpeaks.
    """
    app = FastAPI()
    seen: list[dict] = []

    @app.post("/v1/chat/completions")
    async def complete(request: Request):
        body = await request.json()
        seen.append({"body": body, "auth": request.headers.get("authorization")})
        mode = body["model"]
        if mode == "error":
            return _error(500, "model crashed")
        if mode == "slow":
            await asyncio.sleep(2)
        if mode == "garbage":
            return PlainTextResponse("not json at all", status_code=200)
        if mode == "no-choices":
            return JSONResponse({"choices": []})
        refusal = _refusal(mode, body)
        if refusal is not None:
            return refusal
        n = body.get("n", 1)
        if mode == "one-choice" and n != 1:
            return _error(400, "Only one completion choice is allowed")
        count = 1 if mode == "llamacpp-py" else n
        texts = [_speaks(f"t{body['temperature']}") for _ in range(count)]
        return JSONResponse(
            {"choices": [{"index": i, "message": {"content": t}} for i, t in enumerate(texts)]}
        )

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
        text = await backend.complete(MESSAGES, temperature=0.7, max_tokens=64, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert parse_response(text).entries
    body = seen[0]["body"]
    assert body["messages"] == [
        {"role": "system", "content": "You are Loomo."},
        {"role": "user", "content": "Go to the kitchen"},
    ]
    assert (body["temperature"], body["max_tokens"]) == (0.7, 64)
    assert "n" not in body
    assert body["response_format"]["json_schema"]["schema"] == json.loads(json.dumps(SCHEMA))
    assert seen[0]["auth"] == "Bearer sk-test"


@pytest.mark.parametrize(
    ("model", "dialect", "constrained", "requests"),
    [
        pytest.param("smol", "json_schema", True, 2, id="openai"),
        pytest.param("llamacpp-py", "json_object_schema", True, 3, id="llama-cpp-python"),
        pytest.param("no-schema", "none", False, 4, id="no-schema-support"),
    ],
)
async def test_auto_detects_the_dialect_once_and_keeps_it(server, model, dialect, constrained, requests):
    url, seen = server
    backend = OpenAICompatibleBackend(url, model)
    assert backend.structured_output["dialect"] is None
    try:
        for _ in range(2):
            parse_response(await backend.complete(MESSAGES, schema=SCHEMA))
    finally:
        await backend.aclose()
    assert backend.dialect == dialect and len(seen) == requests
    status = backend.structured_output
    assert (status["dialect"], status["configured"], status["constrained"]) == (dialect, AUTO, constrained)
    assert (status["note"] is not None) == (not constrained)
    if not constrained:
        assert "unconstrained" in status["note"] and "response_format is not supported" in status["note"]
        assert "response_format" not in seen[-1]["body"]


async def test_concurrent_first_requests_detect_the_dialect_once(server):
    url, seen = server
    backend = OpenAICompatibleBackend(url, "llamacpp-py")
    try:
        await asyncio.gather(*(backend.complete(MESSAGES, schema=SCHEMA) for _ in range(4)))
    finally:
        await backend.aclose()
    kinds = [s["body"]["response_format"]["type"] for s in seen]
    assert kinds.count("json_schema") == 1 and kinds.count("json_object") == 4


async def test_requests_without_a_schema_send_no_format_and_detect_nothing(server):
    url, seen = server
    backend = OpenAICompatibleBackend(url, "llamacpp-py")
    try:
        await backend.complete(MESSAGES)
    finally:
        await backend.aclose()
    assert "response_format" not in seen[0]["body"] and backend.dialect is None


@pytest.mark.parametrize(
    ("dialect", "field", "expected"),
    [
        pytest.param(
            "json_schema",
            "response_format",
            {"type": "json_schema", "json_schema": {"name": "response", "schema": SCHEMA, "strict": True}},
            id="json_schema",
        ),
        pytest.param(
            "json_object_schema",
            "response_format",
            {"type": "json_object", "schema": SCHEMA},
            id="json_object",
        ),
        pytest.param("guided_json", "guided_json", SCHEMA, id="vllm"),
        pytest.param("ollama_format", "format", SCHEMA, id="ollama"),
    ],
)
async def test_each_dialect_puts_the_schema_where_its_servers_read_it(server, dialect, field, expected):
    url, seen = server
    backend = OpenAICompatibleBackend(url, "smol", dialect=dialect)
    assert backend.structured_output == {
        "dialect": dialect,
        "configured": dialect,
        "constrained": True,
        "note": None,
    }
    try:
        await backend.complete(MESSAGES, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert len(seen) == 1 and seen[0]["body"][field] == json.loads(json.dumps(expected))
    others = {"response_format", "guided_json", "format"} - {field}
    assert not others & set(seen[0]["body"])


async def test_the_none_dialect_sends_no_schema_and_says_so(server):
    url, seen = server
    backend = OpenAICompatibleBackend(url, "smol", dialect="none")
    try:
        await backend.complete(MESSAGES, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert not {"response_format", "guided_json", "format"} & set(seen[0]["body"])
    assert backend.structured_output["constrained"] is False
    assert "unconstrained" in backend.structured_output["note"]


async def test_a_dialect_the_server_refuses_is_a_clear_error(server):
    url, seen = server
    backend = OpenAICompatibleBackend(url, "llamacpp-py", dialect="json_schema")
    try:
        with pytest.raises(BackendError, match=r"refused the 'json_schema' dialect.*--llm-dialect") as caught:
            await backend.complete(MESSAGES, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert (caught.value.kind, caught.value.status, caught.value.dialect) == ("status", 500, "json_schema")
    assert "Input should be 'text' or 'json_object'" in caught.value.message
    assert len(seen) == 1


def test_an_unknown_dialect_is_a_value_error_naming_the_known_ones():
    with pytest.raises(
        ValueError, match=r"unknown dialect 'xml' \(known: auto, json_schema, json_object_schema,"
    ):
        OpenAICompatibleBackend("http://127.0.0.1:9/v1", "smol", dialect="xml")
    with pytest.raises(ValueError, match="unknown dialect"):
        make_backend("openai", base_url="http://127.0.0.1:9/v1", model="smol", dialect="xml")


@pytest.mark.parametrize(
    ("model", "requests_first", "requests_again"),
    [
        pytest.param("smol", 2, 2, id="honours-n"),
        pytest.param("llamacpp-py", 1 + 1 + 1, 1 + 2, id="ignores-n"),
        pytest.param("one-choice", 1 + 1 + 2, 1 + 2, id="refuses-n"),
    ],
)
async def test_n_answers_use_n_where_the_server_honours_it(server, model, requests_first, requests_again):
    url, seen = server
    backend = OpenAICompatibleBackend(url, model, dialect="json_object_schema")
    requests = [GenerationRequest(tuple(MESSAGES), t) for t in (0.0, 0.7, 0.7)]
    try:
        first = await backend.complete_many(requests, max_tokens=32, schema=SCHEMA)
        count = len(seen)
        again = await backend.complete_many(requests, max_tokens=32, schema=SCHEMA)
    finally:
        await backend.aclose()
    speaks = [parse_response(text).entries[0].Direct.instructions[0].LoomoSpeaks for text in first]
    assert speaks == ["t0.0", "t0.7", "t0.7"] and again == first
    assert (count, len(seen) - count) == (requests_first, requests_again)
    assert sorted(s["body"].get("n", 1) for s in seen[count:]) == ([1, 2] if model == "smol" else [1, 1, 1])


@pytest.mark.parametrize(
    ("model", "kind", "match"),
    [
        pytest.param("error", "status", "500: model crashed", id="server-error"),
        pytest.param("garbage", "body", "not JSON", id="invalid-json"),
        pytest.param("no-choices", "body", "no choices", id="no-choices"),
        pytest.param("slow", "timeout", r"in time \(0.5 s\)", id="timeout"),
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


async def test_a_server_error_keeps_the_servers_message(server):
    url, _ = server
    backend = OpenAICompatibleBackend(url, "error")
    try:
        with pytest.raises(BackendError) as caught:
            await backend.complete(MESSAGES, schema=SCHEMA)
    finally:
        await backend.aclose()
    assert (caught.value.status, caught.value.server_message) == (500, "model crashed")


async def test_an_unreachable_server_is_a_connection_error():
    backend = OpenAICompatibleBackend("http://127.0.0.1:9/v1", "smol", timeout=1)
    try:
        with pytest.raises(BackendError) as caught:
            await backend.complete(MESSAGES)
    finally:
        await backend.aclose()
    assert caught.value.kind == "connection"


@pytest.mark.parametrize(
    ("url", "model", "timeout"),
    [
        pytest.param("ftp://x", "m", 1.0, id="bad-url"),
        pytest.param("http://x", "", 1.0, id="no-model"),
        pytest.param("http://x", "m", 0.0, id="no-timeout"),
    ],
)
def test_bad_configuration_is_refused(url, model, timeout):
    with pytest.raises(ValueError):
        OpenAICompatibleBackend(url, model, timeout=timeout)


def test_the_cli_offers_every_dialect():
    assert (AUTO, *DIALECTS) == LLM_DIALECTS


@pytest.mark.parametrize(
    ("argv", "env", "dialect"),
    [
        pytest.param([], None, AUTO, id="default"),
        pytest.param(["--llm-dialect", "json_object_schema"], None, "json_object_schema", id="flag"),
        pytest.param([], "guided_json", "guided_json", id="environment"),
        pytest.param(["--llm-dialect", "none"], "guided_json", "none", id="flag-over-environment"),
    ],
)
async def test_txrobot_up_options_choose_the_dialect(monkeypatch, argv, env, dialect):
    if env is None:
        monkeypatch.delenv("TXROBOT_LLM_DIALECT", raising=False)
    else:
        monkeypatch.setenv("TXROBOT_LLM_DIALECT", env)
    parser = argparse.ArgumentParser()
    add_llm_arguments(parser)
    args = parser.parse_args(
        ["--llm", "openai", "--llm-url", "http://127.0.0.1:9/v1", "--llm-model", "m", *argv]
    )
    backend = backend_of(args)
    try:
        assert isinstance(backend, OpenAICompatibleBackend) and backend.configured_dialect == dialect
    finally:
        await backend.aclose()


@pytest.mark.parametrize(
    ("argv", "env", "parallel"),
    [
        pytest.param([], None, 1, id="default"),
        pytest.param(["--llm-parallel", "4"], None, 4, id="flag"),
        pytest.param([], "8", 8, id="environment"),
    ],
)
async def test_txrobot_up_options_set_the_requests_in_flight(monkeypatch, argv, env, parallel):
    if env is None:
        monkeypatch.delenv("TXROBOT_LLM_PARALLEL", raising=False)
    else:
        monkeypatch.setenv("TXROBOT_LLM_PARALLEL", env)
    parser = argparse.ArgumentParser()
    add_llm_arguments(parser)
    args = parser.parse_args(
        ["--llm", "openai", "--llm-url", "http://127.0.0.1:9/v1", "--llm-model", "m", *argv]
    )
    backend = backend_of(args)
    try:
        assert isinstance(backend, OpenAICompatibleBackend) and backend.parallel == parallel
    finally:
        await backend.aclose()


@pytest.mark.parametrize("value", [pytest.param("0", id="zero"), pytest.param("many", id="word")])
def test_a_bad_llm_parallel_is_refused(value, capsys):
    parser = argparse.ArgumentParser()
    add_llm_arguments(parser)
    with pytest.raises(SystemExit):
        parser.parse_args(["--llm-parallel", value])
    assert "--llm-parallel" in capsys.readouterr().err


async def test_get_llm_says_when_the_server_takes_no_schema(server, plane, tmp_path):
    url, _ = server
    backend = make_backend("openai", base_url=url, model="no-schema", timeout=5)
    service = plane.add_llm(backend)
    config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path)
    try:
        async with Gateway(plane, config) as gateway, httpx.AsyncClient(base_url=gateway.url) as http:
            before = (await http.get("/llm")).json()
            await backend.complete(MESSAGES, schema=SCHEMA)
            after = (await http.get("/llm")).json()
    finally:
        await service.stop()
        await backend.aclose()
    assert (before["dialect"], before["constrained"]) == (None, None) and "first" in before["note"]
    assert (after["backend"], after["dialect"], after["constrained"]) == (
        "OpenAICompatibleBackend",
        "none",
        False,
    )
    assert "unconstrained" in after["note"]


@pytest.mark.parametrize("parallel", [pytest.param(1, id="one-at-a-time"), pytest.param(3, id="three")])
async def test_at_most_parallel_requests_are_in_flight(parallel):
    in_flight, peak = 0, 0

    async def answer(request: httpx.Request) -> httpx.Response:
        nonlocal in_flight, peak
        in_flight += 1
        peak = max(peak, in_flight)
        await asyncio.sleep(0.01)  # let the other requests in, if the backend sends them
        in_flight -= 1
        return httpx.Response(200, json={"choices": [{"message": {"content": _speaks("hi")}}]})

    transport = httpx.MockTransport(answer)
    backend = OpenAICompatibleBackend("http://fake/v1", "smol", parallel=parallel, transport=transport)
    requests = [GenerationRequest(tuple(MESSAGES), t) for t in (0.0, 0.3, 0.6, 0.9, 1.2)]
    try:
        answers = await backend.complete_many(requests)
    finally:
        await backend.aclose()
    assert len(answers) == 5 and peak == parallel
