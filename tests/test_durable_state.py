"""Durable state (issue 16): restarts keep what was acknowledged; the event log pages and resumes."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import httpx
import pytest
import websockets

from txrobot.services.eventlog import EventLogConfig
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.shared.models import TransactionState
from txrobot.shared.robot.bus_protocol import cancel_topic
from txrobot.shared.store import SqliteStore
from txrobot.system import ControlPlane
from txrobot.twin import FakeLoomo

from conftest import TOKEN, fast_config

AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _talk(text: str, priority: int = 5) -> dict[str, Any]:
    return {
        "priority": priority,
        "task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": text}}]}],
    }


def _trigger(remaining: int) -> dict[str, Any]:
    return {
        "event_type": "PersonFall",
        "mode": "repeat",
        "remaining": remaining,
        "transaction": _talk("Are you all right?", priority=9),
    }


class CrashingStore(SqliteStore):
    """SQLite that stops writing at :meth:`crash`: what was committed stays, nothing after is kept."""

    crashed = False

    def crash(self) -> None:
        self.crashed = True

    def _submit(self, op) -> None:
        if not self.crashed:
            super()._submit(op)

    async def committed_through(self, position: int) -> None:
        if not self.crashed:
            await super().committed_through(position)


def _plane(path, **kwargs) -> ControlPlane:
    config = fast_config()
    config.twin = False
    for key, value in kwargs.items():
        setattr(config, key, value)
    return ControlPlane(config=config, store=CrashingStore(path / "txrobot.db"))


async def test_a_restart_keeps_queued_transactions_triggers_parameters_and_ids(tmp_path):
    async with _plane(tmp_path) as plane:  # no robots: everything stays queued
        low = await plane.transactions.register(_talk("later", priority=2))
        high = await plane.transactions.register(_talk("first", priority=7))
        removed = await plane.transactions.register(_talk("gone"))
        await plane.transactions.remove(removed.id)
        trigger = await plane.triggers.register(_trigger(remaining=3))
        await plane.parameters.set("heartbeat.timeout", 2.5)
        last_event = plane.events.last_id
    async with _plane(tmp_path) as plane:
        queued = await plane.transactions.list(TransactionState.QUEUED)
        assert [tx.id for tx in queued] == [low.id, high.id]  # registration order kept
        assert [r.id for r in plane.transactions._queue] == [high.id, low.id]  # queue order: priority
        assert (await plane.transactions.get(removed.id)).state is TransactionState.REMOVED
        again = await plane.transactions.register(_talk("new"))
        assert again.id not in {low.id, high.id, removed.id}
        restored = await plane.triggers.get(trigger.id)
        assert restored.remaining == 3 and restored.transaction is not None
        assert await plane.parameters.get("heartbeat.timeout") == 2.5
        assert plane.resources.config.heartbeat_timeout == 2.5  # the restored value is applied
        assert plane.events.last_id > last_event  # event ids continue, never reused


async def test_a_trigger_keeps_its_remaining_count_across_a_restart(tmp_path):
    async with _plane(tmp_path) as plane:
        trigger = await plane.triggers.register(_trigger(remaining=3))
        await plane.bus.publish("PersonFall", {"x_cm": 1.0, "y_cm": 2.0}, source="test")
        for _ in range(100):
            if (await plane.triggers.get(trigger.id)).remaining == 2:
                break
            await asyncio.sleep(0.01)
    async with _plane(tmp_path) as plane:
        restored = await plane.triggers.get(trigger.id)
        assert (restored.remaining, restored.fired) == (2, 1)


async def test_a_running_transaction_comes_back_aborted_and_its_robot_is_told_to_cancel(tmp_path):
    async with _plane(tmp_path) as plane:
        await plane.add_robot(FakeLoomo("loomo-1", time_scale=1.0))  # a 10 m drive takes real seconds
        tx = await plane.transactions.register(
            {"task_lists": [{"tasks": [{"kind": "LoomoDrive", "parameters": {"x_cm": 900, "y_cm": 900}}]}]}
        )
        for _ in range(200):
            if (await plane.transactions.get(tx.id)).state is TransactionState.RUNNING:
                break
            await asyncio.sleep(0.01)
        epochs = {r.id: r.epoch for r in await plane.resources.list_resources()}
        await plane.store.flush()
        plane.store.crash()  # nothing of the orderly shutdown below reaches the store

    async with _plane(tmp_path) as plane:
        back = await plane.transactions.get(tx.id)
        assert back.state is TransactionState.ABORTED and back.reason == "gateway restarted"
        robots = await plane.resources.list_resources()
        assert {r.id for r in robots} == set(epochs) and all(r.state.value == "offline" for r in robots)
        cancels = plane.bus.subscribe(cancel_topic("loomo-1"), owner=None)
        await plane.add_robot(FakeLoomo("loomo-1", time_scale=0.01))
        cancel = await cancels.get(timeout=3)
        assert cancel.payload["run_id"] == f"{tx.id}/0/0"
        talk = await plane.transactions.register(_talk("hello again"))
        done = await plane.transactions.wait(talk.id, timeout=5)
        assert done.state is TransactionState.FINISHED, done.reason  # no stale-lease refusal
        leased = [r for r in await plane.resources.list_resources() if r.epoch > 0]
        assert leased and all(r.epoch > max(epochs.values()) for r in leased)  # a new generation


@pytest.fixture
async def served(tmp_path):
    plane = _plane(tmp_path, events=EventLogConfig(page_max=50))
    async with plane:
        config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path)
        async with Gateway(plane, config) as gateway:
            yield plane, gateway


async def test_events_page_through_the_log_by_id(served):
    plane, gateway = served
    for i in range(120):
        await plane.bus.publish("PersonFall", {"i": i}, source="test")
    await plane.bus.publish("robot.pose", {"robot": "x"}, source="test")  # liveness: not logged
    async with httpx.AsyncClient(base_url=gateway.url, headers=AUTH) as http:
        seen, after = [], 0
        while True:
            page = (await http.get("/events", params={"after": after, "limit": 1000})).json()
            if not page["events"]:
                break
            assert len(page["events"]) <= 50  # bounded pages
            seen += page["events"]
            after = page["events"][-1]["id"]
        ids = [e["id"] for e in seen]
        assert ids == sorted(set(ids))
        assert [e["payload"]["i"] for e in seen if e["type"] == "PersonFall"] == list(range(120))
        assert "robot.pose" not in {e["type"] for e in seen}
        bad = await http.get("/events", params={"after": -1})
        assert bad.status_code == 422


async def test_asking_for_events_older_than_retention_says_so(tmp_path):
    plane = _plane(tmp_path, events=EventLogConfig(keep_events=10))
    async with plane:
        for i in range(30):
            await plane.bus.publish("PersonFall", {"i": i}, source="test")
        assert await plane.events.trim() > 0
        config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path)
        async with (
            Gateway(plane, config) as gateway,
            httpx.AsyncClient(base_url=gateway.url, headers=AUTH) as http,
        ):
            answer = await http.get("/events", params={"after": 1})
            assert answer.status_code == 410
            assert "no longer kept" in answer.json()["error"]["message"]
            assert len((await http.get("/events", params={"after": 0})).json()["events"]) == 10


async def _events(ws, count: int) -> list[dict[str, Any]]:
    got = []
    while len(got) < count:
        message = json.loads(await asyncio.wait_for(ws.recv(), 5))
        if message["op"] == "event":
            got.append(message["event"])
    return got


async def test_a_websocket_resumes_after_its_last_id_with_nothing_missed_or_twice(served):
    plane, gateway = served
    url = gateway.url.replace("http", "ws", 1) + f"/ws?token={TOKEN}&topics=PersonFall"
    async with websockets.connect(url) as ws:
        assert json.loads(await ws.recv())["op"] == "subscribed"
        for i in range(5):
            await plane.bus.publish("PersonFall", {"i": i}, source="test")
        first = await _events(ws, 5)
    last = first[-1]["id"]
    for i in range(5, 80):  # missed while disconnected (more than one replay page)
        await plane.bus.publish("PersonFall", {"i": i}, source="test")

    async def keep_publishing() -> None:
        for i in range(80, 100):
            await plane.bus.publish("PersonFall", {"i": i}, source="test")
            await asyncio.sleep(0.002)

    async with websockets.connect(url + f"&after={last}") as ws:
        publisher = asyncio.create_task(keep_publishing())
        rest = await _events(ws, 95)
        await publisher
    assert [e["payload"]["i"] for e in first + rest] == list(range(100))
    assert [e.get("replayed", False) for e in rest[:75]] == [True] * 75
    ids = [e["id"] for e in first + rest]
    assert ids == sorted(set(ids))


async def test_a_bad_after_is_answered_with_an_error(served):
    _, gateway = served
    url = gateway.url.replace("http", "ws", 1) + f"/ws?token={TOKEN}&after=abc"
    async with websockets.connect(url) as ws:
        message = json.loads(await ws.recv())
        assert message["op"] == "error" and "after" in message["message"]
