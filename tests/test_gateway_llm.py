"""The plain-language endpoints over real HTTP and websocket connections on loopback."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator

import httpx
import pytest
import websockets
from _llm_fakes import BEDROOM, GARAGE, KITCHEN, STOP, GatedBackend, ScriptedBackend

from txrobot.llm.fewshot import UnknownSet, load_pool
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.services.llm import LLMServiceConfig

from conftest import TOKEN, eventually

AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
async def backend() -> ScriptedBackend:
    return ScriptedBackend([KITCHEN, KITCHEN, BEDROOM], cycle=True)


@pytest.fixture
def llm_config() -> LLMServiceConfig | None:
    return None


@pytest.fixture
async def llm_gateway(plane, add_loomo, backend, llm_config, tmp_path) -> AsyncIterator[Gateway]:
    await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0)
    await eventually(lambda: "loomo-1" in plane.world.poses)
    service = plane.add_llm(backend, llm_config)
    config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path, llm_burst=3)
    async with Gateway(plane, config) as server:
        yield server
    await service.stop()


@pytest.fixture
async def client(llm_gateway) -> AsyncIterator[httpx.AsyncClient]:
    async with httpx.AsyncClient(base_url=llm_gateway.url, headers=AUTH, timeout=10) as http:
        yield http


async def test_request_returns_the_choices(client):
    response = await client.post("/llm/requests", json={"text": "drive to the kitchen"})
    assert response.status_code == 201
    body = response.json()
    assert body["state"] == "ready"
    sentences = [c["sentences"] for c in body["choices"]]
    assert sentences == [["Loomo reaches the kitchen"], ["Loomo reaches the bedroom"]]
    assert body["choices"][0]["json"] == json.loads(KITCHEN)


async def test_request_without_waiting_is_accepted_and_can_be_polled(client):
    response = await client.post("/llm/requests", params={"wait": "false"}, json={"text": "kitchen"})
    assert response.status_code == 202 and response.json()["state"] == "generating"
    polled = await client.get(f"/llm/requests/{response.json()['id']}", params={"wait": 5})
    assert polled.json()["state"] == "ready"


async def test_choice_is_evaluated_then_executed(client):
    request = (await client.post("/llm/requests", json={"text": "drive to the kitchen"})).json()
    response = await client.post(f"/llm/requests/{request['id']}/choose", json={"choice": 0})
    assert response.status_code == 200
    execution = response.json()
    assert execution["executed"] and execution["verdict"]["passed"] and execution["transaction"]
    tx = (await client.get(f"/transactions/{execution['transaction']}")).json()
    assert tx["task_lists"][0]["tasks"][0]["kind"] == "LoomoDrive"


async def test_steps_are_events_on_the_websocket(llm_gateway, client):
    url = llm_gateway.url.replace("http", "ws", 1) + f"/ws?token={TOKEN}&topics=llm.**"
    async with websockets.connect(url) as ws:
        assert json.loads(await ws.recv())["op"] == "subscribed"
        request = (await client.post("/llm/requests", json={"text": "kitchen"})).json()
        await client.post(f"/llm/requests/{request['id']}/choose", json={"choice": 0})
        seen = []
        while len(seen) < 7:
            message = json.loads(await asyncio.wait_for(ws.recv(), 5))
            if message.get("op") == "event":
                seen.append(message["event"]["type"])
    assert seen == [
        "llm.request.received",
        "llm.choice.ready",  # the greedy answer (kitchen), offered alone
        "llm.choice.ready",  # the sampled bedroom (the sampled kitchen merged into the first)
        "llm.choices.ready",
        "llm.choice.selected",
        "llm.verdict",
        "llm.executed",
    ]


@pytest.mark.parametrize(
    ("body", "field"),
    [
        pytest.param({"text": ""}, "text", id="empty-text"),
        pytest.param({"text": "x" * 2001}, "text", id="too-long"),
        pytest.param({"text": "k", "n": 0}, "n", id="n-zero"),
        pytest.param({"text": "k", "prompt": "shouty"}, "prompt", id="unknown-prompt"),
        pytest.param({"text": "k", "fewshot": "bogus"}, "fewshot", id="unknown-fewshot-set"),
        pytest.param({"text": "k", "fewshot": "aom-0,zz-9"}, "fewshot", id="unknown-fewshot-example"),
        pytest.param({"text": "k", "fewshot": "/etc/best-set.json"}, "fewshot", id="fewshot-file-path"),
        pytest.param({"text": "k", "fewshot": "best-set.json"}, "fewshot", id="fewshot-file-name"),
        pytest.param({"text": "k", "colour": "red"}, "colour", id="extra-field"),
        pytest.param({"txt": "k"}, "text", id="missing-text"),
    ],
)
async def test_bad_requests_are_refused_with_the_field(client, body, field):
    response = await client.post("/llm/requests", json=body)
    assert response.status_code == 422, response.text
    error = response.json()["error"]
    assert field in (error["field"] or "") + json.dumps(error["details"])
    assert (await client.get("/llm/requests")).json() == []


async def test_choose_errors_map_to_http_statuses(client):
    assert (await client.post("/llm/requests/request-9/choose", json={"choice": 0})).status_code == 404
    request = (await client.post("/llm/requests", json={"text": "kitchen"})).json()
    choose = f"/llm/requests/{request['id']}/choose"
    assert (await client.post(choose, json={"choice": 7})).status_code == 409
    assert (await client.post(choose, json={"choice": -1})).status_code == 422
    assert (await client.post(choose, json={"choice": 0})).status_code == 200
    again = await client.post(choose, json={"choice": 0})
    assert again.status_code == 409 and again.json()["error"]["type"] == "InvalidTransition"


async def test_requests_need_the_token(llm_gateway):
    async with httpx.AsyncClient(base_url=llm_gateway.url) as anonymous:
        assert (await anonymous.post("/llm/requests", json={"text": "kitchen"})).status_code == 401
        assert (await anonymous.get("/llm")).status_code == 200


async def test_request_rate_is_limited_per_token(client):
    statuses = [(await client.post("/llm/requests", json={"text": "k"})).status_code for _ in range(4)]
    assert statuses == [201, 201, 201, 429]


async def test_no_valid_choice_is_said_plainly(plane, backend, client):
    backend.answers = [GARAGE]
    body = (await client.post("/llm/requests", json={"text": "garage"})).json()
    assert body["state"] == "no_choices" and body["choices"] == []
    assert body["message"].startswith("The model gave no usable answer")


async def test_gateway_without_a_language_model_answers_503(gateway):
    async with httpx.AsyncClient(base_url=gateway.url, headers=AUTH) as http:
        response = await http.post("/llm/requests", json={"text": "kitchen"})
    assert response.status_code == 503
    assert "without a language model" in response.json()["error"]["message"]


# -- greedy first (issue 17) ----------------------------------------------------------------------


async def test_a_request_shows_its_greedy_choice_while_the_others_are_generated(plane, llm_gateway, client):
    gated = plane.llm.backend = GatedBackend([KITCHEN, BEDROOM, KITCHEN])
    url = llm_gateway.url.replace("http", "ws", 1) + f"/ws?token={TOKEN}&topics=llm.choice.ready"
    async with websockets.connect(url) as ws:
        assert json.loads(await ws.recv())["op"] == "subscribed"
        request = (await client.post("/llm/requests", params={"wait": "false"}, json={"text": "k"})).json()
        event = json.loads(await asyncio.wait_for(ws.recv(), 5))["event"]
        assert event["payload"]["request"] == request["id"] and event["payload"]["index"] == 0
        partial = (await client.get(f"/llm/requests/{request['id']}")).json()
        assert partial["state"] == "generating"
        assert [c["sentences"] for c in partial["choices"]] == [["Loomo reaches the kitchen"]]
        assert partial["choices"][0] == event["payload"]["choice"]
        gated.gate.set()
        joined = json.loads(await asyncio.wait_for(ws.recv(), 5))["event"]
        assert joined["payload"]["index"] == 1
    done = (await client.get(f"/llm/requests/{request['id']}", params={"wait": 5})).json()
    assert done["state"] == "ready" and len(done["choices"]) == 2


async def test_the_greedy_choice_can_be_picked_before_the_others_arrive(plane, client):
    gated = plane.llm.backend = GatedBackend([STOP, KITCHEN, BEDROOM])
    request = (await client.post("/llm/requests", params={"wait": "false"}, json={"text": "stop"})).json()
    await eventually(lambda: plane.llm.get(request["id"]).offering)
    response = await client.post(f"/llm/requests/{request['id']}/choose", json={"choice": 0})
    assert response.status_code == 200 and response.json()["executed"]
    gated.gate.set()
    await eventually(lambda: plane.llm.get(request["id"]).attempts[0].seconds is not None)
    body = (await client.get(f"/llm/requests/{request['id']}")).json()
    assert body["state"] == "executed" and len(body["choices"]) == 1  # the rest were dropped


# -- few-shot sets per request (issue 18) ---------------------------------------------------------

POOL = {candidate.id: candidate for candidate in load_pool()}


def _system_prompt(backend: ScriptedBackend) -> str:
    return backend.calls[-1]["messages"][0].content


def _shots(prompt: str) -> list[str]:
    """The pool ids whose example request the system prompt carries, in pool order."""
    return [i for i, candidate in POOL.items() if f"Request: {candidate.request}\n" in prompt]


@pytest.mark.parametrize(
    ("spec", "ids"),
    [
        pytest.param("ld-0,tsl-1", ["tsl-1", "ld-0"], id="pool-ids"),
        pytest.param("named", ["ipr-2", "aom-1"], id="named-set"),
    ],
)
async def test_a_request_names_a_fewshot_set_and_its_examples_are_in_the_system_prompt(
    client, backend, monkeypatch, spec, ids
):
    monkeypatch.setattr("txrobot.llm.fewshot.pool.named_sets", lambda: {"named": ("aom-1", "ipr-2")})
    response = await client.post("/llm/requests", json={"text": "drive to the kitchen", "fewshot": spec})
    assert response.status_code == 201, response.text
    assert response.json()["fewshot"] == spec
    assert _shots(_system_prompt(backend)) == ids
    plain = (await client.post("/llm/requests", json={"text": "drive to the kitchen"})).json()
    assert plain["fewshot"] is None and _shots(_system_prompt(backend)) == []


async def test_an_unknown_fewshot_set_is_refused_naming_what_is_known(client, backend):
    response = await client.post("/llm/requests", json={"text": "kitchen", "fewshot": "best-of-all"})
    assert response.status_code == 422
    error = response.json()["error"]
    assert error["field"] == "fewshot"
    assert "'best-of-all'" in error["message"] and "sets: " in error["message"]
    assert all(i in error["message"] for i in POOL)
    assert backend.calls == [] and (await client.get("/llm/requests")).json() == []


@pytest.mark.parametrize("llm_config", [pytest.param(LLMServiceConfig(fewshot="tsl-0"), id="tsl-0")])
async def test_the_configured_fewshot_set_is_reported_used_and_can_be_turned_off(client, backend):
    settings = (await client.get("/llm")).json()["settings"]
    assert (settings["fewshot"], settings["examples"]) == ("tsl-0", 1)
    configured = (await client.post("/llm/requests", json={"text": "kitchen"})).json()
    assert configured["fewshot"] == "tsl-0" and _shots(_system_prompt(backend)) == ["tsl-0"]
    fetched = (await client.get(f"/llm/requests/{configured['id']}")).json()
    assert fetched["fewshot"] == "tsl-0"
    off = (await client.post("/llm/requests", json={"text": "kitchen", "fewshot": "none"})).json()
    assert off["fewshot"] is None and _shots(_system_prompt(backend)) == []


def test_a_configured_fewshot_set_that_is_unknown_is_refused():
    with pytest.raises(UnknownSet, match="unknown few-shot set or example 'nope'"):
        LLMServiceConfig(fewshot="nope")
