"""The HTTP API's contract for bad requests, authentication and publishing (real server on loopback).

Every bad request gets a 4xx JSON ``{"error": {"type", "message", "field", "details"}}`` whose message
names the problem, and changes nothing: the list endpoints read the same before and after and no
event is published on the bus.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

import httpx
import pytest

from txrobot.services.gateway import GatewayConfig, create_app
from txrobot.shared.models import Event

from conftest import TOKEN, eventually

AUTH = {"Authorization": f"Bearer {TOKEN}"}
JSON = {"content-type": "application/json"}
TALK = [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "hello"}}]}]
WAIT = [{"tasks": [{"kind": "Wait", "parameters": {"seconds": 0}}]}]
LONG_DRIVE = [{"tasks": [{"kind": "LoomoDrive", "parameters": {"x_cm": 100000.0, "y_cm": 0.0}}]}]
LIST_ENDPOINTS = ("/transactions", "/triggers", "/parameters", "/resources", "/robots", "/health")


# -- helpers ------------------------------------------------------------------


def assert_error(response: httpx.Response, status: int, kind: str, *words: str) -> dict[str, Any]:
    """The response is ``status`` with a well-formed error body of ``kind`` whose message has ``words``."""
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith("application/json")
    body = response.json()
    assert set(body) == {"error"}, body
    error = body["error"]
    assert set(error) == {"type", "message", "field", "details"}, error
    assert error["type"] == kind, error
    assert isinstance(error["message"], str) and error["message"], error
    assert error["field"] is None or isinstance(error["field"], str), error
    assert isinstance(error["details"], list), error
    assert "Traceback" not in response.text
    for word in words:
        assert word.lower() in error["message"].lower(), (word, error["message"])
    return error


def _without_heartbeats(value: Any) -> Any:
    """``value`` without ``last_heartbeat`` fields (they move with every heartbeat)."""
    if isinstance(value, dict):
        return {k: _without_heartbeats(v) for k, v in value.items() if k != "last_heartbeat"}
    if isinstance(value, list):
        return [_without_heartbeats(v) for v in value]
    return value


async def snapshot(client: httpx.AsyncClient) -> dict[str, Any]:
    """What the list endpoints show (all else in them only changes on a change of state)."""
    state = {}
    for path in LIST_ENDPOINTS:
        response = await client.get(path)
        assert response.status_code == 200, response.text
        state[path] = _without_heartbeats(response.json())
    return state


class Watch:
    """Every bus event published while it is open (to prove that a refused request published nothing)."""

    def __init__(self, plane, pattern: str = "**") -> None:
        self.sub = plane.bus.subscribe(pattern, maxsize=100_000, owner=None)

    def drain(self, ignore: tuple[str, ...] = ()) -> list[Event]:
        seen = []
        while (event := self.sub.get_nowait()) is not None:
            if not event.type.startswith(ignore):
                seen.append(event)
        return seen

    def close(self) -> None:
        self.sub.close()


@pytest.fixture
async def client(gateway):
    async with httpx.AsyncClient(base_url=gateway.url, timeout=10) as http:
        yield http


async def refused_and_nothing_changed(
    plane, client: httpx.AsyncClient, method: str, path: str, **kwargs: Any
) -> httpx.Response:
    """Send one request; assert that the list endpoints and the bus saw no change."""
    before = await snapshot(client)
    watch = Watch(plane)
    try:
        response = await client.request(method, path, **kwargs)
        await asyncio.sleep(0.02)  # anything it set off would publish by now
        assert watch.drain(ignore=("robot.pose", "task.progress", "robot.")) == []
    finally:
        watch.close()
    assert await snapshot(client) == before
    assert 400 <= response.status_code < 500, response.text
    return response


# -- malformed and invalid bodies ----------------------------------------------------------------------


BAD_TRANSACTIONS = [
    pytest.param(
        {"content": b'{"priority": 1, "task_lists": [', "headers": {**AUTH, **JSON}},
        422,
        "ValidationError",
        ("json",),
        id="malformed-json",
    ),
    pytest.param(
        {"content": b"", "headers": {**AUTH, **JSON}}, 422, "ValidationError", ("required",), id="empty-body"
    ),
    pytest.param(
        {"json": [TALK], "headers": AUTH}, 422, "ValidationError", ("body",), id="array-instead-of-object"
    ),
    pytest.param(
        {"json": {"priority": "high", "task_lists": TALK}, "headers": AUTH},
        422,
        "ValidationError",
        ("priority", "integer"),
        id="priority-high",
    ),
    pytest.param(
        {"json": {"priority": 1.5, "task_lists": TALK}, "headers": AUTH},
        422,
        "ValidationError",
        ("priority",),
        id="priority-fraction",
    ),
    pytest.param(
        {"json": {"priority": 101, "task_lists": TALK}, "headers": AUTH},
        422,
        "InvalidPriority",
        ("priority", "101", "0..100"),
        id="priority-101",
    ),
    pytest.param(
        {"json": {"priority": -1, "task_lists": TALK}, "headers": AUTH},
        422,
        "InvalidPriority",
        ("priority", "-1"),
        id="priority-negative",
    ),
    pytest.param(
        {"json": {"priority": 1}, "headers": AUTH},
        422,
        "ValidationError",
        ("task_lists", "required"),
        id="task-lists-missing",
    ),
    pytest.param(
        {"json": {"priority": 1, "task_lists": []}, "headers": AUTH},
        422,
        "EmptyTransaction",
        ("task list",),
        id="task-lists-empty",
    ),
    pytest.param(
        {"json": {"task_lists": [{"tasks": []}]}, "headers": AUTH},
        422,
        "EmptyTransaction",
        ("no tasks",),
        id="task-list-without-tasks",
    ),
    pytest.param(
        {"json": {"task_lists": [{"tasks": [{"kind": "Fly", "parameters": {}}]}]}, "headers": AUTH},
        422,
        "UnknownTaskKind",
        ("unknown task kind", "Fly", "LoomoDrive"),
        id="unknown-task-kind",
    ),
    pytest.param(
        {"json": {"task_lists": TALK * 17}, "headers": AUTH},
        422,
        "InvalidArgument",
        ("16 task lists",),
        id="17-task-lists",
    ),
    pytest.param(
        {"json": {"label": "x" * 201, "task_lists": TALK}, "headers": AUTH},
        422,
        "InvalidArgument",
        ("label", "200"),
        id="label-too-long",
    ),
    pytest.param(
        {"json": {"task_lists": TALK, "attributes": {"fastest": "yes"}}, "headers": AUTH},
        422,
        "InvalidArgument",
        ("unknown attribute", "fastest"),
        id="unknown-attribute",
    ),
    pytest.param(
        {"json": {"task_lists": TALK, "state": "finished"}, "headers": AUTH},
        422,
        "ValidationError",
        ("state", "extra"),
        id="server-field-state",
    ),
    pytest.param(
        {"json": {"id": "no spaces allowed", "task_lists": TALK}, "headers": AUTH},
        422,
        "InvalidArgument",
        ("invalid transaction id",),
        id="bad-id",
    ),
    pytest.param(
        {
            "json": {"task_lists": [{"tasks": [{"kind": "Wait", "parameters": {"seconds": -1}}]}]},
            "headers": AUTH,
        },
        422,
        "InvalidArgument",
        ("wait", "seconds"),
        id="wait-negative",
    ),
    pytest.param(
        {
            "json": {
                "task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "x" * 20_000}}]}]
            },
            "headers": AUTH,
        },
        422,
        "InvalidArgument",
        ("parameters over",),
        id="parameters-too-large",
    ),
    pytest.param(
        {
            "json": {"task_lists": [{"tasks": [{"kind": "EmergencyStop"}, {"kind": "LoomoTalk"}]}]},
            "headers": AUTH,
        },
        422,
        "InvalidArgument",
        ("EmergencyStop", "only task"),
        id="estop-with-company",
    ),
]


@pytest.mark.parametrize(("request_kwargs", "status", "kind", "words"), BAD_TRANSACTIONS)
async def test_a_bad_transaction_is_refused_with_a_json_error_and_changes_nothing(
    plane, client, request_kwargs, status, kind, words
):
    response = await refused_and_nothing_changed(plane, client, "POST", "/transactions", **request_kwargs)
    assert_error(response, status, kind, *words)


async def test_a_validation_error_lists_every_problem_in_details(plane, client):
    body = {"priority": "high", "label": 5, "task_lists": "none", "colour": "red"}
    response = await refused_and_nothing_changed(
        plane, client, "POST", "/transactions", json=body, headers=AUTH
    )
    error = assert_error(response, 422, "ValidationError")
    locations = {tuple(item["loc"]) for item in error["details"]}
    assert {("body", "priority"), ("body", "label"), ("body", "task_lists"), ("body", "colour")} <= locations
    assert error["field"] == ".".join(error["details"][0]["loc"])
    assert all("input" not in item for item in error["details"])  # the request is not echoed back


BAD_TRIGGERS = [
    pytest.param(
        {"event_type": "NoSuchEvent", "transaction": {"task_lists": TALK}},
        "UnknownEventType",
        ("NoSuchEvent", "PersonFall"),
        id="unknown-event-type",
    ),
    pytest.param(
        {"event_type": "a..b", "transaction": {"task_lists": TALK}},
        "UnknownEventType",
        ("a..b",),
        id="invalid-pattern",
    ),
    pytest.param({"event_type": "PersonFall"}, "InvalidArgument", ("transaction",), id="no-transaction"),
    pytest.param(
        {"event_type": "PersonFall", "transaction": {"task_lists": [{"tasks": [{"kind": "Fly"}]}]}},
        "UnknownTaskKind",
        ("Fly",),
        id="unknown-task-kind",
    ),
    pytest.param(
        {"event_type": "PersonFall", "transaction": {"priority": 500, "task_lists": TALK}},
        "InvalidPriority",
        ("priority", "500"),
        id="template-priority-500",
    ),
    pytest.param(
        {"event_type": "PersonFall", "filter": {"a": {"b": 1}}, "transaction": {"task_lists": TALK}},
        "InvalidTemplate",
        ("filter",),
        id="bad-filter",
    ),
    pytest.param(
        {"event_type": "PersonFall", "mode": "repeat", "remaining": 0, "transaction": {"task_lists": TALK}},
        "InvalidArgument",
        ("remaining",),
        id="repeat-zero",
    ),
    pytest.param(
        {"event_type": "PersonFall", "mode": "sometimes", "transaction": {"task_lists": TALK}},
        "ValidationError",
        ("mode",),
        id="unknown-mode",
    ),
    pytest.param(
        {"event_type": "PersonFall", "label": "y" * 201, "transaction": {"task_lists": TALK}},
        "InvalidArgument",
        ("label",),
        id="label-too-long",
    ),
    pytest.param(
        {"event_type": "PersonFall", "fired": 3, "transaction": {"task_lists": TALK}},
        "ValidationError",
        ("fired",),
        id="server-field-fired",
    ),
]


BAD_TRIGGERS += [
    pytest.param(
        {
            "event_type": "PersonFall",
            "transaction": {"task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": text}}]}]},
        },
        "InvalidTemplate",
        ("$event.",),
        id=f"malformed-reference-{name}",
    )
    for name, text in (("empty-path", "$event."), ("empty-segment", "$event.a..b"))
]


@pytest.mark.parametrize(("body", "kind", "words"), BAD_TRIGGERS)
async def test_a_bad_trigger_is_refused_and_changes_nothing(plane, client, body, kind, words):
    response = await refused_and_nothing_changed(plane, client, "POST", "/triggers", json=body, headers=AUTH)
    assert_error(response, 422, kind, *words)


#: (method, path, body, expected "field" once "body." is stripped)
FIELD_CASES = [
    pytest.param("/transactions", {"priority": "high", "task_lists": TALK}, "priority", id="priority-type"),
    pytest.param("/transactions", {"task_lists": []}, "task_lists", id="empty-task-lists"),
    pytest.param("/transactions", {"label": "x" * 201, "task_lists": TALK}, "label", id="label"),
    pytest.param(
        "/transactions",
        {"task_lists": [{"tasks": [{"kind": "Fly"}]}]},
        "task_lists.0.tasks.0",
        id="unknown-task-kind",
    ),
    pytest.param(
        "/transactions",
        {"priority": 101, "task_lists": TALK},
        "priority",
        id="priority-101",
    ),
    pytest.param(
        "/transactions",
        {"task_lists": TALK * 17},
        "task_lists",
        id="17-task-lists",
    ),
    pytest.param(
        "/transactions",
        {"id": "bad id", "task_lists": TALK},
        "id",
        id="bad-id",
    ),
    pytest.param(
        "/triggers",
        {"event_type": "NoSuchEvent", "transaction": {"task_lists": TALK}},
        "event_type",
        id="trigger-event-type",
    ),
    pytest.param(
        "/triggers",
        {"event_type": "PersonFall", "transaction": {"task_lists": [{"tasks": [{"kind": "Fly"}]}]}},
        "transaction.task_lists.0.tasks.0",
        id="trigger-template-task",
    ),
    pytest.param(
        "/triggers",
        {"event_type": "PersonFall", "transaction": {"priority": 500, "task_lists": TALK}},
        "transaction.priority",
        id="trigger-template-priority",
    ),
    pytest.param(
        "/transactions",
        {"task_lists": [{"tasks": [{"kind": "Wait", "parameters": {"seconds": -1}}]}]},
        "task_lists.0.tasks.0.parameters.seconds",
        id="wait-seconds",
    ),
    pytest.param(
        "/triggers",
        {"event_type": "PersonFall", "mode": "repeat", "remaining": 0, "transaction": {"task_lists": TALK}},
        "remaining",
        id="trigger-remaining",
    ),
]


@pytest.mark.parametrize(("path", "body", "field"), FIELD_CASES)
async def test_the_error_names_the_offending_field(client, path, body, field):
    response = await client.post(path, json=body, headers=AUTH)
    assert response.status_code == 422, response.text
    reported = (response.json()["error"]["field"] or "").removeprefix("body.")
    assert reported == field or reported.startswith(field + "."), reported


async def test_a_body_over_one_mib_is_refused_with_413(plane, client):
    too_big = {"label": "x" * (1 << 20), "task_lists": TALK}
    response = await refused_and_nothing_changed(
        plane, client, "POST", "/transactions", json=too_big, headers=AUTH
    )
    assert_error(response, 413, "BodyTooLarge", str(1 << 20))


async def test_a_streamed_body_over_one_mib_is_refused_with_413(plane, client):
    async def chunks():  # chunked transfer: no content-length to refuse on
        yield b'{"label": "'
        for _ in range(40):
            yield b"x" * 32_768
        yield b'", "task_lists": []}'

    response = await refused_and_nothing_changed(
        plane, client, "POST", "/transactions", content=chunks(), headers={**AUTH, **JSON}
    )
    assert_error(response, 413, "BodyTooLarge")


async def test_a_body_just_under_the_limit_is_read(client):
    body = json.dumps({"label": "x" * 201, "task_lists": TALK, "attributes": {}}).encode()
    padded = body[:-1] + b" " * ((1 << 20) - len(body)) + b"}"
    assert len(padded) == 1 << 20
    response = await client.post("/transactions", content=padded, headers={**AUTH, **JSON})
    assert_error(response, 422, "InvalidArgument", "label")  # parsed and validated, not refused as too large


# -- unknown ids ---------------------------------------------------------------


#: (method, path, error type, the unknown name the message must quote)
UNKNOWN = [
    ("GET", "/transactions/tx-999", "UnknownTransaction", "tx-999"),
    ("DELETE", "/transactions/tx-999", "UnknownTransaction", "tx-999"),
    ("POST", "/transactions/tx-999/abort", "UnknownTransaction", "tx-999"),
    ("GET", "/triggers/trigger-999", "UnknownTrigger", "trigger-999"),
    ("DELETE", "/triggers/trigger-999", "UnknownTrigger", "trigger-999"),
    ("GET", "/parameters/no.such.parameter", "UnknownParameter", "no.such.parameter"),
    ("PUT", "/parameters/no.such.parameter", "UnknownParameter", "no.such.parameter"),
    ("GET", "/resources/loomo-9-base", "UnknownResource", "loomo-9-base"),
    ("GET", "/resources?robot=loomo-9", "UnknownRobot", "loomo-9"),
    ("GET", "/robots/loomo-9", "UnknownRobot", "loomo-9"),
]


async def test_an_unknown_id_is_404_and_named_in_the_message(plane, client):
    for method, path, kind, name in UNKNOWN:
        kwargs: dict[str, Any] = {"headers": AUTH}
        if method == "PUT":
            kwargs["json"] = {"value": 1}
        response = await refused_and_nothing_changed(plane, client, method, path, **kwargs)
        assert_error(response, 404, kind, f"'{name}'")


async def test_an_unknown_route_or_method_is_a_json_error(client):
    assert_error(await client.get("/nothing-here"), 404, "NotFound")
    response = await client.delete("/transactions", headers=AUTH)
    assert_error(response, 405, "MethodNotAllowed")
    assert {m.strip() for m in response.headers["allow"].split(",")} == {"GET", "POST"}


async def test_bad_query_parameters_are_refused(plane, client):
    for path, word in (
        ("/transactions?state=bogus", "state"),
        ("/transactions?limit=0", "limit"),
        ("/transactions?limit=10001", "limit"),
        ("/resources?robot=" + "r" * 65, "robot"),
    ):
        response = await refused_and_nothing_changed(plane, client, "GET", path)
        assert_error(response, 422, "ValidationError", word)


# -- parameters ----------------------------------------------------------------


async def test_an_invalid_parameter_value_is_refused_and_the_old_value_kept(plane, client):
    before = (await client.get("/parameters/heartbeat.timeout")).json()
    for value in ("soon", -1, None, [1]):
        response = await refused_and_nothing_changed(
            plane, client, "PUT", "/parameters/heartbeat.timeout", json={"value": value}, headers=AUTH
        )
        assert_error(response, 422, "InvalidParameterValue", "heartbeat.timeout")
    response = await refused_and_nothing_changed(
        plane, client, "PUT", "/parameters/heartbeat.timeout", json={}, headers=AUTH
    )
    assert_error(response, 422, "ValidationError", "value")
    assert (await client.get("/parameters/heartbeat.timeout")).json() == before


async def test_a_valid_parameter_change_is_applied_and_published(plane, client):
    watch = Watch(plane, "parameter.changed")
    try:
        response = await client.put("/parameters/heartbeat.timeout", json={"value": 0.5}, headers=AUTH)
        assert response.status_code == 200, response.text
        assert response.json() == {"name": "heartbeat.timeout", "value": 0.5}
        assert (await client.get("/parameters")).json()["heartbeat.timeout"] == 0.5
        changed = await eventually(watch.drain)
        assert changed[0].payload["name"] == "heartbeat.timeout" and changed[0].payload["value"] == 0.5
    finally:
        watch.close()


# -- state conflicts -----------------------------------------------------------------------------------


async def test_remove_running_and_abort_queued_are_409_and_change_nothing(plane, client, thrift_loomo):
    await thrift_loomo("loomo-1")
    running = (
        await client.post("/transactions", json={"priority": 50, "task_lists": LONG_DRIVE}, headers=AUTH)
    ).json()
    await eventually(lambda: _state(client, running["id"], "running"))
    queued = (
        await client.post("/transactions", json={"priority": 1, "task_lists": LONG_DRIVE}, headers=AUTH)
    ).json()
    await asyncio.sleep(0.1)  # a few ticks: it cannot take over from priority 50
    assert (await client.get(f"/transactions/{queued['id']}")).json()["state"] == "queued"

    error = assert_error(
        await refused_and_nothing_changed(
            plane, client, "DELETE", f"/transactions/{running['id']}", headers=AUTH
        ),
        409,
        "InvalidTransition",
        "remove",
        running["id"],
        "running",
    )
    assert error["details"] == []
    assert_error(
        await refused_and_nothing_changed(
            plane, client, "POST", f"/transactions/{queued['id']}/abort", headers=AUTH
        ),
        409,
        "InvalidTransition",
        "abort",
        queued["id"],
        "queued",
    )
    resources = {r["id"]: r for r in (await client.get("/resources")).json()}
    assert resources["loomo-1-base"]["holders"] == [running["id"]]

    # The allowed calls work: remove the queued one, abort the running one with a reason.
    removed = await client.delete(f"/transactions/{queued['id']}", headers=AUTH)
    assert removed.status_code == 200 and removed.json()["state"] == "removed"
    aborted = await client.post(
        f"/transactions/{running['id']}/abort", json={"reason": "changed my mind"}, headers=AUTH
    )
    assert aborted.status_code == 200, aborted.text
    assert aborted.json()["state"] == "aborted" and aborted.json()["reason"] == "changed my mind"
    await eventually(lambda: _holders_empty(client, "loomo-1-base"))

    # ...and ended ones refuse both calls.
    for method, path in (
        ("DELETE", f"/transactions/{queued['id']}"),
        ("POST", f"/transactions/{queued['id']}/abort"),
        ("DELETE", f"/transactions/{running['id']}"),
        ("POST", f"/transactions/{running['id']}/abort"),
    ):
        assert_error(await client.request(method, path, headers=AUTH), 409, "InvalidTransition")


async def _state(client: httpx.AsyncClient, transaction_id: str, state: str) -> bool:
    return (await client.get(f"/transactions/{transaction_id}")).json()["state"] == state


async def _holders_empty(client: httpx.AsyncClient, resource_id: str) -> bool:
    return (await client.get(f"/resources/{resource_id}")).json()["holders"] == []


async def test_a_duplicate_transaction_id_is_409(plane, client):
    first = await client.post("/transactions", json={"id": "mine", "task_lists": TALK}, headers=AUTH)
    assert first.status_code == 201, first.text
    response = await refused_and_nothing_changed(
        plane, client, "POST", "/transactions", json={"id": "mine", "task_lists": WAIT}, headers=AUTH
    )
    assert_error(response, 409, "DuplicateId", "mine")


# -- authentication ------------------------------------------------------------


def _mutating_requests(ids: dict[str, str]) -> list[tuple[str, str, dict[str, Any] | None]]:
    """Every mutating route with a body that would succeed with the token."""
    return [
        ("POST", "/transactions", {"priority": 1, "task_lists": TALK}),
        ("DELETE", f"/transactions/{ids['queued']}", None),
        ("POST", f"/transactions/{ids['queued']}/abort", {"reason": "because"}),
        ("POST", "/estop", None),
        ("POST", "/triggers", {"event_type": "PersonFall", "transaction": {"task_lists": WAIT}}),
        ("DELETE", f"/triggers/{ids['trigger']}", None),
        ("PUT", "/parameters/heartbeat.timeout", {"value": 1.5}),
        ("POST", "/events", {"type": "PersonFall", "payload": {"x_cm": 1.0, "y_cm": 2.0}}),
    ]


#: Routes that need a language model behind the gateway (tests/test_gateway_llm.py and
#: tests/test_gateway_chat.py run them with the token); here only their 401 is checked.
LANGUAGE_ROUTES = [
    ("POST", "/llm/requests", {"text": "drive to the kitchen"}),
    ("POST", "/llm/requests/{request_id}/choose", {"choice": 0}),
    ("POST", "/chat/sessions", None),
    ("DELETE", "/chat/sessions/{session_id}", None),
    ("POST", "/chat/sessions/{session_id}/messages", {"text": "hello"}),
    ("POST", "/chat/sessions/{session_id}/pick", {"choice": 1}),
]

#: The admin routes (tokens, robot credentials; tests/test_api_trust.py runs them); here only their 401.
ADMIN_ROUTES = [
    ("POST", "/admin/tokens", {"role": "viewer"}),
    ("DELETE", "/admin/tokens/{token_id}", None),
    ("POST", "/admin/robots/{robot}/credentials", None),
    ("PUT", "/admin/robots/{robot}/credentials", {"secret": "s" * 32}),
    ("DELETE", "/admin/robots/{robot}/credentials", None),
]

ROUTE_IDS = ["register", "remove", "abort", "estop", "trigger", "remove-trigger", "set-parameter", "publish"]
BAD_CREDENTIALS = {
    "missing": {},
    "wrong-token": {"Authorization": "Bearer not-the-token"},
    "bare-scheme": {"Authorization": "Bearer"},
    "empty": {"Authorization": ""},
    "wrong-scheme": {"Authorization": f"Basic {TOKEN}"},
    "token-prefix": {"Authorization": f"Bearer {TOKEN[:-1]}"},
    "token-suffix": {"Authorization": f"Bearer {TOKEN}x"},
    "query-string-only": {},  # the HTTP API takes the token from the header only
}


def _operations(plane) -> set[tuple[str, str]]:
    """(METHOD, path template) of every operation in the app's OpenAPI schema."""
    paths = create_app(plane, TOKEN, GatewayConfig(token=TOKEN)).openapi()["paths"]
    return {(method.upper(), path) for path, item in paths.items() for method in item}


def test_the_auth_parametrization_covers_every_mutating_route(plane):
    routes = {(method, path) for method, path in _operations(plane) if method != "GET"}
    covered = {(method, path) for method, path, _ in _mutating_requests({"queued": "X", "trigger": "Y"})}
    normalise = {
        ("DELETE", "/transactions/X"): ("DELETE", "/transactions/{transaction_id}"),
        ("POST", "/transactions/X/abort"): ("POST", "/transactions/{transaction_id}/abort"),
        ("DELETE", "/triggers/Y"): ("DELETE", "/triggers/{trigger_id}"),
        ("PUT", "/parameters/heartbeat.timeout"): ("PUT", "/parameters/{name}"),
    }
    covered |= {(method, path) for method, path, _ in [*LANGUAGE_ROUTES, *ADMIN_ROUTES]}
    assert {normalise.get(item, item) for item in covered} == routes


@pytest.mark.parametrize(
    ("method", "path", "body"),
    [*LANGUAGE_ROUTES, *ADMIN_ROUTES],
    ids=[p for _, p, _ in [*LANGUAGE_ROUTES, *ADMIN_ROUTES]],
)
async def test_a_language_route_without_the_token_is_401(plane, client, method, path, body):
    url = path.replace("{request_id}", "request-1").replace("{session_id}", "chat-1")
    url = url.replace("{token_id}", "environment").replace("{robot}", "loomo-1")
    for headers in ({}, {"Authorization": "Bearer not-the-token"}):
        response = await refused_and_nothing_changed(plane, client, method, url, json=body, headers=headers)
        assert_error(response, 401, "Unauthorized", "token")


@pytest.fixture
async def existing(client) -> dict[str, str]:
    """A queued transaction (no robots: it stays queued) and a trigger the requests could touch."""
    tx = await client.post("/transactions", json={"priority": 1, "task_lists": TALK}, headers=AUTH)
    trigger = await client.post(
        "/triggers", json={"event_type": "Topic", "transaction": {"task_lists": WAIT}}, headers=AUTH
    )
    assert tx.status_code == trigger.status_code == 201
    return {"queued": tx.json()["id"], "trigger": trigger.json()["id"]}


@pytest.mark.parametrize("route", range(len(ROUTE_IDS)), ids=ROUTE_IDS)
async def test_a_mutating_call_without_the_token_is_401_and_changes_nothing(plane, client, existing, route):
    method, path, body = _mutating_requests(existing)[route]
    for credentials, headers in BAD_CREDENTIALS.items():
        url = f"{path}?token={TOKEN}" if credentials == "query-string-only" else path
        kwargs: dict[str, Any] = {"headers": headers}
        if body is not None:
            kwargs["json"] = body
        response = await refused_and_nothing_changed(plane, client, method, url, **kwargs)
        assert_error(response, 401, "Unauthorized", "token")
        assert response.headers["www-authenticate"] == "Bearer", credentials
    # Authentication comes before validation: an anonymous caller learns nothing about the body.
    response = await refused_and_nothing_changed(plane, client, method, path, json={"bogus": [1, 2]})
    assert_error(response, 401, "Unauthorized")


@pytest.mark.parametrize(
    "route",
    [i for i, name in enumerate(ROUTE_IDS) if name != "abort"],
    ids=[name for name in ROUTE_IDS if name != "abort"],
)
async def test_a_mutating_call_with_the_token_succeeds(client, existing, route):
    """(Aborting needs a running transaction: the 409 test aborts one with the token.)"""
    method, path, body = _mutating_requests(existing)[route]
    response = await client.request(method, path, json=body, headers=AUTH)
    assert response.status_code in (200, 201, 202), response.text


async def test_the_bearer_scheme_is_case_insensitive_and_optional(client):
    for header in (f"Bearer {TOKEN}", f"bearer {TOKEN}", f"BEARER  {TOKEN}", TOKEN):
        response = await client.post(
            "/events", json={"type": "Topic", "payload": {}}, headers={"Authorization": header}
        )
        assert response.status_code == 202, (header, response.text)


OPEN_PATHS = [
    "/health",
    "/docs",
    "/redoc",
    "/openapi.json",
    "/transactions",
    "/transactions?state=queued&limit=5",
    "/transactions/{queued}",
    "/triggers",
    "/triggers/{trigger}",
    "/parameters",
    "/parameters/heartbeat.timeout",
    "/resources",
    "/robots",
]


async def test_reads_need_no_token(client, existing):
    for path in OPEN_PATHS:
        response = await client.get(path.format(**existing))
        assert response.status_code == 200, (path, response.text)


async def test_every_get_route_is_open(plane, client, existing, thrift_loomo):
    await thrift_loomo("loomo-1")
    values = {
        "transaction_id": existing["queued"],
        "trigger_id": existing["trigger"],
        "name": "map.locations",
        "resource_id": "loomo-1-base",
        "robot": "loomo-1",
    }
    # the language routes answer 503 without a language model; test_gateway_llm/chat.py cover them
    paths = [
        path
        for method, path in _operations(plane)
        if method == "GET" and not path.startswith(("/llm", "/chat/", "/admin/"))
    ]
    assert len(paths) >= 10
    for path in paths:
        response = await client.get(path.format(**values))
        assert response.status_code == 200, (path, response.text)


async def test_the_openapi_schema_documents_the_error_body(client):
    schema = (await client.get("/openapi.json")).json()
    assert "ErrorBody" in schema["components"]["schemas"]
    post = schema["paths"]["/transactions"]["post"]
    assert {"401", "404", "409", "413", "422"} <= set(post["responses"])


# -- publishing ----------------------------------------------------------------


async def test_publishing_a_system_topic_is_422(plane, client):
    for event_type in (
        "transaction.finished",
        "resource.offline",
        "trigger.fired",
        "robot.loomo-1.task.result",
    ):
        response = await refused_and_nothing_changed(
            plane, client, "POST", "/events", json={"type": event_type, "payload": {}}, headers=AUTH
        )
        error = assert_error(response, 422, "UnknownEventType", event_type, "PersonFall")
        assert error["field"] == "type"


@pytest.mark.parametrize(
    ("body", "kind", "word"),
    [
        pytest.param(
            {"type": "NoSuchEvent", "payload": {}}, "UnknownEventType", "NoSuchEvent", id="unknown-type"
        ),
        pytest.param({"type": "a..b", "payload": {}}, "UnknownEventType", "a..b", id="invalid-topic"),
        pytest.param({"payload": {}}, "ValidationError", "type", id="no-type"),
        pytest.param(
            {"type": "PersonFall", "payload": [1, 2]}, "ValidationError", "payload", id="array-payload"
        ),
        pytest.param(
            {"type": "PersonFall", "payload": {}, "seq": 7}, "ValidationError", "seq", id="server-field"
        ),
        pytest.param(
            {"type": "PersonFall", "payload": {"blob": "z" * 70_000}},
            "InvalidArgument",
            "payload",
            id="too-big",
        ),
    ],
)
async def test_a_bad_event_is_refused(plane, client, body, kind, word):
    response = await refused_and_nothing_changed(plane, client, "POST", "/events", json=body, headers=AUTH)
    assert_error(response, 422, kind, word)


async def test_a_valid_publish_is_202_and_fires_a_trigger(plane, client):
    template = {
        "priority": 3,
        "label": "fell-in-the-kitchen",
        "task_lists": [{"tasks": [{"kind": "Wait", "parameters": {"seconds": "$event.pause"}}]}],
    }
    trigger_body = {"event_type": "PersonFall", "filter": {"room": "kitchen"}, "transaction": template}
    registered = await client.post("/triggers", json=trigger_body, headers=AUTH)
    assert registered.status_code == 201, registered.text
    trigger = registered.json()
    assert trigger["mode"] == "once" and trigger["fired"] == 0
    watch = Watch(plane, "PersonFall")
    try:
        ignored = await client.post(
            "/events", json={"type": "PersonFall", "payload": {"room": "hall", "pause": 0.01}}, headers=AUTH
        )
        kitchen = {"room": "kitchen", "pause": 0.01}
        response = await client.post("/events", json={"type": "PersonFall", "payload": kitchen}, headers=AUTH)
        assert ignored.status_code == response.status_code == 202, response.text
        event = response.json()
        assert event["type"] == "PersonFall" and event["source"] == "api"
        assert event["payload"] == {"room": "kitchen", "pause": 0.01}
        assert event["seq"] > ignored.json()["seq"]
        assert [e.seq for e in watch.drain()] == [ignored.json()["seq"], event["seq"]]  # on the bus already
    finally:
        watch.close()

    async def fired_transactions():
        return [
            tx for tx in (await client.get("/transactions")).json() if tx["label"] == "fell-in-the-kitchen"
        ]

    (tx,) = await eventually(fired_transactions)
    assert tx["priority"] == 3
    assert tx["task_lists"][0]["tasks"][0]["parameters"] == {"seconds": 0.01}
    await eventually(lambda: _state(client, tx["id"], "finished"))
    # A once-trigger is removed after firing (the filtered-out event did not count).
    assert_error(await client.get(f"/triggers/{trigger['id']}"), 404, "UnknownTrigger", trigger["id"])
    assert len(await fired_transactions()) == 1
