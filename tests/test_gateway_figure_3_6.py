"""The thesis' figure 3.6 end to end through the gateway: REST, the event websocket and a Thrift robot.

The behaviour is registered over HTTP, the Loomo is a robot node speaking Thrift to the gateway, the
person is detected by the robot itself and the fall is reported by an external program over HTTP;
what happens is watched on a websocket subscribed to ``transaction.*`` and ``trigger.*``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Any

import httpx
import websockets

from txrobot.examples import FALL_PRIORITY, PATROL_LABEL, figure_3_6_triggers, patrol_transaction

from conftest import TOKEN, eventually

AUTH = {"Authorization": f"Bearer {TOKEN}"}
FALL_AT = {"x_cm": 700.0, "y_cm": 300.0}
FALL_DRIVE = {**FALL_AT, "frame": "global"}


class Watcher:
    """Collects every message of a websocket in the background."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.messages: list[dict[str, Any]] = []
        self._task = asyncio.create_task(self._read())

    async def _read(self) -> None:
        with contextlib.suppress(websockets.ConnectionClosed):
            async for text in self.ws:
                self.messages.append(json.loads(text))

    async def stop(self) -> None:
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task

    @property
    def events(self) -> list[dict[str, Any]]:
        return [m["event"] for m in self.messages if m.get("op") == "event"]

    def transactions(self, label: str) -> list[tuple[str, str, str]]:
        """(id, state, reason) of every transaction event of ``label``, in order."""
        return [
            (tx["id"], tx["state"], tx["reason"])
            for e in self.events
            if e["type"].startswith("transaction.") and (tx := e["payload"]["transaction"])["label"] == label
        ]

    def fired(self, label: str) -> list[dict[str, Any]]:
        return [
            e["payload"]
            for e in self.events
            if e["type"] == "trigger.fired" and e["payload"]["trigger"]["label"] == label
        ]


def without_last_id(message: dict) -> dict:
    """A ``subscribed`` answer without its ``last_id`` (where a client could resume from)."""
    return {key: value for key, value in message.items() if key != "last_id"}


def drives(loomo) -> list[dict[str, Any]]:
    return [params for kind, params in loomo.log if kind == "LoomoDrive"]


async def test_figure_3_6_over_http_websocket_and_thrift(gateway, thrift_loomo):
    link = await thrift_loomo("loomo-1", x_cm=500, y_cm=500)
    loomo = link.node
    ws_url = gateway.url.replace("http", "ws", 1) + "/ws"
    async with (
        httpx.AsyncClient(base_url=gateway.url, timeout=10) as client,
        websockets.connect(ws_url, additional_headers=AUTH) as ws,
    ):
        await ws.send(json.dumps({"op": "subscribe", "topics": ["transaction.*", "trigger.*"]}))
        assert without_last_id(json.loads(await ws.recv())) == {
            "op": "subscribed",
            "topics": ["transaction.*", "trigger.*"],
        }
        watcher = Watcher(ws)
        try:
            await _run_scenario(client, watcher, link, loomo)
        finally:
            await watcher.stop()


async def _run_scenario(client: httpx.AsyncClient, watcher: Watcher, link, loomo) -> None:
    # -- Register the behaviour over HTTP ----------------------------------------------------------
    trigger_ids = {}
    for trigger in figure_3_6_triggers():
        response = await client.post("/triggers", json=trigger, headers=AUTH)
        assert response.status_code == 201, response.text
        trigger_ids[trigger["label"]] = response.json()["id"]
    await eventually(lambda: len([e for e in watcher.events if e["type"] == "trigger.registered"]) == 4)
    response = await client.post("/transactions", json=patrol_transaction(), headers=AUTH)
    assert response.status_code == 201, response.text
    first_patrol = response.json()
    assert first_patrol["label"] == PATROL_LABEL and first_patrol["state"] == "queued"
    registered = [
        e["payload"]["trigger"]["label"] for e in watcher.events if e["type"] == "trigger.registered"
    ]
    assert registered == ["greet", "patrol-repeat", "fall", "help"]

    # -- The patrol drives T1 -> T2 -> T3 and repeats (a new patrol registered by its trigger) --------
    await eventually(lambda: drives(loomo)[:4] == [{"location": p} for p in ("T1", "T2", "T3", "T1")])
    first = [
        (state, reason)
        for tx_id, state, reason in watcher.transactions(PATROL_LABEL)
        if tx_id == first_patrol["id"]
    ]
    assert first == [("queued", ""), ("running", ""), ("finished", "")]
    assert (await client.get(f"/transactions/{first_patrol['id']}")).json()["state"] == "finished"
    assert watcher.fired("patrol-repeat")

    # -- The robot detects a person: the greeting is voice only, so the patrol keeps the base ----------
    await _until_a_patrol_runs(client)
    await link.publish("PersonDetected", {"person": "visitor"})
    await eventually(lambda: "finished" in [s for _, s, _ in watcher.transactions("greet")])
    assert "Hello! Nice to see you." in loomo.said
    assert [s for _, s, _ in watcher.transactions("greet")] == ["queued", "running", "finished"]
    (greet_fired,) = watcher.fired("greet")
    assert greet_fired["transaction"] == watcher.transactions("greet")[0][0]
    aborted = [r for tx_id, s, r in watcher.transactions(PATROL_LABEL) if s == "aborted"]
    assert aborted == [], "the greeting must not take the patrol's base"

    # -- A fall is reported over HTTP: it preempts the patrol ---------------------------------------
    await _until_a_patrol_runs(client)
    response = await client.post("/events", json={"type": "PersonFall", "payload": FALL_AT}, headers=AUTH)
    assert response.status_code == 202, response.text
    fall_seq = response.json()["seq"]

    # Drive there, ask, wait; nobody answers -> LoomoBadUserResponseReceived -> call for help.
    await eventually(lambda: "finished" in [s for _, s, _ in watcher.transactions("help")], timeout=5)
    assert FALL_DRIVE in drives(loomo)
    assert loomo.said[-2:] == ["I saw you fall. Are you okay?", "Calling for help now."]
    assert ("LoomoWaitForUserResponse", {"expected": "yes", "timeout": 10}) in loomo.log

    patrol = {tx_id: [] for tx_id, _, _ in watcher.transactions(PATROL_LABEL)}
    for tx_id, state, reason in watcher.transactions(PATROL_LABEL):
        patrol[tx_id].append((state, reason))
    taken = [(tx_id, reason) for tx_id, states in patrol.items() for s, reason in states if s == "aborted"]
    assert len(taken) == 1, taken
    fall = watcher.transactions("fall")
    assert "taken over by" in taken[0][1] and fall[0][0] in taken[0][1]
    assert [s for _, s, _ in fall] == ["queued", "running", "aborted"]
    assert "LoomoWaitForUserResponse" in fall[-1][2] and "user answered None" in fall[-1][2]
    assert [s for _, s, _ in watcher.transactions("help")] == ["queued", "running", "finished"]
    (fall_fired,) = watcher.fired("fall")
    assert fall_fired["event"] == fall_seq and fall_fired["transaction"] == fall[0][0]
    assert len(watcher.fired("help")) == 1

    # The fall transaction as REST shows it: its drive target came from the event.
    fall_tx = (await client.get(f"/transactions/{fall[0][0]}")).json()
    assert fall_tx["priority"] == FALL_PRIORITY and fall_tx["state"] == "aborted"
    assert fall_tx["task_lists"][0]["tasks"][0]["parameters"] == FALL_DRIVE

    # -- Then the patrol resumes from T1 ------------------------------------------------------------
    fall_drive = drives(loomo).index(FALL_DRIVE)
    await eventually(lambda: len(drives(loomo)) > fall_drive + 1)
    assert drives(loomo)[fall_drive + 1] == {"location": "T1"}
    resumed = await _until_a_patrol_runs(client)
    assert resumed["id"] != taken[0][0]
    after = [e for e in watcher.events if e["seq"] > fall_seq]
    running_after = [
        e["payload"]["transaction"]["label"] for e in after if e["type"] == "transaction.running"
    ]
    # fall preempts; help (voice) and the next patrol (base) start together once the fall is cleaned up
    assert running_after[:3] == ["fall", "help", PATROL_LABEL]

    # -- REST agrees with what the websocket showed ------------------------------------------------
    triggers = {t["label"]: t for t in (await client.get("/triggers")).json()}
    assert {label: t["id"] for label, t in triggers.items()} == trigger_ids
    assert triggers["greet"]["fired"] == triggers["fall"]["fired"] == triggers["help"]["fired"] == 1
    assert triggers["patrol-repeat"]["fired"] >= 2
    robots = (await client.get("/robots")).json()
    assert [r["id"] for r in robots] == ["loomo-1"] and robots[0]["online"] is True
    ended = {tx["label"]: tx for tx in (await client.get("/transactions?state=finished")).json()}
    assert {"greet", "help", PATROL_LABEL} <= set(ended)
    seqs = [e["seq"] for e in watcher.events]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert {e["type"].split(".")[0] for e in watcher.events} == {"transaction", "trigger"}

    # -- Stop the behaviour: remove the triggers, abort the patrol; nothing starts again ---------------
    for trigger_id in trigger_ids.values():
        assert (await client.delete(f"/triggers/{trigger_id}", headers=AUTH)).status_code == 200
    assert (await client.get("/triggers")).json() == []
    for tx in (await client.get("/transactions", params={"state": "running"})).json():
        response = await client.post(f"/transactions/{tx['id']}/abort", headers=AUTH)
        assert response.status_code in (200, 409), response.text  # 409: it ended meanwhile

    async def idle() -> bool:
        found = (await client.get("/transactions")).json()
        held = [r for r in (await client.get("/resources")).json() if r["holders"]]
        return not held and all(tx["state"] not in ("queued", "running") for tx in found)

    await eventually(idle)


async def _until_a_patrol_runs(client: httpx.AsyncClient) -> dict[str, Any]:
    async def running_patrol():
        found = (await client.get("/transactions", params={"state": "running"})).json()
        return next((tx for tx in found if tx["label"] == PATROL_LABEL), None)

    return await eventually(running_patrol)
