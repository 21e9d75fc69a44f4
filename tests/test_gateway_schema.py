"""Schemathesis against the gateway's own OpenAPI schema: no 5xx, and every response matches the schema.

The schema is the app's (``create_app(...).openapi()``); the requests go over loopback to the real server
(uvicorn + a started control plane with one simulated Loomo), which runs in a background thread with its
own event loop because schemathesis' parametrized tests are synchronous. Every operation is exercised
with the bearer token and without it (then mutating calls must answer a documented 401).
"""

from __future__ import annotations

import asyncio
import logging
import tempfile
import threading
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import hypothesis
import pytest
import requests
import schemathesis
from _llm_fakes import KITCHEN, ScriptedBackend
from hypothesis import HealthCheck, Phase, settings
from hypothesis.errors import FlakyStrategyDefinition
from schemathesis.checks import not_a_server_error
from schemathesis.generation.stateful import run_state_machine_as_test
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    ensure_resource_availability,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
    use_after_free,
)

from txrobot.services.gateway import Gateway, GatewayConfig, create_app
from txrobot.services.gateway._links import LINKS, Link, add_links
from txrobot.system import ControlPlane
from txrobot.twin import FakeLoomo

from conftest import TIME_SCALE, TOKEN, fast_config

AUTH = {"Authorization": f"Bearer {TOKEN}"}
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
]
#: The schema as the app publishes it (it does not depend on the plane the app serves).
SCHEMA = schemathesis.openapi.from_dict(create_app(None, TOKEN, GatewayConfig(token=TOKEN)).openapi())  # type: ignore[arg-type]
FUZZ = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
    derandomize=True,
    database=None,
)


class BackgroundGateway:
    """A control plane with one simulated Loomo and the real gateway, on a loop in their own thread."""

    def __init__(self, state_dir: Path) -> None:
        self.state_dir = state_dir
        self.url = ""
        self.errors: list[BaseException] = []
        self._ready = threading.Event()
        self._loop = asyncio.new_event_loop()
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._run, name="schema-gateway", daemon=True)

    def __enter__(self) -> BackgroundGateway:
        self._thread.start()
        if not self._ready.wait(15) or not self.url:
            raise RuntimeError(f"the background gateway did not start: {self.errors}")
        return self

    def __exit__(self, *exc: object) -> None:
        if self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(15)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._serve())
        except BaseException as exc:
            self.errors.append(exc)
        finally:
            self._ready.set()
            self._loop.close()

    async def _serve(self) -> None:
        self._stop = asyncio.Event()
        async with ControlPlane(config=fast_config()) as plane:
            self.plane = plane
            node = FakeLoomo("loomo-1", locations=lambda: plane.world.locations, time_scale=TIME_SCALE)
            await plane.add_robot(node)
            # a scripted language model, so the /llm and /chat routes answer (no 503s to fuzz)
            plane.add_llm(ScriptedBackend([KITCHEN], cycle=True))
            config = GatewayConfig(
                port=0, robot_port=0, token=TOKEN, state_dir=self.state_dir, llm_burst=1_000_000
            )
            async with Gateway(plane, config) as gateway:
                self.url = gateway.url
                self._ready.set()
                await self._stop.wait()


@pytest.fixture(scope="module")
def server() -> Iterator[BackgroundGateway]:
    with tempfile.TemporaryDirectory() as state_dir, BackgroundGateway(Path(state_dir)) as background:
        yield background
    assert not background.errors, background.errors


@pytest.fixture(scope="module")
def session() -> Iterator[requests.Session]:
    with requests.Session() as http:
        yield http


@pytest.fixture(autouse=True)
def _no_unexpected_errors(caplog) -> Iterator[None]:
    """The server logs every unhandled exception (500s and websocket crashes alike)."""
    caplog.set_level(logging.ERROR, logger="txrobot")
    yield
    unexpected = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert not unexpected, [r.getMessage() for r in unexpected]


@SCHEMA.parametrize()
@FUZZ
def test_authorized_calls_conform_to_the_schema(case, server, session):
    response = case.call_and_validate(
        base_url=server.url, session=session, headers=AUTH, checks=CHECKS, timeout=10
    )
    assert response.status_code != 401, response.text


@SCHEMA.parametrize()
@settings(FUZZ, max_examples=15)
def test_unauthorized_calls_conform_to_the_schema(case, server, session):
    response = case.call_and_validate(base_url=server.url, session=session, checks=CHECKS, timeout=10)
    if case.operation.method.upper() == "GET":
        return
    assert not 200 <= response.status_code < 300, "a mutating call succeeded without the token"
    read_only = case.method.upper() in ("GET", "HEAD", "OPTIONS")
    if read_only and case.method.upper() != case.operation.method.upper():
        assert response.status_code == 405, response.text  # the coverage phase tries other methods
    else:
        # The token is checked before the body is read (TokenGate), so every other call is a 401.
        assert response.status_code == 401, response.text


def test_a_body_that_is_not_utf8_gets_a_documented_error(server, session):
    response = session.post(
        f"{server.url}/transactions",
        data=b'{"label": "\xc3\x28", "task_lists": []}',
        headers={**AUTH, "content-type": "application/json"},
        timeout=10,
    )
    documented = SCHEMA["/transactions"]["POST"].definition.raw["responses"]
    assert str(response.status_code) in documented, response.text
    assert response.status_code == 422
    assert response.json()["error"]["type"] == "ValidationError"
    assert response.json()["error"]["field"] == "body"


def test_a_405_lists_every_allowed_method(server, session):
    for path, allowed in (("/transactions", {"GET", "POST"}), ("/triggers/trigger-1", {"GET", "DELETE"})):
        response = session.request("PATCH", f"{server.url}{path}", headers=AUTH, timeout=10)
        assert response.status_code == 405
        assert {m.strip() for m in response.headers["allow"].split(",")} == allowed, response.headers["allow"]


def test_the_schema_covers_every_operation():
    operations = {
        (op.method.upper(), op.path) for op in (result.ok() for result in SCHEMA.get_all_operations())
    }
    assert {
        ("GET", "/health"),
        ("GET", "/transactions"),
        ("POST", "/transactions"),
        ("GET", "/transactions/{transaction_id}"),
        ("DELETE", "/transactions/{transaction_id}"),
        ("POST", "/transactions/{transaction_id}/abort"),
        ("POST", "/estop"),
        ("GET", "/triggers"),
        ("POST", "/triggers"),
        ("GET", "/triggers/{trigger_id}"),
        ("DELETE", "/triggers/{trigger_id}"),
        ("GET", "/parameters"),
        ("GET", "/parameters/{name}"),
        ("PUT", "/parameters/{name}"),
        ("GET", "/events"),
        ("POST", "/events"),
        ("GET", "/resources"),
        ("GET", "/resources/{resource_id}"),
        ("GET", "/robots"),
        ("GET", "/robots/{robot}"),
        ("GET", "/llm"),
        ("GET", "/llm/requests"),
        ("POST", "/llm/requests"),
        ("GET", "/llm/requests/{request_id}"),
        ("POST", "/llm/requests/{request_id}/choose"),
        ("POST", "/chat/sessions"),
        ("GET", "/chat/sessions/{session_id}"),
        ("DELETE", "/chat/sessions/{session_id}"),
        ("POST", "/chat/sessions/{session_id}/messages"),
        ("POST", "/chat/sessions/{session_id}/pick"),
        ("GET", "/map"),
        ("GET", "/whoami"),
        ("GET", "/admin/tokens"),
        ("POST", "/admin/tokens"),
        ("DELETE", "/admin/tokens/{token_id}"),
        ("GET", "/admin/robots/credentials"),
        ("POST", "/admin/robots/{robot}/credentials"),
        ("PUT", "/admin/robots/{robot}/credentials"),
        ("DELETE", "/admin/robots/{robot}/credentials"),
    } == operations


# --- stateful: sequences of calls that follow the schema's links (services/gateway/_links.py) ------

#: Checks of a whole sequence besides the per-response ones: a created resource can be read, and a
#: deleted one is gone.
STATEFUL_CHECKS = [*CHECKS, use_after_free, ensure_resource_availability]
#: Scenarios of up to 8 calls each; about 10 s on two shared cores.
SCENARIOS = 80
STATEFUL = settings(
    max_examples=SCENARIOS,
    stateful_step_count=8,
    deadline=None,
    phases=[Phase.generate],
    suppress_health_check=list(HealthCheck),
    derandomize=False,  # each round has its own seed (below), so runs are still repeatable
    database=None,
)


def test_the_published_schema_has_a_link_for_each_entry_of_the_table():
    paths = SCHEMA.raw_schema["paths"]
    operation_ids = {
        f"{method.upper()} {path}": operation["operationId"]
        for path, item in paths.items()
        for method, operation in item.items()
    }
    published = {
        (f"{method.upper()} {path}", status, name, link["operationId"])
        for path, item in paths.items()
        for method, operation in item.items()
        for status, response in operation["responses"].items()
        for name, link in response.get("links", {}).items()
    }
    assert published == {(link.source, link.status, link.name, operation_ids[link.target]) for link in LINKS}
    get_transaction = operation_ids["GET /transactions/{transaction_id}"]
    assert ("POST /transactions", "201", "GetTransaction", get_transaction) in published


@pytest.mark.parametrize(
    ("link", "match"),
    [
        pytest.param(Link("X", "GET /nowhere", "200", "GET /health"), "does not have", id="unknown-source"),
        pytest.param(Link("X", "GET /health", "200", "GET /nowhere"), "does not have", id="unknown-target"),
        pytest.param(
            Link("X", "GET /health", "418", "GET /health"), "not documented", id="undocumented-status"
        ),
    ],
)
def test_a_link_to_an_operation_or_answer_the_schema_lacks_is_refused(link, match):
    schema = create_app(None, TOKEN, GatewayConfig(token=TOKEN)).openapi()  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=match):
        add_links(schema, (link,))


def test_two_links_of_one_answer_with_one_name_are_refused():
    schema = create_app(None, TOKEN, GatewayConfig(token=TOKEN)).openapi()  # type: ignore[arg-type]
    link = Link("Again", "POST /transactions", "201", "GET /transactions/{transaction_id}")
    with pytest.raises(ValueError, match="named 'Again'"):
        add_links(schema, (link, link))


def test_linked_call_sequences_cause_no_server_error_and_conform_to_the_schema(server, session):
    call = {"base_url": server.url, "session": session, "headers": AUTH, "timeout": 10}
    failures: list[BaseException] = []
    answers: Counter[tuple[str, int]] = Counter()
    scenarios = 0

    class LinkedCalls(SCHEMA.as_state_machine()):  # type: ignore[misc]
        def get_call_kwargs(self, case):
            return call

        def validate_response(self, response, case, additional_checks=None, **kwargs):
            answers[case.operation.label, response.status_code] += 1
            try:
                case.validate_response(
                    response, checks=STATEFUL_CHECKS, transport_kwargs=kwargs, recorder=self.recorder
                )
            except BaseException as exc:  # kept: a later replay of this scenario may not reproduce it
                failures.append(exc)
                raise

        def teardown(self):
            nonlocal scenarios
            scenarios += 1
            super().teardown()

    for round_seed in range(10):
        if scenarios >= SCENARIOS:
            break
        machine = hypothesis.seed(round_seed)(type("LinkedCalls", (LinkedCalls,), {}))
        try:
            run_state_machine_as_test(
                machine, settings=settings(STATEFUL, max_examples=SCENARIOS - scenarios)
            )
        except FlakyStrategyDefinition:
            # The server's state (a robot busy, a session closed) changed what a replayed scenario drew;
            # schemathesis' own runner goes on in a fresh round the same way.
            continue
    assert not failures, failures
    assert scenarios >= SCENARIOS // 2, (scenarios, answers)
    # the links were followed: ids from one answer reached the operations that take them (the chat
    # sessions' links are drawn less often: a run may not reach one, so only transactions are required)
    followed = "GET /transactions/{transaction_id}"
    assert answers[followed, 200], (followed, answers)
