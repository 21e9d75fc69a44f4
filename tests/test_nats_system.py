"""The whole control plane on a NATS bus (issue 20): a real nats-server on loopback, FakeLoomo nodes.

The plane is built exactly as ``txrobot up`` builds it with ``TXROBOT_BUS_URL=nats://...``: a
:class:`NatsBus` under the event log. Each test has a subject prefix of its own, so tests sharing the
module's server never meet.
"""

from __future__ import annotations

import asyncio
import json
import uuid
from collections.abc import AsyncIterator
from typing import Any

import pytest
import websockets

from txrobot._up import open_bus
from txrobot.examples import figure_3_6_triggers, patrol_transaction
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.shared.bus import NatsBus
from txrobot.shared.models import ResourceState, TransactionState
from txrobot.system import ControlPlane
from txrobot.twin import FakeLoomo

import _nats
from _nats import NatsServer
from conftest import TIME_SCALE, TOKEN, eventually, fast_config

nats_server = _nats.nats_server  # the fixtures, by their names
restartable_nats = _nats.restartable_nats


def _url(server: str) -> str:
    return f"{server}?prefix=t{uuid.uuid4().hex[:12]}"


def _talk(text: str, priority: int = 5) -> dict[str, Any]:
    return {
        "priority": priority,
        "task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": text}}]}],
    }


async def _plane_on(url: str, monkeypatch: pytest.MonkeyPatch, *, twin: bool = True) -> ControlPlane:
    monkeypatch.setenv("TXROBOT_BUS_URL", url)
    config = fast_config()
    config.twin = twin
    return ControlPlane(config=config, bus=await open_bus())  # as txrobot up builds it


def _nats_of(plane: ControlPlane) -> NatsBus:
    inner = getattr(plane.bus, "inner", plane.bus)
    assert isinstance(inner, NatsBus)
    return inner


async def _add_loomo(plane: ControlPlane, robot: str, **kwargs: Any):
    kwargs.setdefault("time_scale", TIME_SCALE)
    return await plane.add_robot(FakeLoomo(robot, locations=lambda: plane.world.locations, **kwargs))


@pytest.fixture
async def plane(nats_server: str, monkeypatch: pytest.MonkeyPatch) -> AsyncIterator[ControlPlane]:
    async with await _plane_on(_url(nats_server), monkeypatch) as control_plane:
        yield control_plane


def _drives(loomo: FakeLoomo) -> list[dict[str, Any]]:
    return [p for kind, p in loomo.log if kind == "LoomoDrive"]


async def test_txrobot_up_picks_the_nats_bus_from_the_environment_and_the_plane_closes_it(
    nats_server, monkeypatch
):
    plane = await _plane_on(_url(nats_server), monkeypatch, twin=False)
    bus = _nats_of(plane)
    assert plane.events is not None  # the event log keeps what this process publishes
    async with plane:
        assert bus.connected
    assert not bus.connected  # closed after the services stopped


async def test_an_unknown_bus_url_stops_txrobot_up_with_a_message(monkeypatch):
    monkeypatch.setenv("TXROBOT_BUS_URL", "kafka://somewhere:9092")
    with pytest.raises(SystemExit, match="TXROBOT_BUS_URL: unknown bus URL"):
        await open_bus()


async def test_figure_3_6_runs_end_to_end_on_nats(plane):
    events = plane.bus.subscribe("**", maxsize=100_000)
    link = await _add_loomo(plane, "loomo-1", x_cm=500, y_cm=500)
    loomo = link.node
    for trigger in figure_3_6_triggers():
        await plane.triggers.register(trigger)
    first_patrol = await plane.transactions.register(patrol_transaction())
    patrol = [{"location": "T1"}, {"location": "T2"}, {"location": "T3"}, {"location": "T1"}]
    await eventually(lambda: _drives(loomo)[:4] == patrol, timeout=10)
    assert (await plane.transactions.get(first_patrol.id)).state is TransactionState.FINISHED

    await link.publish("PersonDetected", {"person": "visitor"})
    await eventually(lambda: "Hello! Nice to see you." in loomo.said, timeout=5)
    await plane.bus.publish("PersonFall", {"x_cm": 700.0, "y_cm": 300.0}, source="fall-camera")
    await eventually(lambda: "Calling for help now." in loomo.said, timeout=10)
    assert {"x_cm": 700.0, "y_cm": 300.0, "frame": "global"} in _drives(loomo)

    async def help_finished() -> bool:
        return any(
            tx.label == "help" and tx.state is TransactionState.FINISHED
            for tx in await plane.transactions.list()
        )

    await eventually(help_finished, timeout=10)
    await _nats_of(plane).flush()
    seen = []
    while (event := events.get_nowait()) is not None:
        seen.append(event)
    states: dict[str, list[str]] = {}
    for event in seen:
        if event.type.startswith("transaction."):
            tx = event.payload["transaction"]
            states.setdefault(tx["label"], []).append(tx["state"])
    assert states["fall"] == ["queued", "running", "aborted"]
    assert states["help"] == ["queued", "running", "finished"]
    assert "aborted" in states["patrol"]  # taken over by the fall
    assert events.dropped == 0
    page = await plane.events.page(0, 1000)  # the event log over NATS: unique rising ids
    ids = [e.id for e in page]
    assert ids and ids == sorted(set(ids))


async def test_a_trigger_fires_on_an_event_another_process_publishes(plane, nats_server):
    await _add_loomo(plane, "loomo-1")
    trigger = {
        "event_type": "PersonFall",
        "transaction": _talk("Are you all right?", priority=9),
    }
    await plane.triggers.register(trigger)
    other = await NatsBus.connect(nats_server, prefix=_nats_of(plane).prefix)  # a camera's process
    try:
        await _nats_of(plane).flush()
        await other.publish("PersonFall", {"x_cm": 100.0, "y_cm": 100.0}, source="camera")

        async def talked() -> list:
            return [tx for tx in await plane.transactions.list(TransactionState.FINISHED)]

        done = await eventually(talked, timeout=5)
        assert done[0].task_lists[0].tasks[0].parameters == {"text": "Are you all right?"}
    finally:
        await other.close()


async def _ws_events(ws, count: int) -> list[dict[str, Any]]:
    got = []
    while len(got) < count:
        message = json.loads(await asyncio.wait_for(ws.recv(), 5))
        if message["op"] == "event":
            got.append(message["event"])
    return got


async def test_the_websocket_resumes_after_its_last_id_on_nats(plane, tmp_path):
    config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path)
    async with Gateway(plane, config) as gateway:
        url = gateway.url.replace("http", "ws", 1) + f"/ws?token={TOKEN}&topics=PersonFall"
        async with websockets.connect(url) as ws:
            assert json.loads(await ws.recv())["op"] == "subscribed"
            for i in range(5):
                await plane.bus.publish("PersonFall", {"i": i}, source="test")
            first = await _ws_events(ws, 5)
        for i in range(5, 60):  # missed while disconnected
            await plane.bus.publish("PersonFall", {"i": i}, source="test")

        async def keep_publishing() -> None:
            for i in range(60, 80):
                await plane.bus.publish("PersonFall", {"i": i}, source="test")
                await asyncio.sleep(0.002)

        async with websockets.connect(url + f"&after={first[-1]['id']}") as ws:
            publisher = asyncio.create_task(keep_publishing())
            rest = await _ws_events(ws, 75)
            await publisher
    assert [e["payload"]["i"] for e in first + rest] == list(range(80))
    assert all(e.get("replayed") for e in rest[:55])
    ids = [e["id"] for e in first + rest]
    assert ids == sorted(set(ids))


async def test_a_dropped_and_restored_bus_connection_leaves_the_system_consistent(
    restartable_nats: NatsServer, monkeypatch
):
    async with await _plane_on(_url(restartable_nats.url), monkeypatch, twin=False) as plane:
        bus = _nats_of(plane)
        await _add_loomo(plane, "loomo-1")
        before = await plane.transactions.register(_talk("before"))
        assert (await plane.transactions.wait(before.id, timeout=5)).state is TransactionState.FINISHED

        await asyncio.to_thread(restartable_nats.stop)  # the connection drops
        await eventually(lambda: not bus.connected, timeout=5)
        await asyncio.to_thread(restartable_nats.start)  # and is restored on the same port
        await eventually(lambda: bus.connected and bus.reconnects >= 1, timeout=10)
        await bus.flush()

        after = await plane.transactions.register(_talk("after"))
        done = await plane.transactions.wait(after.id, timeout=10)
        assert done.state is TransactionState.FINISHED, done.reason
        beat = (await plane.resources.get("loomo-1-base")).last_heartbeat
        await asyncio.sleep(0.3)
        base = await plane.resources.get("loomo-1-base")
        assert base.state is ResourceState.ONLINE and base.last_heartbeat > beat  # heartbeats go on
        assert not [r for r in await plane.resources.list_resources() if r.holders]  # no lease left over
