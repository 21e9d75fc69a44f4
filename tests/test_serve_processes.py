"""``txrobot serve``: the scheduler and the gateways as separate processes (issue 20).

Real processes on loopback: a nats-server, the embedded PostgreSQL, ``txrobot serve scheduler``,
two ``txrobot serve gateway`` and a ``txrobot node`` (a FakeLoomo over Thrift). A transaction
submitted through one gateway is read through the other, its events reach a websocket on the other,
and the robot runs it; both gateways page one event history (the bus's JetStream stream) and a
websocket resumes on either. Two ``txrobot serve evaluation`` workers share twin evaluations of the
scheduler's world. Then fail-over: two schedulers, the leader SIGKILLed, the standby leads and a
transaction queued before the kill still runs. Every process is killed at the end of its test.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.sync.client import connect as ws_connect

from txrobot.services.evaluation import EVALUATION_TOPIC, RemoteEvaluator
from txrobot.services.exceptions import InvalidArgument
from txrobot.shared.bus import make_bus
from txrobot.shared.failures import FailureCode

import _nats
import _postgres
from conftest import TOKEN

nats_server = _nats.nats_server  # the fixtures, by their names
postgres_server = _postgres.postgres_server
postgres_url = _postgres.postgres_url

ROOT = Path(__file__).resolve().parents[1]
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SECRET = "loomo-1-serve-test-secret-0123456789"
#: Seconds any one process gets to start, print its line, or stop (2 shared cores, cold imports).
START_S = 60.0


class Process:
    """One ``txrobot`` subprocess whose output lines are read in the background."""

    def __init__(self, name: str, args: list[str], env: dict[str, str]) -> None:
        self.name = name
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "txrobot.cli", *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def expect(self, pattern: str, timeout: float = START_S) -> re.Match[str]:
        """The first new output line matching ``pattern`` (fails with the output so far)."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._queue.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                self._queue.put(None)
                break
            self.lines.append(line)
            if found := re.search(pattern, line):
                return found
        raise AssertionError(f"{self.name}: no line matching {pattern!r}; output: {self.lines[-40:]!r}")

    def terminate(self, timeout: float = START_S) -> int:
        """SIGTERM, and the exit status."""
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=timeout)

    def kill(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.kill()
            self.proc.wait(timeout=10)


@pytest.fixture
def processes() -> Iterator[Callable[..., Process]]:
    """``start(name, *args, env=...)``; every process started is killed at the end."""
    started: list[Process] = []

    def start(name: str, *args: str, env: dict[str, str]) -> Process:
        process = Process(name, list(args), env)
        started.append(process)
        return process

    try:
        yield start
    finally:
        for process in reversed(started):
            process.kill()


@pytest.fixture
def env(nats_server: str, postgres_url: str, tmp_path: Path) -> dict[str, str]:
    """The environment of every process: one bus prefix and one database of this test's own."""
    secrets = tmp_path / "robot-secrets.json"
    secrets.write_text(json.dumps({"loomo-1": SECRET}))
    return {
        **{k: v for k, v in os.environ.items() if not k.startswith("TXROBOT_")},
        "TXROBOT_BUS_URL": f"{nats_server}?prefix=t{uuid.uuid4().hex[:12]}",
        "TXROBOT_DATABASE_URL": postgres_url,
        "TXROBOT_TOKEN": TOKEN,
        "TXROBOT_STATE_DIR": str(tmp_path / "state"),
        "TXROBOT_ROBOT_SECRETS": str(secrets),
    }


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _scheduler(start: Callable[..., Process], env: dict[str, str], name: str, robot_port: int) -> Process:
    return start(
        name,
        "serve",
        "scheduler",
        "--no-twin",
        "--robot-port",
        str(robot_port),
        "--lease-period",
        "1",
        env=env,
    )


def _gateway(start: Callable[..., Process], env: dict[str, str], name: str) -> tuple[Process, str]:
    gateway = start(name, "serve", "gateway", "--port", "0", "--rpc-timeout", "5", env=env)
    return gateway, gateway.expect(r"gateway API at (http://127\.0\.0\.1:\d+)")[1]


def _node(start: Callable[..., Process], env: dict[str, str], robot_port: int, time_scale: str) -> Process:
    node = start(
        "node",
        "node",
        "--robot",
        "loomo-1",
        "--gateway",
        f"127.0.0.1:{robot_port}",
        "--time-scale",
        time_scale,
        "--heartbeat",
        "0.1",
        "--connect-timeout",
        "30",
        "--secret",
        SECRET,
        env=env,
    )
    node.expect(r"loomo-1 registered")
    return node


def _until(check: Callable[[], Any], timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if result := check():
            return result
        time.sleep(0.05)
    raise AssertionError(f"not within {timeout} s: {what}")


def _online(client: httpx.Client) -> bool:
    response = client.get("/robots")
    return response.status_code == 200 and any(r["online"] for r in response.json())


def _talk(text: str, label: str) -> dict[str, Any]:
    return {
        "priority": 5,
        "label": label,
        "task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": text}}]}],
    }


def _events_until(ws: Any, done: Callable[[dict[str, Any]], bool], timeout: float) -> list[dict[str, Any]]:
    """The events on ``ws`` up to the first one ``done`` accepts."""
    seen: list[dict[str, Any]] = []
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        try:
            message = json.loads(ws.recv(timeout=left))
        except TimeoutError:
            break
        if message["op"] == "event":
            seen.append(message["event"])
            if done(message["event"]):
                return seen
    raise AssertionError(f"the awaited event did not come within {timeout} s; saw {seen!r}")


@pytest.mark.timeout(240)
def test_a_transaction_submitted_through_one_gateway_is_seen_through_the_other_and_runs(processes, env):
    robot_port = _free_port()
    scheduler = _scheduler(processes, env, "scheduler", robot_port)
    scheduler.expect(r"robot nodes connect over Thrift to 127\.0\.0\.1:(\d+)")
    (gateway_a, url_a), (gateway_b, url_b) = (
        _gateway(processes, env, "gw-a"),
        _gateway(processes, env, "gw-b"),
    )
    node = _node(processes, env, robot_port, "0.01")
    with (
        httpx.Client(base_url=url_a, headers=AUTH, timeout=10) as a,
        httpx.Client(base_url=url_b, headers=AUTH, timeout=10) as b,
    ):
        _until(lambda: _online(b), 30, "loomo-1 online as gateway B sees it")
        ws_url = url_b.replace("http", "ws", 1) + f"/ws?token={TOKEN}&topics=transaction.*,PersonFall"
        with ws_connect(ws_url) as ws:
            assert json.loads(ws.recv(timeout=10))["op"] == "subscribed"
            # Gateway B's own publish comes back once the server has its subscription: from then
            # on, the scheduler's events reach it too.
            ws.send(json.dumps({"op": "publish", "type": "PersonFall", "payload": {"x_cm": 1.0}}))
            _events_until(ws, lambda e: e["type"] == "PersonFall", 10)

            response = a.post("/transactions", json=_talk("Hello from gateway A", "across"))
            assert response.status_code == 201, response.text
            tx_id = response.json()["id"]
            assert b.get(f"/transactions/{tx_id}").json()["id"] == tx_id

            def finished(event: dict[str, Any]) -> bool:
                tx = event["payload"].get("transaction", {})
                return tx.get("id") == tx_id and tx.get("state") == "finished"

            events = _events_until(ws, finished, 30)
        states = [
            e["payload"]["transaction"]["state"] for e in events if e["type"].startswith("transaction.")
        ]
        assert states == ["queued", "running", "finished"]
        _one_history_on_both_gateways(a, b, url_b, tx_id, events)
        done = b.get(f"/transactions/{tx_id}").json()
        assert done["state"] == "finished" and done["task_lists"][0]["tasks"][0]["status"] == "succeeded"
        missing = b.get("/transactions/tx-999")
        assert (missing.status_code, missing.json()["error"]["type"]) == (404, "UnknownTransaction")
        robot = b.get("/robots/loomo-1").json()
        assert robot["online"] and robot["reachable"]
        assert sorted(b.get("/map").json()["locations"]) == sorted(a.get("/map").json()["locations"])
    node.kill()
    for process in (gateway_b, gateway_a, scheduler):
        assert process.terminate() == 0, process.lines[-20:]
        process.expect(r"stopped", 5)


def _page(client: httpx.Client) -> list[dict[str, Any]]:
    response = client.get("/events", params={"after": 0, "limit": 1000})
    assert response.status_code == 200, response.text
    return response.json()["events"]


def _of(tx_id: str, events: list[dict[str, Any]]) -> list[tuple[int, str, str]]:
    """The (id, type, state) of ``tx_id``'s transaction events."""
    return [
        (e["id"], e["type"], e["payload"]["transaction"]["state"])
        for e in events
        if e["type"].startswith("transaction.") and e["payload"].get("transaction", {}).get("id") == tx_id
    ]


def _one_history_on_both_gateways(
    a: httpx.Client, b: httpx.Client, url_b: str, tx_id: str, live: list[dict[str, Any]]
) -> None:
    """GET /events pages one history on both gateways, with the ids the websocket got live, and a
    websocket on B resuming after the transaction's first event gets the rest once, in order."""
    page_a, page_b = _page(a), _page(b)
    seen_a, seen_b = ([(e["id"], e["type"], e["payload"]) for e in page] for page in (page_a, page_b))
    assert seen_b[: len(seen_a)] == seen_a  # B may page a later event (a lease freed after the end)
    ids = [e["id"] for e in page_b]
    assert ids == sorted(set(ids))  # rising, never twice
    ours = _of(tx_id, page_b)
    assert [state for *_, state in ours] == ["queued", "running", "finished"]
    assert ours == _of(tx_id, live)  # the ids the scheduler's events carried live, through B

    topics = ("transaction.", "PersonFall")
    after = ours[0][0]
    rest = [(e["id"], e["type"]) for e in page_b if e["id"] > after and e["type"].startswith(topics)]
    query = f"/ws?token={TOKEN}&topics=transaction.*,PersonFall&after={after}"
    resume = url_b.replace("http", "ws", 1) + query
    with ws_connect(resume) as ws:
        assert json.loads(ws.recv(timeout=10))["op"] == "subscribed"
        replayed = _events_until(ws, lambda e: e["id"] == ours[-1][0], 10)
        assert all(e.get("replayed") for e in replayed)
        fall = a.post("/events", json={"type": "PersonFall", "payload": {"x_cm": 2.0}})  # on A: live on B
        assert fall.status_code == 202, fall.text
        later = _events_until(ws, lambda e: e["id"] == fall.json()["seq"], 10)
        ws.send(json.dumps({"op": "ping"}))
        assert json.loads(ws.recv(timeout=10))["op"] == "pong"  # nothing more came (no repeat)
    got = [(e["id"], e["type"]) for e in replayed + later]
    assert got == [*rest, (fall.json()["seq"], "PersonFall")]


def test_a_gateway_without_a_scheduler_answers_503_at_once(processes, env):
    _, url = _gateway(processes, env, "gw")
    with httpx.Client(base_url=url, headers=AUTH, timeout=10) as client:
        response = client.get("/transactions")
    assert response.status_code == 503
    assert response.json()["error"]["type"] == "ServiceUnreachable"
    assert "the transactions service did not answer list" in response.json()["error"]["message"]


def test_a_gateway_on_a_server_without_jetstream_stops_with_a_message(processes, env):
    port = _free_port()
    server = subprocess.Popen(
        [_nats._binary(), "-a", "127.0.0.1", "-p", str(port)],  # no -js
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        _until(lambda: _listening(port), 10, "nats-server listening")
        gateway = processes(
            "gw",
            "serve",
            "gateway",
            "--port",
            "0",
            env={**env, "TXROBOT_BUS_URL": f"nats://127.0.0.1:{port}"},
        )
        gateway.expect(r"the event log stream on TXROBOT_BUS_URL: .*needs JetStream")
        assert gateway.proc.wait(timeout=START_S) == 1
        gateway.expect(r"gateway stopped", 5)
        assert not any("Traceback" in line for line in gateway.lines)
    finally:
        server.kill()
        server.wait(timeout=10)


def _listening(port: int) -> bool:
    with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.2):
        return True
    return False


@pytest.mark.parametrize(
    ("roles", "unset", "match"),
    [
        pytest.param(["gateway"], "TXROBOT_BUS_URL", "TXROBOT_BUS_URL must name a NATS server", id="no-bus"),
        pytest.param(
            ["scheduler"], "TXROBOT_DATABASE_URL", "needs TXROBOT_DATABASE_URL=postgresql", id="no-database"
        ),
    ],
)
def test_serve_without_the_bus_or_the_database_stops_with_a_message(roles, unset, match):
    from txrobot._serve import urls

    environ = {"TXROBOT_BUS_URL": "nats://127.0.0.1:4222", "TXROBOT_DATABASE_URL": "postgresql://db/x"}
    del environ[unset]
    with pytest.raises(SystemExit, match=match):
        urls(roles, environ)
    with pytest.raises(SystemExit, match="TXROBOT_BUS_URL must name a NATS server"):
        urls(roles, {**environ, "TXROBOT_BUS_URL": "inprocess:"})


@pytest.mark.timeout(240)
def test_the_standby_scheduler_takes_over_and_a_queued_transaction_still_runs(processes, env):
    robot_port = _free_port()  # both schedulers' robot port: only the leader opens it
    first = _scheduler(processes, env, "scheduler-1", robot_port)
    first.expect(r"robot nodes connect over Thrift")
    second = _scheduler(processes, env, "scheduler-2", robot_port)
    second.expect(r"standing by for the lease")
    _, url = _gateway(processes, env, "gw")
    _node(processes, env, robot_port, "1")  # real speaking times: the long sentence takes seconds
    with httpx.Client(base_url=url, headers=AUTH, timeout=10) as client:
        _until(lambda: _online(client), 30, "loomo-1 online")
        response = client.post("/transactions", json=_talk(" ".join(["word"] * 90), "long"))  # about 30 s
        assert response.status_code == 201, response.text
        long = response.json()
        _until(lambda: client.get(f"/transactions/{long['id']}").json()["state"] == "running", 20, "running")
        queued = client.post("/transactions", json=_talk("after the fail-over", "queued")).json()
        assert client.get(f"/transactions/{queued['id']}").json()["state"] == "queued"

        first.proc.send_signal(signal.SIGKILL)
        first.proc.wait(timeout=10)
        second.expect(r"leads \(term \d+\)", 30)
        second.expect(r"robot nodes connect over Thrift")

        def state(tx_id: str) -> str | None:
            response = client.get(f"/transactions/{tx_id}")
            return response.json()["state"] if response.status_code == 200 else None

        _until(lambda: state(queued["id"]) == "finished", 60, "the queued transaction finished")
        aborted = client.get(f"/transactions/{long['id']}").json()
        assert aborted["state"] == "aborted" and aborted["reason"] == "gateway restarted"
    assert second.terminate() == 0


async def _evaluate_on_the_workers(bus_url: str, count: int) -> list[tuple[str, dict[str, Any]]]:
    """``count`` evaluations of a talk on loomo-1 at once, straight on the bus: (worker, verdict)."""
    bus = await make_bus(bus_url)
    try:
        payload = {"transaction": _talk("evaluated", "twin"), "triggers": []}
        answers = await asyncio.gather(
            *(bus.request(EVALUATION_TOPIC, payload, timeout=60) for _ in range(count))
        )
        nowhere = {"kind": "LoomoDrive", "parameters": {"location": "nowhere"}}
        refused = await RemoteEvaluator(bus, timeout=60).evaluate({"task_lists": [{"tasks": [nowhere]}]})
        assert not refused.passed and refused.reasons[0].code is FailureCode.UNKNOWN_LOCATION
        with pytest.raises(InvalidArgument, match="nothing to evaluate"):  # the worker's error, as it is
            await RemoteEvaluator(bus, timeout=60).evaluate()
    finally:
        await bus.close()
    return [(answer.source, answer.payload["verdict"]) for answer in answers]


@pytest.mark.timeout(240)
def test_two_evaluation_processes_share_the_evaluations_on_the_schedulers_world(processes, env):
    robot_port = _free_port()
    scheduler = _scheduler(processes, env, "scheduler", robot_port)
    scheduler.expect(r"robot nodes connect over Thrift")
    early = processes("eval-1", "serve", "evaluation", env=env)  # sees the node's pose live
    early.expect(r"evaluation worker (\S+) serving")
    _node(processes, env, robot_port, "0.01")
    late = processes("eval-2", "serve", "evaluation", env=env)  # reads it from the scheduler
    late.expect(r"evaluation worker (\S+) serving")
    answers = asyncio.run(_evaluate_on_the_workers(env["TXROBOT_BUS_URL"], 24))
    for worker, verdict in answers:
        assert verdict["passed"], (worker, verdict)
        assert verdict["assignment"] == {"tx.0": "loomo-1"}
    # A queue group: each request went to one of them, and with 24 both got some (p = 2**-23 else).
    assert len({worker for worker, _ in answers}) == 2
    for process in (late, early):
        assert process.terminate() == 0, process.lines[-20:]
