"""The RPC layer over the bus (services/remote): one contract, two buses.

Each test runs on the in-process bus (server and caller on one bus) and on a real nats-server
(two connections, as two processes would have). The served services are the real ones of a
control plane; the caller holds only proxies.
"""

from __future__ import annotations

import inspect
import uuid
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

import httpx
import pytest

from txrobot.services.chat import ChatService
from txrobot.services.exceptions import (
    InvalidArgument,
    InvalidParameterValue,
    InvalidTransition,
    ServiceError,
    UnknownParameter,
    UnknownResource,
    UnknownTaskKind,
    UnknownTransaction,
    UnknownTrigger,
)
from txrobot.services.gateway import create_app
from txrobot.services.llm import LLMService
from txrobot.services.parameters import ParameterService
from txrobot.services.remote import (
    SERVICES,
    PlaneServers,
    RemoteFailure,
    RemotePlane,
    RemoteTransactions,
    RpcServer,
    ServiceUnreachable,
    TransactionsApi,
    decode_error,
    encode_error,
)
from txrobot.services.resource import ResourceService
from txrobot.services.transaction import TransactionService
from txrobot.services.trigger import TriggerService
from txrobot.shared.bus import Bus, InProcessBus, NatsBus
from txrobot.shared.models import Resource, RobotPose, Transaction, TransactionState
from txrobot.system import ControlPlane
from txrobot.twin import FakeLoomo

import _nats
from conftest import TIME_SCALE, TOKEN, eventually, fast_config

nats_server = _nats.nats_server  # the fixture, by its name


@dataclass
class Setup:
    plane: ControlPlane
    remote: RemotePlane
    client_bus: Bus


async def _flush(bus: Bus) -> None:
    """On NATS: the server has this connection's subscriptions (no-op in process)."""
    inner = getattr(bus, "inner", bus)
    if isinstance(inner, NatsBus):
        await inner.flush()


@pytest.fixture(params=[pytest.param("inprocess", id="inprocess"), pytest.param("nats", id="nats")])
async def buses(request: pytest.FixtureRequest) -> AsyncIterator[tuple[Bus, Bus]]:
    """(the serving side's bus, the caller's bus): one bus in process, two connections on NATS."""
    if request.param == "inprocess":
        bus = InProcessBus()
        yield bus, bus
        await bus.close()
        return
    url = request.getfixturevalue("nats_server")
    prefix = f"t{uuid.uuid4().hex[:12]}"
    server, client = await NatsBus.connect(url, prefix=prefix), await NatsBus.connect(url, prefix=prefix)
    try:
        yield server, client
    finally:
        await client.close()
        await server.close()


@pytest.fixture
async def setup(buses: tuple[Bus, Bus]) -> AsyncIterator[Setup]:
    server_bus, client_bus = buses
    config = fast_config()
    config.twin = False
    async with ControlPlane(config=config, bus=server_bus) as plane, PlaneServers(plane.bus, plane):
        await _flush(plane.bus)
        yield Setup(plane, RemotePlane(client_bus, timeout=5.0), client_bus)


def _talk(text: str = "hello", priority: int = 5) -> dict[str, Any]:
    return {
        "priority": priority,
        "task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": text}}]}],
    }


async def test_a_transaction_registered_through_a_proxy_is_the_services_own(setup: Setup):
    registered = await setup.remote.transactions.register(_talk())
    assert isinstance(registered, Transaction) and registered.state is TransactionState.QUEUED
    local = await setup.plane.transactions.get(registered.id)
    remote = await setup.remote.transactions.get(registered.id)
    assert remote.model_dump(mode="json") == local.model_dump(mode="json")  # as JSON: what HTTP shows
    queued = await setup.remote.transactions.list(TransactionState.QUEUED)
    assert [tx.id for tx in queued] == [registered.id]
    removed = await setup.remote.transactions.remove(registered.id)
    assert removed.state is TransactionState.REMOVED


@pytest.mark.parametrize(
    ("call", "error", "match", "context"),
    [
        pytest.param(
            lambda r: r.transactions.get("tx-404"),
            UnknownTransaction,
            "no transaction 'tx-404'",
            {"transaction": "tx-404"},
            id="unknown-transaction",
        ),
        pytest.param(
            lambda r: r.transactions.register(
                {"task_lists": [{"tasks": [{"kind": "Fly", "parameters": {}}]}]}
            ),
            UnknownTaskKind,
            "Fly",
            {},
            id="unknown-task-kind",
        ),
        pytest.param(
            lambda r: r.triggers.remove("trigger-9"), UnknownTrigger, "trigger-9", {}, id="unknown-trigger"
        ),
        pytest.param(lambda r: r.resources.get("nope"), UnknownResource, "nope", {}, id="unknown-resource"),
        pytest.param(
            lambda r: r.parameters.get("no.such"), UnknownParameter, "no.such", {}, id="unknown-parameter"
        ),
        pytest.param(
            lambda r: r.parameters.set("heartbeat.timeout", "soon"),
            InvalidParameterValue,
            "heartbeat.timeout",
            {},
            id="invalid-parameter",
        ),
    ],
)
async def test_a_service_error_crosses_as_the_same_class_with_its_context(setup, call, error, match, context):
    with pytest.raises(error, match=match) as raised:
        await call(setup.remote)
    assert type(raised.value) is error
    assert context.items() <= raised.value.context.items()
    for key, value in context.items():
        assert getattr(raised.value, key) == value


async def test_a_field_of_an_invalid_argument_crosses(setup: Setup):
    bad = _talk()
    bad["task_lists"][0]["tasks"][0]["parameters"]["text"] = ""
    with pytest.raises(InvalidArgument, match="text") as raised:
        await setup.remote.transactions.register(bad)
    with pytest.raises(InvalidArgument, match="text") as in_process:  # the same call in process
        await setup.plane.transactions.register(bad)
    local = in_process.value
    assert type(raised.value) is type(local)
    assert raised.value.message == local.message
    assert raised.value.context.get("field") == local.context.get("field")
    assert local.context.get("field") == "task_lists.0.tasks.0.parameters.text"


async def test_remove_of_a_running_transaction_is_an_invalid_transition_over_the_bus(setup: Setup):
    await setup.plane.add_robot(FakeLoomo("loomo-1", time_scale=TIME_SCALE * 100))
    tx = await setup.remote.transactions.register(_talk("a long sentence " * 20))

    async def running() -> bool:
        return (await setup.remote.transactions.get(tx.id)).state is TransactionState.RUNNING

    await eventually(running, timeout=5)
    with pytest.raises(InvalidTransition, match="remove: transaction"):
        await setup.remote.transactions.remove(tx.id)
    aborted = await setup.remote.transactions.abort(tx.id, "enough")
    assert aborted.state is TransactionState.ABORTED and aborted.reason == "enough"


async def test_triggers_parameters_and_resources_read_through_proxies(setup: Setup):
    trigger = await setup.remote.triggers.register({"event_type": "PersonFall", "transaction": _talk()})
    assert [t.id for t in await setup.remote.triggers.list()] == [trigger.id]
    assert (await setup.remote.triggers.get(trigger.id)).event_type == "PersonFall"
    assert await setup.remote.parameters.set("heartbeat.timeout", 2.5) == 2.5
    assert (await setup.remote.parameters.list())["heartbeat.timeout"] == 2.5
    await setup.plane.add_robot(FakeLoomo("loomo-1", time_scale=TIME_SCALE))
    robots = await setup.remote.resources.robots()
    assert list(robots) == ["loomo-1"]
    resources = await setup.remote.resources.list_resources("loomo-1")
    assert all(isinstance(r, Resource) for r in resources) and len(resources) == len(robots["loomo-1"])
    assert await setup.remote.resources.get(resources[0].id) == resources[0]


async def test_the_planes_reads_are_awaited_over_the_bus(setup: Setup):
    assert await setup.remote.map_locations() == await setup.plane.map_locations()
    assert await setup.remote.robot_pose("loomo-1") is None
    await setup.plane.bus.publish("robot.pose", RobotPose(robot="loomo-1", x_cm=10, y_cm=20).model_dump())

    async def pose() -> RobotPose | None:
        return await setup.remote.robot_pose("loomo-1")

    assert (await eventually(pose, timeout=5)).x_cm == 10
    assert await setup.remote.robot_unreachable("loomo-1") is None


async def test_a_service_nobody_serves_is_unavailable_after_the_timeout(buses):
    _, client_bus = buses
    proxy = RemoteTransactions(client_bus, timeout=0.2)
    with pytest.raises(ServiceUnreachable, match="the transactions service did not answer get") as raised:
        await proxy.get("tx-1")
    assert raised.value.service == "transactions" and raised.value.method == "get"


async def test_arguments_that_do_not_fit_the_method_reach_no_service(setup: Setup):
    reply = await setup.client_bus.request("rpc.transactions.get", {"args": {"transaction_id": 7}}, timeout=5)
    assert reply.payload["error"]["types"][:2] == [
        "txrobot.services.remote.exceptions.BadRemoteCall",
        "txrobot.services.exceptions.InvalidArgument",
    ]
    assert reply.payload["error"]["context"]["field"] == "transaction_id"
    for args, match in (
        ({"transaction_id": "tx-1", "extra": 1}, "unknown argument 'extra'"),
        ({}, "missing a required argument"),
    ):
        reply = await setup.client_bus.request("rpc.transactions.get", {"args": args}, timeout=5)
        assert match in reply.payload["error"]["message"]
    reply = await setup.client_bus.request("rpc.transactions.wipe", {"args": {}}, timeout=5)
    assert "serves no method 'wipe'" in reply.payload["error"]["message"]
    assert await setup.plane.transactions.list() == []


class _Broken:
    async def get(self, transaction_id: str) -> Transaction:
        raise RuntimeError("a bug")

    register = list = remove = abort = emergency_stop = get


async def test_an_unexpected_failure_of_the_method_is_a_remote_failure(buses):
    server_bus, client_bus = buses
    async with RpcServer(server_bus, "transactions", _Broken(), TransactionsApi):
        await _flush(server_bus)
        with pytest.raises(RemoteFailure, match="RuntimeError: a bug"):
            await RemoteTransactions(client_bus, timeout=5).get("tx-1")


@pytest.mark.parametrize(
    ("data", "kind", "message"),
    [
        pytest.param(
            {"types": ["x.Gone", "txrobot.services.exceptions.InvalidArgument"], "message": "m"},
            InvalidArgument,
            "m",
            id="an-unknown-class-as-its-known-base",
        ),
        pytest.param(
            {"types": ["builtins.ValueError", "builtins.Exception"], "message": "not a service error"},
            RemoteFailure,
            "not a service error",
            id="a-builtin-is-no-service-error",
        ),
        pytest.param(
            {"types": ["os.system"], "message": "m"}, RemoteFailure, "m", id="a-name-is-never-imported"
        ),
        pytest.param(["not", "an", "error"], RemoteFailure, "a malformed error answer", id="malformed"),
    ],
)
def test_an_error_answer_is_raised_as_a_service_error_the_caller_knows(data, kind, message):
    error = decode_error(data, within=ServiceError, fallback=RemoteFailure)
    assert type(error) is kind and message in error.message


def test_an_error_crosses_with_its_class_and_context():
    sent = UnknownTransaction("no transaction 'tx-1'", transaction="tx-1", at=object())
    data = encode_error(sent)
    assert data["types"][:2] == [
        "txrobot.services.exceptions.UnknownTransaction",
        "txrobot.services.exceptions.NotFound",
    ]
    error = decode_error(data, within=ServiceError, fallback=RemoteFailure)
    assert type(error) is UnknownTransaction and error.transaction == "tx-1"
    assert error.context["at"].startswith("<object")  # not JSON: as text


def test_a_server_refuses_a_target_that_lacks_a_served_method():
    with pytest.raises(TypeError, match=r"lacks .*register"):
        RpcServer(InProcessBus(), "transactions", object(), TransactionsApi)


@pytest.mark.parametrize(
    ("service", "real"),
    [
        pytest.param("transactions", TransactionService, id="transactions"),
        pytest.param("triggers", TriggerService, id="triggers"),
        pytest.param("resources", ResourceService, id="resources"),
        pytest.param("parameters", ParameterService, id="parameters"),
        pytest.param("plane", ControlPlane, id="plane"),
        pytest.param("llm", LLMService, id="llm"),
        pytest.param("chat", ChatService, id="chat"),
    ],
)
def test_each_served_protocol_is_the_real_services_signature(service: str, real: type):
    api = SERVICES[service]
    for name, method in vars(api).items():
        if name.startswith("_") or not inspect.iscoroutinefunction(method):
            continue
        ours = inspect.signature(method).parameters
        theirs = inspect.signature(getattr(real, name)).parameters
        assert [(p.name, p.kind, p.default) for p in ours.values()] == [
            (p.name, p.kind, p.default) for p in list(theirs.values())[: len(ours)]
        ], f"{real.__name__}.{name}"


async def _answers(client: httpx.AsyncClient) -> list[tuple[int, Any]]:
    """Status and error type (or what matters of the body) of a few calls, errors among them."""
    answers: list[tuple[int, Any]] = []
    for path in ("/transactions/tx-404", "/triggers/t-1", "/resources/r", "/parameters/x"):
        response = await client.get(path)
        answers.append((response.status_code, response.json()["error"]["type"]))
    bad = _talk()
    bad["priority"] = 5000
    response = await client.post("/transactions", json=bad)
    answers.append((response.status_code, response.json()["error"]["type"]))
    response = await client.get("/map")
    answers.append((response.status_code, sorted(response.json()["locations"])))
    response = await client.get("/robots")
    answers.append((response.status_code, response.json()))
    return answers


async def test_the_gateway_over_a_remote_plane_answers_as_over_the_plane_itself(setup: Setup):
    answers = []
    for plane in (setup.plane, setup.remote):
        transport = httpx.ASGITransport(app=create_app(plane, TOKEN))
        headers = {"Authorization": f"Bearer {TOKEN}"}
        async with httpx.AsyncClient(transport=transport, base_url="http://gw", headers=headers) as client:
            answers.append(await _answers(client))
    assert answers[0] == answers[1]
    assert answers[0][0] == (404, "UnknownTransaction")
    assert answers[0][4] == (422, "InvalidPriority")
