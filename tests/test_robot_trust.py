"""The robot port's trust boundary (issue 15), over real loopback Thrift connections.

A second robot node (``ExternalNode``: a hand-written RobotNode server and its own RobotGateway
connection) tries what a compromised or buggy node could: end another robot's task, speak without
a secret, send NaN poses or lone surrogates. Every refusal is a ``ProtocolError`` and changes nothing.
"""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import stat
import subprocess
from pathlib import Path
from typing import Any

import httpx
import pytest

from txrobot.idl import txrobot_thrift as _t
from txrobot.services.exceptions import InvalidArgument, UnknownRobot
from txrobot.services.robots import RobotCredentials
from txrobot.shared._thrift import (
    CONNECTION_ERRORS,
    ThriftClient,
    ThriftServer,
    client_tls_context,
    server_tls_context,
)
from txrobot.shared.models import ResourceState, TransactionState, model_to_thrift
from txrobot.shared.robot.thrift_link import ThriftLink
from txrobot.system import ControlPlane
from txrobot.twin import FakeLoomo

from conftest import eventually

FAR_DRIVE = {"task_lists": [{"tasks": [{"kind": "LoomoDrive", "parameters": {"location": "kitchen"}}]}]}


class ExternalNode:
    """A robot node written by hand: a RobotNode server that records its calls, and one gateway connection."""

    def __init__(self, robot: str, gateway_port: int, *, tls: Any = None, answer: str | None = None) -> None:
        self.robot = robot
        self.answer = answer or robot
        self.calls: list[tuple[Any, ...]] = []
        self.server = ThriftServer(_t.RobotNode, self, "127.0.0.1", 0)
        self.gateway = ThriftClient(_t.RobotGateway, "127.0.0.1", gateway_port, timeout=5.0, tls=tls)

    async def ping(self) -> str:
        return self.answer

    async def startTask(self, run_id: str, task: Any, leases: list[Any]) -> Any:
        self.calls.append(("startTask", run_id))
        return _t.StartReply(accepted=True, reason="")

    async def cancelTask(self, run_id: str) -> None:
        self.calls.append(("cancelTask", run_id))

    async def leaseChanged(self, lease: Any) -> None:
        self.calls.append(("leaseChanged", lease.resource_id, lease.epoch))

    def resources(self) -> list[Any]:
        return [model_to_thrift(r) for r in FakeLoomo(self.robot).resources()]

    async def register(self, secret: str, *, port: int | None = None) -> list[Any]:
        """Serve RobotNode, then registerRobot (``port``: advertise another callback port)."""
        own = await self.server.start()
        callback = own if port is None else port
        return await self.gateway.call(
            "registerRobot", self.robot, self.resources(), "127.0.0.1", callback, secret
        )

    async def call(self, method: str, *args: Any) -> Any:
        return await self.gateway.call(method, *args)

    async def close(self) -> None:
        self.gateway.close()
        await self.server.stop()


@pytest.fixture
async def external(plane: ControlPlane, gateway):
    """``await external("ext-1")``: a registered ExternalNode with a valid secret."""
    nodes: list[ExternalNode] = []

    async def make(robot: str, *, register: bool = True, **kwargs: Any) -> ExternalNode:
        node = ExternalNode(robot, plane.bridge.port, **kwargs)
        nodes.append(node)
        if register:
            await node.register(plane.credentials.issue(robot))
        return node

    yield make
    for node in nodes:
        await node.close()


async def state_of(plane: ControlPlane) -> tuple[Any, ...]:
    """What a refused call must not change: resources (but heartbeat times), leases, transactions."""
    resources, leases = await plane.resources.snapshot()
    return (
        sorted((r.id, r.state, tuple(r.holders), r.epoch) for r in resources),
        sorted((lease.resource_id, lease.holder, lease.epoch) for lease in leases),
        [(tx.id, tx.state, tx.reason) for tx in await plane.transactions.list()],
        plane.resources.unreachable("loomo-1"),
    )


async def running_drive(plane: ControlPlane, thrift_loomo) -> tuple[str, str]:
    """loomo-1 (over Thrift) driving for a few seconds: (transaction id, run id)."""
    await thrift_loomo("loomo-1", time_scale=1.0)
    started = plane.bus.subscribe("task.started")
    tx = await plane.transactions.register(FAR_DRIVE)
    event = await started.get(timeout=3)
    assert (await plane.transactions.get(tx.id)).state is TransactionState.RUNNING
    return tx.id, event.payload["run_id"]


def result(run_id: str, status: int = _t.TaskStatus.FAILED, output: str = "{}") -> Any:
    return _t.TaskResult(run_id=run_id, status=status, reason="", output_json=output)


async def refused(node: ExternalNode, method: str, *args: Any) -> str:
    """The ProtocolError kind a call is refused with (fails if it is accepted)."""
    with pytest.raises(_t.ProtocolError) as caught:
        await node.call(method, *args)
    return caught.value.kind


# -- 1. one robot's connection cannot touch another robot's tasks ---------------------------------


async def test_a_robot_cannot_end_another_robots_task(plane, thrift_loomo, external):
    """Regression (issue 15.1): reportResult("ext-1", <a run of loomo-1>, FAILED) from robot ext-1's
    connection aborted loomo-1's drive."""
    tx_id, run_id = await running_drive(plane, thrift_loomo)
    ext = await external("ext-1")
    results = plane.bus.subscribe("robot.*.task.result")
    before = await state_of(plane)
    assert await refused(ext, "reportResult", "ext-1", result(run_id)) == "UnknownRun"
    assert await refused(ext, "reportResult", "loomo-1", result(run_id)) == "Forbidden"
    assert await refused(ext, "reportProgress", "ext-1", run_id, 0.5, "") == "UnknownRun"
    await asyncio.sleep(0.1)
    assert results.qsize() == 0
    assert await state_of(plane) == before
    assert (await plane.transactions.get(tx_id)).state is TransactionState.RUNNING


FORBIDDEN_CALLS = [
    pytest.param("heartbeat", ("loomo-1",), id="heartbeat"),
    pytest.param("unregisterRobot", ("loomo-1",), id="unregisterRobot"),
    pytest.param("reportProgress", ("loomo-1", "tx-1/0/0", 0.5, "x"), id="reportProgress"),
    pytest.param(
        "publishEvent", ("loomo-1", _t.Event(type="PersonDetected", payload_json="{}")), id="publishEvent"
    ),
    pytest.param("publishPose", (_t.RobotPose(robot="loomo-1", x_cm=1.0, y_cm=2.0),), id="publishPose"),
    pytest.param("authenticate", ("loomo-1", "x" * 43), id="authenticate"),
]


@pytest.mark.parametrize(("method", "args"), FORBIDDEN_CALLS)
async def test_a_connection_cannot_speak_for_another_robot(plane, thrift_loomo, external, method, args):
    """Regression (issue 15.1/15.2): any robot connection could beat, report and pose for any robot."""
    await thrift_loomo("loomo-1")
    ext = await external("ext-1")
    events = plane.bus.subscribe("**")
    before = await state_of(plane)
    assert await refused(ext, method, *args) in ("Forbidden", "Unauthenticated")
    assert await state_of(plane) == before
    assert not [e for e in _drain(events) if e.source in ("ext-1", "loomo-1")]


def _drain(subscription) -> list[Any]:
    events = []
    while subscription.qsize():
        events.append(subscription.get_nowait())
    return events


# -- 2. authentication -----------------------------------------------------------------------------


UNAUTHENTICATED_CALLS = [
    pytest.param("heartbeat", ("loomo-1",), id="heartbeat"),
    pytest.param("reportResult", ("loomo-1", result("tx-1/0/0")), id="reportResult"),
    pytest.param("publishPose", (_t.RobotPose(robot="loomo-1"),), id="publishPose"),
    pytest.param("unregisterRobot", ("loomo-1",), id="unregisterRobot"),
]


@pytest.mark.parametrize(("method", "args"), UNAUTHENTICATED_CALLS)
async def test_a_connection_without_a_secret_is_refused(plane, thrift_loomo, external, method, args):
    """Regression (issue 15.2): the Thrift port had no authentication at all."""
    await thrift_loomo("loomo-1")
    stranger = await external("stranger", register=False)
    before = await state_of(plane)
    assert await refused(stranger, method, *args) == "Unauthenticated"
    assert await state_of(plane) == before


@pytest.mark.parametrize(
    "secret",
    [
        pytest.param("", id="empty"),
        pytest.param("wrong-secret-0123456789", id="wrong"),
        pytest.param("é" * 20, id="text"),
    ],
)
async def test_registering_with_a_wrong_secret_is_refused_and_changes_nothing(plane, external, secret):
    plane.credentials.issue("ext-1")
    ext = await external("ext-1", register=False)
    with pytest.raises(_t.ProtocolError, match="Unauthenticated"):
        await ext.register(secret)
    assert "ext-1" not in await plane.resources.robots()
    assert await refused(ext, "heartbeat", "ext-1") == "Unauthenticated"


async def test_one_connection_speaks_for_one_robot(plane, external):
    ext = await external("ext-1")
    other_secret = plane.credentials.issue("ext-2")
    assert await refused(ext, "authenticate", "ext-2", other_secret) == "Forbidden"
    with pytest.raises(_t.ProtocolError, match="Forbidden"):
        await ext.call("registerRobot", "ext-2", ext.resources(), "127.0.0.1", ext.server.port, other_secret)
    assert "ext-2" not in await plane.resources.robots()


async def test_a_reconnected_node_authenticates_its_new_connection(plane, thrift_loomo):
    link = await thrift_loomo("loomo-1")
    link.uplink._client.close()  # the next call opens a new connection, which must authenticate first
    await link.uplink.heartbeat("loomo-1")
    assert (await plane.resources.get("loomo-1-base")).state is ResourceState.ONLINE


async def test_a_revoked_robot_cannot_register_again(plane, external):
    ext = await external("ext-1")
    plane.credentials.revoke("ext-1")
    with pytest.raises(_t.ProtocolError, match="Unauthenticated"):
        await ext.call("authenticate", "ext-1", "anything-at-all-0123")
    fresh = await external("ext-1", register=False)
    with pytest.raises(_t.ProtocolError, match="Unauthenticated"):
        await fresh.register("")


async def test_authentication_may_be_turned_off_only_on_loopback():
    async with ControlPlane() as plane:
        with pytest.raises(ValueError, match="loopback"):
            await plane.serve_robots("0.0.0.0", 0, authenticate=False)


# -- the credential store ---------------------------------------------------------------------------


def test_credentials_persist_hashed_in_a_private_file(tmp_path):
    store = RobotCredentials.from_environment(tmp_path, environ={})
    secret = store.issue("loomo-1")
    path = tmp_path / "robot-secrets.json"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert secret not in path.read_text()
    again = RobotCredentials.from_environment(tmp_path, environ={})
    assert again.robots() == ["loomo-1"]
    assert again.verify("loomo-1", secret) and not again.verify("loomo-1", secret + "x")
    assert not again.verify("loomo-2", secret)


def test_issuing_again_replaces_the_old_secret_and_revoke_forgets_it(tmp_path):
    store = RobotCredentials(tmp_path / "s.json")
    old = store.issue("loomo-1")
    new = store.issue("loomo-1")
    assert store.verify("loomo-1", new) and not store.verify("loomo-1", old)
    store.revoke("loomo-1")
    assert store.robots() == [] and not store.verify("loomo-1", new)
    with pytest.raises(UnknownRobot):
        store.revoke("loomo-1")


def test_operators_secrets_come_from_the_file_named_by_the_environment(tmp_path):
    secrets_file = tmp_path / "secrets.json"
    secrets_file.write_text(json.dumps({"loomo-1": "operator-secret-0123456789"}))
    store = RobotCredentials.from_environment(None, environ={"TXROBOT_ROBOT_SECRETS": str(secrets_file)})
    assert store.verify("loomo-1", "operator-secret-0123456789")


@pytest.mark.parametrize(
    ("robot", "secret"),
    [
        pytest.param("loomo-1", "short", id="short-secret"),
        pytest.param("bad.id", "x" * 20, id="bad-robot-id"),
    ],
)
def test_configure_refuses_short_secrets_and_bad_ids(robot, secret):
    with pytest.raises(InvalidArgument):
        RobotCredentials().configure(robot, secret)


# -- TLS ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def certificate(tmp_path_factory) -> tuple[Path, Path]:
    """A self-signed certificate for 127.0.0.1 and localhost: (certificate, key)."""
    if shutil.which("openssl") is None:
        pytest.skip("the openssl command is not installed")
    folder = tmp_path_factory.mktemp("tls")
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=localhost",
         "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost", "-keyout", str(key), "-out", str(cert)],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    return cert, key


async def test_robot_nodes_register_and_beat_over_tls(certificate):
    cert, key = certificate
    async with ControlPlane() as plane:
        bridge = await plane.serve_robots("127.0.0.1", 0, tls=server_tls_context(cert, key))
        node = FakeLoomo("loomo-1")
        secret = plane.credentials.issue("loomo-1")
        link = ThriftLink(node, "127.0.0.1", bridge.port, secret=secret, tls=client_tls_context(cert))
        await link.start()
        try:
            await link.uplink.heartbeat("loomo-1")
            assert (await plane.resources.get("loomo-1-base")).state is ResourceState.ONLINE
            plain = ThriftClient(_t.RobotGateway, "127.0.0.1", bridge.port, timeout=2.0)
            with pytest.raises((*CONNECTION_ERRORS, TimeoutError)):
                await plain.call("heartbeat", "loomo-1")
            plain.close()
        finally:
            await link.stop()


async def test_a_node_refuses_a_gateway_whose_certificate_it_does_not_trust(certificate, tmp_path):
    cert, key = certificate
    async with ControlPlane() as plane:
        bridge = await plane.serve_robots("127.0.0.1", 0, tls=server_tls_context(cert, key))
        client = ThriftClient(
            _t.RobotGateway, "127.0.0.1", bridge.port, timeout=2.0, tls=client_tls_context()
        )
        with pytest.raises((*CONNECTION_ERRORS, TimeoutError)):
            await client.call("heartbeat", "loomo-1")
        client.close()


# -- item 5: an unreachable callback address ----------------------------------------------------------


async def _free_port() -> int:
    probe = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
    port = probe.sockets[0].getsockname()[1]
    probe.close()
    await probe.wait_closed()
    return port


async def test_an_unreachable_node_is_registered_offline_with_a_reason_until_it_answers(
    plane, gateway, external
):
    """Regression (issue 15.5): an unreachable callback address was accepted and the robot showed online;
    every task then failed "unreachable"."""
    plane.bridge.reping_interval = 0.05
    ext = await external("ext-1", register=False)
    dead = await _free_port()
    await ext.register(plane.credentials.issue("ext-1"), port=dead)
    resources = await plane.resources.list_resources("ext-1")
    assert {r.state for r in resources} == {ResourceState.OFFLINE}
    async with httpx.AsyncClient(base_url=gateway.url) as client:
        robot = (await client.get("/robots/ext-1")).json()
        assert robot["online"] is False and robot["reachable"] is False
        assert f"127.0.0.1:{dead}" in robot["reason"]
        # The node's server comes up on the advertised port: the re-ping brings the robot online.
        late = ThriftServer(_t.RobotNode, ext, "127.0.0.1", dead)
        await late.start()
        try:
            await eventually(lambda: plane.resources.unreachable("ext-1") is None, timeout=3)
            await ext.call("heartbeat", "ext-1")  # the test's timeout is 0.4 s: the node beats as nodes do
            robot = (await client.get("/robots/ext-1")).json()
            assert robot["online"] is True and robot["reachable"] is True and robot["reason"] == ""
        finally:
            await late.stop()


async def test_a_node_that_answers_as_another_robot_is_kept_offline(plane, external):
    ext = await external("ext-1", register=False, answer="ext-2")
    await ext.register(plane.credentials.issue("ext-1"))
    assert "answers as 'ext-2'" in plane.resources.unreachable("ext-1")
    assert {r.state for r in await plane.resources.list_resources("ext-1")} == {ResourceState.OFFLINE}


async def test_heartbeats_do_not_bring_an_unreachable_robot_online(plane, external):
    ext = await external("ext-1", register=False)
    await ext.register(plane.credentials.issue("ext-1"), port=await _free_port())
    await ext.call("heartbeat", "ext-1")
    assert {r.state for r in await plane.resources.list_resources("ext-1")} == {ResourceState.OFFLINE}


# -- item 6: values at the boundary ------------------------------------------------------------------


BAD_POSES = [
    pytest.param({"x_cm": float("nan")}, id="nan"),
    pytest.param({"y_cm": float("inf")}, id="inf"),
    pytest.param({"theta_deg": float("-inf")}, id="minus-inf"),
]


@pytest.mark.parametrize("values", BAD_POSES)
async def test_non_finite_poses_are_refused(plane, external, values):
    """Regression (issue 15.6): NaN and ±Infinity poses were accepted and went out on the websocket as
    invalid JSON."""
    ext = await external("ext-1")
    poses = plane.bus.subscribe("robot.pose")
    assert await refused(ext, "publishPose", _t.RobotPose(robot="ext-1", **values)) == "InvalidArgument"
    assert poses.qsize() == 0 and "ext-1" not in plane.world.poses


async def test_a_pose_is_stamped_with_the_servers_time(plane, external):
    ext = await external("ext-1")
    poses = plane.bus.subscribe("robot.pose")
    before = plane.clock.now()
    await ext.call("publishPose", _t.RobotPose(robot="ext-1", x_cm=1.0, y_cm=2.0, timestamp=-1e9))
    event = await poses.get(timeout=2)
    assert before <= event.payload["timestamp"] <= plane.clock.now()


BAD_JSON = [
    pytest.param('{"x": NaN}', id="nan"),
    pytest.param('{"x": Infinity}', id="infinity"),
    pytest.param('{"x": 1e999}', id="overflow"),
    pytest.param('{"x": "\\ud800"}', id="lone-surrogate"),
    pytest.param("[" * 50 + "]" * 50, id="not-an-object"),
    pytest.param('{"x": ' + "[" * 100 + "]" * 100 + "}", id="deep"),
    pytest.param("[" * 20_000 + "]" * 20_000, id="recursion"),
    pytest.param('{"x": "' + "y" * 70_000 + '"}', id="too-large"),
    pytest.param("{", id="truncated"),
]


@pytest.mark.parametrize("payload", BAD_JSON)
async def test_bad_event_payloads_are_refused(plane, external, payload):
    ext = await external("ext-1")
    events = plane.bus.subscribe("PersonDetected")
    event = _t.Event(type="PersonDetected", payload_json=payload)
    assert await refused(ext, "publishEvent", "ext-1", event) == "InvalidArgument"
    assert events.qsize() == 0


async def _started_run(plane: ControlPlane, ext: ExternalNode) -> tuple[str, str]:
    """A transaction on ext-1 whose task the ExternalNode accepted: (transaction id, run id)."""
    tx = await plane.transactions.register({**FAR_DRIVE, "attributes": {"prefer_robot": "ext-1"}})
    await eventually(lambda: any(call[0] == "startTask" for call in ext.calls), timeout=3)
    return tx.id, next(call[1] for call in ext.calls if call[0] == "startTask")


@pytest.mark.parametrize(
    "output", [pytest.param('{"a": NaN}', id="nan"), pytest.param('{"a": "\\udfff"}', id="surrogate")]
)
async def test_bad_result_outputs_are_refused_and_the_run_can_still_report(plane, external, output):
    ext = await external("ext-1")
    tx_id, run_id = await _started_run(plane, ext)
    assert await refused(ext, "reportResult", "ext-1", result(run_id, output=output)) == "InvalidArgument"
    assert (await plane.transactions.get(tx_id)).state is TransactionState.RUNNING
    await ext.call("reportResult", "ext-1", result(run_id, _t.TaskStatus.SUCCEEDED))
    assert (await plane.transactions.wait(tx_id, timeout=3)).state is TransactionState.FINISHED


async def test_a_second_result_of_a_run_is_refused(plane, external):
    ext = await external("ext-1")
    tx_id, run_id = await _started_run(plane, ext)
    await ext.call("reportResult", "ext-1", result(run_id, _t.TaskStatus.SUCCEEDED))
    assert await refused(ext, "reportResult", "ext-1", result(run_id)) == "UnknownRun"
    assert (await plane.transactions.wait(tx_id, timeout=3)).state is TransactionState.FINISHED


@pytest.mark.parametrize(
    "fraction",
    [pytest.param(1.5, id="above"), pytest.param(-0.1, id="below"), pytest.param(float("nan"), id="nan")],
)
async def test_progress_outside_zero_to_one_is_refused_not_clamped(plane, external, fraction):
    ext = await external("ext-1")
    _, run_id = await _started_run(plane, ext)
    progress = plane.bus.subscribe("robot.ext-1.task.progress")
    assert await refused(ext, "reportProgress", "ext-1", run_id, fraction, "") == "InvalidArgument"
    await ext.call("reportProgress", "ext-1", run_id, 1.0, "done")
    assert (await progress.get(timeout=2)).payload["fraction"] == 1.0


async def test_an_unknown_run_is_refused(plane, external):
    ext = await external("ext-1")
    assert await refused(ext, "reportResult", "ext-1", result("tx-99/0/0")) == "UnknownRun"


async def test_text_that_is_not_utf8_is_refused(plane, external):
    """Lone surrogates cannot be encoded by a client; they arrive as CESU-8 bytes, which thriftpy2 hands
    over undecoded (``bytes``)."""
    await external("ext-1")
    frame = call_frame("heartbeat", b"\x0b\x00\x01" + wire_string(b"ext-\xed\xa0\x80") + b"\x00")
    answer = await raw_call(plane.bridge.port, frame)
    assert b"InvalidArgument" in answer and b"not valid UTF-8" in answer


def wire_string(data: bytes) -> bytes:
    """A binary-protocol string: length, then the bytes."""
    return len(data).to_bytes(4, "big") + data


def call_frame(method: str, body: bytes) -> bytes:
    """A strict binary-protocol CALL of ``method`` (seqid 0) with the argument struct ``body``."""
    return b"\x80\x01\x00\x01" + wire_string(method.encode()) + b"\x00\x00\x00\x00" + body


async def raw_call(port: int, frames: bytes) -> bytes:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(frames)
    await writer.drain()
    try:
        return await asyncio.wait_for(reader.read(65536), 2)
    finally:
        writer.close()


# -- item 11: leaseChanged precedes every startTask --------------------------------------------------


async def test_lease_changed_precedes_every_start_task(plane, external):
    ext = await external("ext-1")
    for _ in range(3):
        tx_id, run_id = await _started_run(plane, ext)
        await ext.call("reportResult", "ext-1", result(run_id, _t.TaskStatus.SUCCEEDED))
        await plane.transactions.wait(tx_id, timeout=3)
        start = ext.calls.index(("startTask", run_id))
        epoch = (await plane.resources.get("ext-1-base")).epoch
        assert ("leaseChanged", "ext-1-base", epoch) in ext.calls[:start]
        ext.calls.clear()


def test_the_idl_generates_code_outside_the_txrobot_package():
    text = (Path(__file__).resolve().parents[1] / "idl" / "txrobot.thrift").read_text()
    assert "namespace py txrobot_idl" in text
    assert os.fspath(_t.__name__) == "txrobot_thrift"


async def test_a_frame_announcing_two_billion_elements_of_no_type_does_not_freeze_the_server(plane, external):
    """Regression (found by tests/test_thrift_fuzz.py): thriftpy2's reader looped 2**31 times over a list
    of an unknown element type without reading a byte or yielding, so one 12-byte frame froze the event
    loop (and with it every robot and the HTTP API)."""
    ext = await external("ext-1")
    body = b"\x0f\x00\x01\x63\x7f\xff\xff\xff\x00"  # field 1: a list of type 99, 2**31 - 1 elements
    assert await asyncio.wait_for(raw_call(plane.bridge.port, call_frame("heartbeat", body)), 3) == b""
    await ext.call("heartbeat", "ext-1")
