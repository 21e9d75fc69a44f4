"""Crash test (issue 16): ``txrobot up`` killed at random points under load loses nothing acknowledged.

A real ``txrobot up --robots 0`` process serves a random, bounded load of mutations over REST
(transactions, triggers, parameter changes) and over Thrift (an external robot node that registers
with its secret, runs its tasks and reports their results) and is killed with SIGKILL at a random
moment, then started again on the same state. After every restart:

* every acknowledged mutation is there exactly once (a mutation whose answer never came may be
  there or not, but once seen missing after a restart it never comes back);
* no transaction id names two transactions; a task result the gateway acknowledged is not lost;
* no lease epoch goes below the external node's fence of the life before, and the node runs a
  transaction with no stale-lease refusal;
* a websocket client resuming from the last id it received (``/ws?after=ID``) has got every
  logged event (``GET /events``) exactly once, across all its connections.

The load is small (a few clients, a second or less per life) so the whole test stays bounded.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import random
import re
import signal
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
import websockets

from txrobot.idl import txrobot_thrift as _t
from txrobot.services.eventlog import UNLOGGED
from txrobot.shared._thrift import CONNECTION_ERRORS, ThriftClient, ThriftServer
from txrobot.shared.bus import matches
from txrobot.shared.models import model_to_thrift
from txrobot.twin import FakeLoomo

from _postgres import postgres_server, postgres_url  # noqa: F401

TXROBOT = [sys.executable, "-m", "txrobot.cli"]
TOKEN = "crash-test-admin-token-0123456789abcdef"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
ROBOT = "ext-1"
SECRET = "crash-test-robot-secret-0123456789abcdef"
PARAMETER = "heartbeat.timeout"

WAIT = {"tasks": [{"kind": "Wait", "parameters": {"seconds": 0}}]}
TALK = {"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "hello"}}]}


# --------------------------------------------------------------------------------------------------
# The server process
# --------------------------------------------------------------------------------------------------


@dataclass
class Server:
    """One life of ``txrobot up``: its process, API URL and robot port."""

    process: subprocess.Popen[str]
    url: str
    robot_port: int


def _start(env: dict[str, str], log: Path) -> Server:
    with log.open("a") as stderr:
        process = subprocess.Popen(
            [*TXROBOT, "up", "--robots", "0", "--port", "0", "--robot-port", "0"],
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
            env=env,
        )
    lines = ""
    while "state kept in" not in lines:
        line = process.stdout.readline()
        if not line and process.poll() is not None:
            raise AssertionError(f"txrobot up exited {process.returncode}:\n{lines}\n{log.read_text()}")
        lines += line
    url = re.search(r"API at (http://\S+)", lines).group(1)
    port = int(re.search(r"connect over Thrift to \S+:(\d+)", lines).group(1))
    return Server(process, url, port)


async def start(env: dict[str, str], log: Path) -> Server:
    return await asyncio.wait_for(asyncio.to_thread(_start, env, log), timeout=60)


async def stop(server: Server, sig: int) -> int:
    server.process.send_signal(sig)
    code = await asyncio.wait_for(asyncio.to_thread(server.process.wait), timeout=30)
    server.process.stdout.close()
    return code


# --------------------------------------------------------------------------------------------------
# The external robot node: fences leases like a real node, finishes its tasks, reports over Thrift
# --------------------------------------------------------------------------------------------------


class FencedNode:
    """A RobotNode server that keeps, per resource, the newest epoch seen, and refuses older ones."""

    def __init__(self) -> None:
        self.server = ThriftServer(_t.RobotNode, self, "127.0.0.1", 0)
        self.gateway: ThriftClient | None = None
        self.fence: dict[str, int] = {}
        self.refusals: list[str] = []
        """Leases older than the fence. Within one gateway life a take-over's leaseChanged can overtake
        the startTask it fences off: refusing that is right."""
        self.floor: dict[str, int] = {}
        """The fence when the current gateway life began: a lease below it is an epoch gone back."""
        self.regressions: list[str] = []
        self.acked_results: set[str] = set()
        self._running: dict[str, asyncio.Task[None]] = {}
        self._beats: asyncio.Task[None] | None = None

    async def ping(self) -> str:
        return ROBOT

    def _see(self, lease: Any) -> bool:
        newest = self.fence.get(lease.resource_id, 0)
        if lease.epoch < self.floor.get(lease.resource_id, 0):
            self.regressions.append(f"{lease.resource_id}: epoch {lease.epoch} of a gateway life before")
        if lease.epoch < newest:
            self.refusals.append(f"stale lease of {lease.resource_id!r}: epoch {lease.epoch} < {newest}")
            return False
        self.fence[lease.resource_id] = lease.epoch
        return True

    async def startTask(self, run_id: str, task: Any, leases: list[Any]) -> Any:
        if not all([self._see(lease) for lease in leases]):
            return _t.StartReply(accepted=False, reason=self.refusals[-1])
        self._running[run_id] = asyncio.create_task(self._finish(run_id, _t.TaskStatus.SUCCEEDED, 0.02))
        return _t.StartReply(accepted=True, reason="")

    async def cancelTask(self, run_id: str) -> None:
        task = self._running.pop(run_id, None)
        if task is not None:
            task.cancel()
        self._running[f"{run_id}/cancel"] = asyncio.create_task(
            self._finish(run_id, _t.TaskStatus.CANCELLED, 0.0)
        )

    async def leaseChanged(self, lease: Any) -> None:
        self._see(lease)

    async def _finish(self, run_id: str, status: int, delay: float) -> None:
        await asyncio.sleep(delay)
        self._running.pop(run_id, None)
        self._running.pop(f"{run_id}/cancel", None)
        gateway = self.gateway
        if gateway is None:
            return
        with contextlib.suppress(*CONNECTION_ERRORS, _t.ProtocolError):  # a dead or restarted gateway
            await gateway.call("reportResult", ROBOT, _t.TaskResult(run_id=run_id, status=status))
            if status == _t.TaskStatus.SUCCEEDED:
                self.acked_results.add(run_id)

    async def register(self, robot_port: int) -> list[Any]:
        """Connect to a (new) gateway and register; the registered resources with their epochs."""
        await self.disconnect()
        self.floor = dict(self.fence)
        own = self.server.port if self.server.port else await self.server.start()
        self.gateway = ThriftClient(_t.RobotGateway, "127.0.0.1", robot_port, timeout=5.0)
        resources = [model_to_thrift(r) for r in FakeLoomo(ROBOT).resources()]
        registered = await self.gateway.call("registerRobot", ROBOT, resources, "127.0.0.1", own, SECRET)
        self._beats = asyncio.create_task(self._beat(self.gateway))
        return registered

    async def _beat(self, gateway: ThriftClient) -> None:
        with contextlib.suppress(*CONNECTION_ERRORS):
            while True:
                await gateway.call("heartbeat", ROBOT)
                await asyncio.sleep(0.3)

    async def disconnect(self) -> None:
        if self._beats is not None:
            self._beats.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._beats
            self._beats = None
        if self.gateway is not None:
            self.gateway.close()
            self.gateway = None

    async def close(self) -> None:
        await self.disconnect()
        for task in list(self._running.values()):
            task.cancel()
        await self.server.stop()


# --------------------------------------------------------------------------------------------------
# What the clients were told, and the checks against it
# --------------------------------------------------------------------------------------------------


@dataclass
class Ledger:
    """Acknowledged mutations (label -> id), those whose answer never came, and what is settled."""

    transactions: dict[str, str] = field(default_factory=dict)
    triggers: dict[str, tuple[str, int]] = field(default_factory=dict)
    maybe_transactions: set[str] = field(default_factory=set)
    maybe_triggers: set[str] = field(default_factory=set)
    lost: set[str] = field(default_factory=set)
    """Unacknowledged labels found missing after a restart: they must never appear later."""
    ids: dict[str, str] = field(default_factory=dict)
    """Every transaction id ever seen -> its label (an id must never name another one)."""
    parameter: Any = 3.0
    parameter_in_flight: set[Any] = field(default_factory=set)
    """Values sent but not answered since the last check (the server may die under several)."""
    events: dict[int, str] = field(default_factory=dict)
    """Every logged event seen in ``GET /events``: id -> type."""
    counter: int = 0
    undone_results: set[str] = field(default_factory=set)
    """Runs whose result ``reportResult`` acknowledged but whose transaction came back aborted."""

    def label(self, kind: str) -> str:
        self.counter += 1
        return f"{kind}-{self.counter}"


async def _all_events(http: httpx.AsyncClient) -> list[dict[str, Any]]:
    found: list[dict[str, Any]] = []
    after = 0
    while True:
        page = (await http.get("/events", params={"after": after, "limit": 1000})).raise_for_status().json()
        found += page["events"]
        if not page["events"]:
            return found
        after = page["events"][-1]["id"]


def _check_not_back(ledger: Ledger, labels: Any) -> None:
    back = ledger.lost & set(labels)
    assert not back, f"unanswered mutations found missing after an earlier restart came back: {back}"


def _check_transactions(ledger: Ledger, listed: list[dict[str, Any]], results: set[str]) -> None:
    ids = [tx["id"] for tx in listed]
    assert len(ids) == len(set(ids)), [i for i, n in Counter(ids).items() if n > 1]
    labels = Counter(tx["label"] for tx in listed)
    assert all(n == 1 for n in labels.values()), [lab for lab, n in labels.items() if n > 1]
    by_label = {tx["label"]: tx for tx in listed}
    for label, tx_id in ledger.transactions.items():
        assert label in by_label, f"acknowledged transaction {label} ({tx_id}) lost"
        assert by_label[label]["id"] == tx_id, (label, tx_id, by_label[label]["id"])
    _check_not_back(ledger, labels.keys())
    for tx in listed:
        assert ledger.ids.setdefault(tx["id"], tx["label"]) == tx["label"], f"id {tx['id']} reused"
        if tx["state"] == "aborted":  # a restart, a higher priority, or a node too slow on 2 cores
            assert tx["reason"], tx
    by_id = {tx["id"]: tx for tx in listed}
    for run_id in results:  # a result the gateway acknowledged is not undone by the restart
        tx = by_id.get(run_id.split("/")[0])
        assert tx is not None and tx["state"] in ("finished", "aborted"), (run_id, tx)
        _, index, position = run_id.split("/")[:3]
        task = tx["task_lists"][int(index)]["tasks"][int(position)]
        if task.get("status") is None:  # the result is kept with its task, whatever became of the rest
            ledger.undone_results.add(run_id)
    for label in ledger.maybe_transactions:
        if label in by_label:
            ledger.transactions[label] = by_label[label]["id"]
        else:
            ledger.lost.add(label)
    ledger.maybe_transactions.clear()


def _check_triggers(ledger: Ledger, listed: list[dict[str, Any]]) -> None:
    labels = Counter(t["label"] for t in listed)
    assert all(n == 1 for n in labels.values()), [lab for lab, n in labels.items() if n > 1]
    by_label = {t["label"]: t for t in listed}
    for label, (trigger_id, remaining) in ledger.triggers.items():
        assert label in by_label, f"acknowledged trigger {label} ({trigger_id}) lost"
        assert (by_label[label]["id"], by_label[label]["remaining"]) == (trigger_id, remaining)
    _check_not_back(ledger, labels.keys())
    for label in ledger.maybe_triggers:
        if label in by_label:
            ledger.triggers[label] = (by_label[label]["id"], by_label[label]["remaining"])
        else:
            ledger.lost.add(label)
    ledger.maybe_triggers.clear()


def _check_events(ledger: Ledger, logged: list[dict[str, Any]]) -> None:
    ids = [e["id"] for e in logged]
    assert ids == sorted(set(ids)), "event ids not strictly increasing"
    now = {e["id"]: e["type"] for e in logged}
    for event_id, event_type in ledger.events.items():  # retention is far above this test's events
        assert now.get(event_id) == event_type, f"logged event {event_id} ({event_type}) changed or lost"
    ledger.events = now


async def check_after_restart(
    ledger: Ledger, http: httpx.AsyncClient, node: FencedNode, registered: list[Any], acked: set[str]
) -> None:
    """``acked``: the results the earlier lives acknowledged (this life's may not be applied yet)."""
    # The registration reply carries epochs above every earlier gateway life's (a lease of this life
    # may reach the node before the reply: its commands are served while it registers).
    for resource in registered:
        assert resource.epoch >= node.floor.get(resource.id, 0), (resource.id, resource.epoch, node.floor)
    listed = (await http.get("/transactions", params={"limit": 10_000})).raise_for_status().json()
    _check_transactions(ledger, listed, acked)
    _check_triggers(ledger, (await http.get("/triggers")).raise_for_status().json())
    value = (await http.get(f"/parameters/{PARAMETER}")).raise_for_status().json()["value"]
    assert value in {ledger.parameter, *ledger.parameter_in_flight}, (value, ledger.parameter)
    ledger.parameter = value
    ledger.parameter_in_flight.clear()
    _check_events(ledger, await _all_events(http))


async def run_on_node(ledger: Ledger, http: httpx.AsyncClient, node: FencedNode) -> None:
    """A transaction on the external node runs to its end with no refusal."""
    label = ledger.label("probe")
    reply = await http.post("/transactions", json={"task_lists": [TALK], "label": label}, headers=AUTH)
    tx = reply.raise_for_status().json()
    ledger.transactions[label] = tx["id"]
    for _ in range(300):
        state = (await http.get(f"/transactions/{tx['id']}")).raise_for_status().json()
        if state["state"] not in ("queued", "running"):
            break
        await asyncio.sleep(0.05)
    assert state["state"] == "finished", (state, node.refusals)
    assert node.regressions == []


# --------------------------------------------------------------------------------------------------
# The load
# --------------------------------------------------------------------------------------------------


async def _one_mutation(
    ledger: Ledger, http: httpx.AsyncClient, rng: random.Random, lock: asyncio.Lock
) -> None:
    roll = rng.random()
    if roll < 0.6:
        label = ledger.label("tx")
        body = {"task_lists": [TALK if roll < 0.25 else WAIT], "label": label, "priority": rng.randint(0, 9)}
        ledger.maybe_transactions.add(label)
        reply = await http.post("/transactions", json=body, headers=AUTH)
        assert reply.status_code == 201, reply.text
        ledger.maybe_transactions.discard(label)
        ledger.transactions[label] = reply.json()["id"]
    elif roll < 0.85:
        label, remaining = ledger.label("trigger"), rng.randint(2, 9)
        body = {
            "event_type": "PersonFall",
            "filter": {"room": f"never-{label}"},  # never fires: its count stays
            "mode": "repeat",
            "remaining": remaining,
            "transaction": {"task_lists": [WAIT]},
            "label": label,
        }
        ledger.maybe_triggers.add(label)
        reply = await http.post("/triggers", json=body, headers=AUTH)
        assert reply.status_code == 201, reply.text
        ledger.maybe_triggers.discard(label)
        ledger.triggers[label] = (reply.json()["id"], remaining)
    else:
        # one change at a time: the committed value is the last answered or the one in flight
        async with lock:
            value = round(rng.uniform(3.0, 9.0), 3)
            ledger.parameter_in_flight.add(value)
            reply = await http.put(f"/parameters/{PARAMETER}", json={"name": PARAMETER, "value": value})
            assert reply.status_code == 200, reply.text
            ledger.parameter = value  # committed after every value sent before it (one at a time)
            ledger.parameter_in_flight.clear()


async def _client(ledger: Ledger, http: httpx.AsyncClient, rng: random.Random, lock: asyncio.Lock) -> None:
    with contextlib.suppress(httpx.TransportError):  # the server died under this request
        while True:
            await _one_mutation(ledger, http, rng, lock)


class EventWatcher:
    """A websocket client on every topic that resumes after the last id it received."""

    def __init__(self) -> None:
        self.ids: list[int] = []
        self.last = 0
        self._task: asyncio.Task[None] | None = None
        self.errors: list[dict[str, Any]] = []

    async def connect(self, url: str) -> None:
        ws_url = url.replace("http://", "ws://") + f"/ws?token={TOKEN}&topics=**&after={self.last}"
        ws = await websockets.connect(ws_url)
        self._task = asyncio.create_task(self._read(ws))

    async def _read(self, ws: Any) -> None:
        with contextlib.suppress(websockets.ConnectionClosed, OSError):
            async for text in ws:
                message = json.loads(text)
                if message["op"] == "error":
                    self.errors.append(message)
                if message["op"] != "event":
                    continue
                event = message["event"]
                self.last = max(self.last, event["id"])
                if not any(matches(pattern, event["type"]) for pattern in UNLOGGED):
                    self.ids.append(event["id"])
        await ws.close()

    async def caught_up(self, through: int) -> None:
        for _ in range(200):
            if self.last >= through:
                return
            await asyncio.sleep(0.05)
        raise AssertionError(f"the websocket got ids through {self.last}, the log has {through}")

    def check(self, ledger: Ledger) -> None:
        assert self.errors == []
        through = max(ledger.events, default=0)
        got = Counter(i for i in self.ids if i <= through)
        assert [i for i, n in got.items() if n > 1] == [], "events received twice"
        assert set(got) == set(ledger.events), sorted(set(ledger.events) ^ set(got))[:20]

    async def stop(self) -> None:
        if self._task is not None:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._task, 5)


async def one_life(
    ledger: Ledger, env: dict[str, str], log: Path, node: FencedNode, watcher: EventWatcher, seed: int
) -> Server:
    """Start, check everything against the ledger, run the load; returns the server to kill."""
    server = await start(env, log)
    # Regression: the node is served its commands while it registers, so a restored queued
    # transaction can run (and its result be acknowledged) before the check; only the earlier
    # lives' acknowledged results must be applied by then.
    acked = set(node.acked_results)
    try:
        registered = await node.register(server.robot_port)
        async with httpx.AsyncClient(base_url=server.url, timeout=10, headers=AUTH) as http:
            await check_after_restart(ledger, http, node, registered, acked)
            await watcher.connect(server.url)
            await watcher.caught_up(max(ledger.events, default=0))
            watcher.check(ledger)
            await run_on_node(ledger, http, node)
    except BaseException:
        # regression: a failed check left this life's server running after the test (the caller
        # only knows the previous life's)
        server.process.kill()
        server.process.wait()
        raise
    return server


async def _load_then_stop(ledger: Ledger, server: Server, rng: random.Random, sig: int) -> None:
    """Three clients mutate at random; ``sig`` stops the server at a random moment (SIGTERM: once the
    clients are stopped, so every answer they got came before the shutdown)."""
    lock = asyncio.Lock()
    limits = httpx.Limits(max_connections=4)
    async with httpx.AsyncClient(base_url=server.url, timeout=10, headers=AUTH, limits=limits) as http:
        clients = [asyncio.create_task(_client(ledger, http, rng, lock)) for _ in range(3)]
        await asyncio.sleep(rng.uniform(0.05, 0.8))
        if sig == signal.SIGKILL:
            await stop(server, sig)
            await asyncio.wait_for(asyncio.gather(*clients), 15)
            return
        for task in clients:
            task.cancel()
        await asyncio.gather(*clients, return_exceptions=True)
        assert await stop(server, sig) == 0


async def crash_loop(env: dict[str, str], log: Path, signals: list[int], seed: int) -> None:
    """One life per signal (load, then that signal), then a last life that is checked and stopped."""
    rng = random.Random(seed)
    ledger, node, watcher = Ledger(), FencedNode(), EventWatcher()
    server: Server | None = None
    try:
        for life, sig in enumerate([*signals, None]):
            server = await one_life(ledger, env, log, node, watcher, seed + life)
            if sig is None:
                assert await stop(server, signal.SIGTERM) == 0, log.read_text()
                break
            await _load_then_stop(ledger, server, rng, sig)
            await watcher.stop()
            await node.disconnect()
        assert ledger.transactions and ledger.triggers, "the load acknowledged nothing"
        assert len(ledger.transactions) == len(set(ledger.transactions.values()))
        assert not ledger.undone_results, f"acknowledged results lost: {sorted(ledger.undone_results)}"
    finally:
        await node.close()
        if server is not None and server.process.poll() is None:
            server.process.kill()


def _env(state_dir: Path, database_url: str | None) -> dict[str, str]:
    secrets = state_dir.parent / "robot-secrets.json"
    secrets.write_text(json.dumps({ROBOT: SECRET}))
    env = {
        **os.environ,
        "TXROBOT_STATE_DIR": str(state_dir),
        "TXROBOT_LLM": "none",
        "TXROBOT_TOKEN": TOKEN,
        "TXROBOT_ROBOT_SECRETS": str(secrets),
    }
    env.pop("TXROBOT_DATABASE_URL", None)
    if database_url:
        env["TXROBOT_DATABASE_URL"] = database_url
    return env


KILLS = int(os.environ.get("TXROBOT_CRASH_KILLS", "20"))
"""SIGKILLs per run on SQLite (PostgreSQL: a third of them)."""


@pytest.fixture
def state_dir(tmp_path) -> Path:
    state = tmp_path / "state"
    state.mkdir()
    return state


@pytest.mark.timeout(240)
async def test_sigkill_under_load_loses_nothing_acknowledged_on_sqlite(state_dir):
    await crash_loop(_env(state_dir, None), state_dir.parent / "stderr.log", [signal.SIGKILL] * KILLS, 16)


@pytest.mark.timeout(240)
async def test_sigkill_under_load_loses_nothing_acknowledged_on_postgresql(state_dir, postgres_url):  # noqa: F811
    signals = [signal.SIGKILL] * max(1, KILLS // 3)
    await crash_loop(_env(state_dir, postgres_url), state_dir.parent / "stderr.log", signals, 61)


@pytest.mark.timeout(120)
async def test_sigterm_restarts_keep_everything_acknowledged(state_dir):
    await crash_loop(_env(state_dir, None), state_dir.parent / "stderr.log", [signal.SIGTERM] * 2, 7)
