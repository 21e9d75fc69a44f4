"""``txrobot serve``: the scheduler and the gateways as separate processes (issue 20).

Real processes on loopback: a nats-server, the embedded PostgreSQL, ``txrobot serve scheduler``,
two ``txrobot serve gateway`` and a ``txrobot node`` (a FakeLoomo over Thrift). A transaction
submitted through one gateway is read through the other, its events reach a websocket on the other,
and the robot runs it; both gateways page one event history (the bus's JetStream stream) and a
websocket resumes on either. Two ``txrobot serve evaluation`` workers share twin evaluations of the
scheduler's world. Then fail-over: two schedulers, the leader SIGKILLed, the standby leads and a
transaction queued before the kill still runs; and under load: two gateways, two schedulers, two
evaluation workers and two Loomos, the leader SIGKILLed while transactions posted through both gateways
run and queue: every acknowledged one ends, and the event log never shows an exclusive resource leased
twice at once; figure 3.6's triggers, registered with the dead leader, fire on the new one. Every
process is killed at the end of its test.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from _processes import START_S, Process
from _processes import until as _until
from websockets.sync.client import connect as ws_connect

from txrobot.examples import figure_3_6_triggers
from txrobot.services.evaluation import EVALUATION_TOPIC, RemoteEvaluator
from txrobot.services.exceptions import InvalidArgument
from txrobot.shared.bus import make_bus
from txrobot.shared.failures import FailureCode

import _nats
import _postgres
from conftest import TOKEN

nats_server = _nats.nats_server  # the fixtures, by their names
restartable_nats = _nats.restartable_nats
postgres_server = _postgres.postgres_server
postgres_url = _postgres.postgres_url

AUTH = {"Authorization": f"Bearer {TOKEN}"}
SECRET = "loomo-1-serve-test-secret-0123456789"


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


def _scheduler(start: Callable[..., Process], env: dict[str, str], name: str) -> Process:
    return start(name, "serve", "scheduler", "--no-twin", "--lease-period", "1", env=env)


def _gateway(
    start: Callable[..., Process], env: dict[str, str], name: str, robot_port: int | None = None
) -> tuple[Process, str]:
    """A gateway process and its API's URL; with ``robot_port``, its Thrift robot port there."""
    ports = ["--robot-port", str(robot_port)] if robot_port is not None else ["--no-robot-port"]
    gateway = start(name, "serve", "gateway", "--port", "0", *ports, "--rpc-timeout", "5", env=env)
    url = gateway.expect(r"gateway API at (http://127\.0\.0\.1:\d+)")[1]
    if robot_port is not None:
        gateway.expect(rf"robot nodes connect over Thrift to 127\.0\.0\.1:{robot_port}")
    return gateway, url


def _node(
    start: Callable[..., Process], env: dict[str, str], robot_port: int | str, time_scale: str
) -> Process:
    node = _loomo(start, env, robot_port, time_scale)
    node.expect(r"loomo-1 registered")
    return node


def _loomo(
    start: Callable[..., Process],
    env: dict[str, str],
    robot_port: int | str,
    time_scale: str,
    robot: str = "loomo-1",
    secret: str = SECRET,
) -> Process:
    """A ``txrobot node`` (a FakeLoomo over Thrift), started: it prints ``ROBOT registered`` once in.

    ``robot_port``: a gateway's robot port on loopback, or ``HOST:PORT,HOST:PORT`` for several."""
    return start(
        "node" if robot == "loomo-1" else f"node-{robot}",
        "node",
        "--robot",
        robot,
        "--gateway",
        robot_port if isinstance(robot_port, str) else f"127.0.0.1:{robot_port}",
        "--time-scale",
        time_scale,
        "--heartbeat",
        "0.1",
        "--connect-timeout",
        "30",
        "--secret",
        secret,
        env=env,
    )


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
    scheduler = _scheduler(processes, env, "scheduler")
    scheduler.expect(r"scheduler serving")
    (gateway_a, url_a), (gateway_b, url_b) = (
        _gateway(processes, env, "gw-a", robot_port),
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


@pytest.mark.timeout(240)
def test_a_robot_moves_to_the_other_gateway_when_its_gateway_dies_and_goes_on_working(processes, env):
    port_a, port_b = _free_port(), _free_port()
    scheduler = _scheduler(processes, env, "scheduler")
    scheduler.expect(r"scheduler serving")
    (gateway_a, _), (gateway_b, url_b) = (
        _gateway(processes, env, "gw-a", port_a),
        _gateway(processes, env, "gw-b", port_b),
    )
    node = _node(processes, env, f"127.0.0.1:{port_a},127.0.0.1:{port_b}", "0.01")
    with httpx.Client(base_url=url_b, headers=AUTH, timeout=10) as b:
        _until(lambda: _online(b), 30, "loomo-1 online")
        gateway_a.proc.send_signal(signal.SIGKILL)
        gateway_a.proc.wait(timeout=10)

        def moved() -> list[str]:
            ports = [e["payload"]["port"] for e in _page(b) if e["type"] == "robot.connected"]
            return ports if len(ports) == 2 else []

        first, second = _until(moved, 30, "loomo-1 registered with gateway B")
        assert first != second and first.startswith("gateway.") and second.startswith("gateway.")
        response = b.post("/transactions", json=_talk("Hello through gateway B", "moved"))
        assert response.status_code == 201, response.text
        tx_id = response.json()["id"]

        def state() -> str:
            return b.get(f"/transactions/{tx_id}").json()["state"]

        assert _until(lambda: state() in ("finished", "aborted") and state(), 30, "ended") == "finished"
    node.kill()
    for process in (gateway_b, scheduler):
        assert process.terminate() == 0, process.lines[-20:]


@pytest.mark.timeout(240)
def test_a_bus_outage_between_the_processes_heals_and_the_robot_works_on(
    processes, env, restartable_nats
):
    """The nats-server killed for two seconds and started again on its port and store: the
    scheduler, the gateway and its robot port reconnect, the robot's heartbeats get through again
    (it stays connected to its gateway), what was acknowledged before is still there, and a new
    transaction runs."""
    env = {**env, "TXROBOT_BUS_URL": f"{restartable_nats.url}?prefix=t{uuid.uuid4().hex[:12]}"}
    robot_port = _free_port()
    scheduler = _scheduler(processes, env, "scheduler")
    scheduler.expect(r"scheduler serving")
    gateway, url = _gateway(processes, env, "gw", robot_port)
    node = _node(processes, env, robot_port, "0.01")
    with httpx.Client(base_url=url, headers=AUTH, timeout=10) as client:
        _until(lambda: _online(client), 30, "loomo-1 online")

        def run(label: str) -> str:
            response = client.post("/transactions", json=_talk(f"said {label}", label))
            assert response.status_code == 201, response.text
            tx_id = response.json()["id"]
            _until(lambda: client.get(f"/transactions/{tx_id}").json()["state"] == "finished", 30, label)
            return tx_id

        before = run("before")
        restartable_nats.stop()
        time.sleep(2)
        restartable_nats.start()

        def answers() -> bool:
            with contextlib.suppress(httpx.HTTPError):
                return client.get("/robots").status_code == 200 and _online(client)
            return False

        _until(answers, 60, "the gateway answers again with loomo-1 online")
        after = run("after")
        assert client.get(f"/transactions/{before}").json()["state"] == "finished"
        assert after != before
    node.kill()
    for process in (gateway, scheduler):
        assert process.terminate() == 0, process.lines[-20:]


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


def test_a_gateway_without_the_robot_port_needs_no_database():
    from txrobot._serve import urls

    assert urls(["gateway"], {"TXROBOT_BUS_URL": "nats://127.0.0.1:4222"}, robot_port=False) == (
        "nats://127.0.0.1:4222",
        None,
    )


@pytest.mark.parametrize("role", ["transaction", "resource", "trigger", "parameters"])
def test_the_schedulers_services_are_no_roles_of_their_own(role, capsys):
    from txrobot.cli import main

    with pytest.raises(SystemExit) as stopped:
        main(["serve", role])
    assert stopped.value.code == 2
    assert f"{role!r} is not a role of its own" in capsys.readouterr().err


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
        pytest.param(
            ["gateway"],
            "TXROBOT_DATABASE_URL",
            "a gateway with the robot port needs TXROBOT_DATABASE_URL=postgresql",
            id="robot-port-without-database",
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
    robot_port = _free_port()
    first = _scheduler(processes, env, "scheduler-1")
    first.expect(r"scheduler serving")
    second = _scheduler(processes, env, "scheduler-2")
    second.expect(r"standing by for the lease")
    _, url = _gateway(processes, env, "gw", robot_port)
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
        second.expect(r"scheduler serving")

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
    scheduler = _scheduler(processes, env, "scheduler")
    scheduler.expect(r"scheduler serving")
    _gateway(processes, env, "gw", robot_port)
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


# --- fail-over under load -----------------------------------------------------------------------

SECRET_2 = "loomo-2-serve-test-secret-0123456789"
#: The load's talks, one voice each (0.35 s a word, times the nodes' time scale of 0.5).
LOAD_TEXTS = ("one two", "one two three", "one two three four five")
#: Transactions posted before the leader is killed, and those the new leader must acknowledge.
BEFORE_KILL = 16
AFTER_TAKEOVER = 16


def _with_two_loomos(env: dict[str, str], tmp_path: Path) -> dict[str, str]:
    secrets = tmp_path / "two-robot-secrets.json"
    secrets.write_text(json.dumps({"loomo-1": SECRET, "loomo-2": SECRET_2}))
    return {**env, "TXROBOT_ROBOT_SECRETS": str(secrets)}


def _online_robots(client: httpx.Client) -> set[str]:
    response = client.get("/robots")
    return {r["id"] for r in response.json() if r["online"]} if response.status_code == 200 else set()


def _history(client: httpx.Client) -> list[dict[str, Any]]:
    """The whole event log, paged from 0."""
    events: list[dict[str, Any]] = []
    while True:
        after = events[-1]["id"] if events else 0
        response = client.get("/events", params={"after": after, "limit": 1000})
        assert response.status_code == 200, response.text
        if not (page := response.json()["events"]):
            return events
        events += page


def _generation(lease: dict[str, Any]) -> int:
    """The leader generation a lease was granted in: a term's epochs start at ``generation << 32``."""
    return lease["epoch"] >> 32


def _exclusive_leases(events: list[dict[str, Any]]) -> tuple[list[str], dict[str, set[int]]]:
    """Leases of an exclusive resource held twice at once, per the log; and each holder's generations.

    A lease lasts from its ``resource.leased`` to its holder's ``resource.freed``. A dead leader frees
    nothing: its leases end when a later generation grants (the nodes' fences refuse the older
    epochs from then on), and no lease of an earlier generation may be granted after that.
    """
    exclusive = {
        e["payload"]["resource"]["id"]
        for e in events
        if e["type"] == "resource.registered" and e["payload"]["resource"]["sharing"] == "exclusive"
    }
    held: dict[str, dict[str, int]] = {}  # resource -> holder -> generation
    generations: dict[str, set[int]] = {}
    newest, twice = 0, []
    for event in events:
        if event["type"] == "resource.freed":
            held.get(event["payload"]["resource_id"], {}).pop(event["payload"]["holder"], None)
            continue
        if event["type"] != "resource.leased" or event["payload"]["lease"]["resource_id"] not in exclusive:
            continue
        lease = event["payload"]["lease"]
        resource, holder, generation = lease["resource_id"], lease["holder"], _generation(lease)
        if generation < newest:
            twice.append(
                f"event {event['id']}: {holder} leased {resource} in generation {generation} < {newest}"
            )
        newest = max(newest, generation)
        holders = {h: g for h, g in held.get(resource, {}).items() if g >= generation}
        if others := set(holders) - {holder}:
            twice.append(f"event {event['id']}: {holder} leased {resource} while {sorted(others)} held it")
        held[resource] = {**holders, holder: generation}
        generations.setdefault(holder, set()).add(generation)
    return twice, generations


def _states(tx_id: str, events: list[dict[str, Any]]) -> list[str]:
    return [state for _, _, state in _of(tx_id, events)]


async def _evaluations_pass(bus_url: str, count: int) -> set[str]:
    """``count`` twin evaluations of a talk at once on the workers, each passed; the workers' names."""
    bus = await make_bus(bus_url)
    try:
        payload = {"transaction": _talk("evaluated", "twin"), "triggers": []}
        answers = await asyncio.gather(
            *(bus.request(EVALUATION_TOPIC, payload, timeout=60) for _ in range(count))
        )
    finally:
        await bus.close()
    for answer in answers:
        verdict = answer.payload["verdict"]
        assert verdict["passed"] and verdict["assignment"]["tx.0"] in ("loomo-1", "loomo-2"), verdict
    return {answer.source for answer in answers}


@pytest.mark.timeout(300)
def test_the_standby_takes_over_under_load_and_no_acknowledged_transaction_is_lost(processes, env, tmp_path):
    """Two gateways, two schedulers, two evaluation workers, two Loomos; transactions posted through both
    gateways alternately, more than the two voices take at once; the leader SIGKILLed mid-load.

    Afterwards, on either gateway: every acknowledged (201) transaction is found and ended, finished
    or (running at the kill) aborted "gateway restarted"; the event log shows no exclusive resource
    leased twice at once and leases of both leaders; both workers evaluate; figure 3.6 holds."""
    env = _with_two_loomos(env, tmp_path)
    port_a, port_b = _free_port(), _free_port()
    first = _scheduler(processes, env, "scheduler-1")
    gateways = [
        processes(
            name, "serve", "gateway", "--port", "0", "--robot-port", str(port), "--rpc-timeout", "5", env=env
        )
        for name, port in (("gw-a", port_a), ("gw-b", port_b))
    ]
    workers = [processes(name, "serve", "evaluation", env=env) for name in ("eval-1", "eval-2")]
    first.expect(r"scheduler serving")
    second = _scheduler(processes, env, "scheduler-2")
    # one Loomo on each gateway's robot port, the other gateway's as its fallback
    nodes = [
        _loomo(processes, env, f"127.0.0.1:{mine},127.0.0.1:{other}", "0.5", robot, secret)
        for robot, secret, mine, other in (
            ("loomo-1", SECRET, port_a, port_b),
            ("loomo-2", SECRET_2, port_b, port_a),
        )
    ]
    url_a, url_b = (gateway.expect(r"gateway API at (http://127\.0\.0\.1:\d+)")[1] for gateway in gateways)
    second.expect(r"standing by for the lease")
    for node, robot in zip(nodes, ("loomo-1", "loomo-2"), strict=True):
        node.expect(rf"{robot} registered")
    for worker in workers:
        worker.expect(r"evaluation worker \S+ serving")
    with (
        httpx.Client(base_url=url_a, headers=AUTH, timeout=15) as a,
        httpx.Client(base_url=url_b, headers=AUTH, timeout=15) as b,
    ):
        _until(lambda: _online_robots(b) == {"loomo-1", "loomo-2"}, 30, "both Loomos online")
        for trigger in figure_3_6_triggers():  # kept in the store: the next leader restores them
            response = a.post("/triggers", json=trigger)
            assert response.status_code == 201, response.text
        acked: dict[str, int] = {}  # transaction id -> the post's number
        refused = 0

        def post(number: int) -> bool:
            nonlocal refused
            response = (a, b)[number % 2].post(
                "/transactions", json=_talk(LOAD_TEXTS[number % len(LOAD_TEXTS)], f"load-{number}")
            )
            # 503 while no scheduler leads (nobody serves rpc.*, or the leader died mid-call)
            assert response.status_code in (201, 503), response.text
            if response.status_code == 503:
                refused += 1
                return False
            tx_id = response.json()["id"]
            assert tx_id not in acked  # the new leader goes on numbering from the store
            acked[tx_id] = number
            return True

        for number in range(BEFORE_KILL):
            post(number)
            time.sleep(0.05)
        before = {tx_id: a.get(f"/transactions/{tx_id}").json()["state"] for tx_id in acked}
        assert {"running", "queued"} <= set(before.values()), before  # mid-load: some wait behind others
        first.proc.send_signal(signal.SIGKILL)
        first.proc.wait(timeout=10)

        number, taken_over = BEFORE_KILL, 0
        deadline = time.monotonic() + 60
        while taken_over < AFTER_TAKEOVER and time.monotonic() < deadline:
            taken_over += post(number)
            number += 1
            time.sleep(0.1)
        assert taken_over == AFTER_TAKEOVER, (
            f"the new leader acknowledged {taken_over} in 60 s ({refused} refused)"
        )
        second.expect(r"leads \(term \d+\)", 5)

        def ended() -> dict[str, dict[str, Any]] | None:
            found = {tx_id: (a, b)[n % 2].get(f"/transactions/{tx_id}") for tx_id, n in acked.items()}
            assert all(r.status_code == 200 for r in found.values()), {k: r.text for k, r in found.items()}
            txs = {tx_id: response.json() for tx_id, response in found.items()}
            return txs if all(tx["state"] in ("finished", "aborted") for tx in txs.values()) else None

        txs = _until(ended, 90, "every acknowledged transaction ended")
        for tx_id in acked:  # and the other gateway reads the same
            assert (a, b)[(acked[tx_id] + 1) % 2].get(f"/transactions/{tx_id}").json() == txs[tx_id]
        names = asyncio.run(_evaluations_pass(env["TXROBOT_BUS_URL"], 8))
        _figure_3_6_after_the_fail_over(b)
        history = _history(a)
        ids = [e["id"] for e in history]
        assert ids == list(range(1, len(ids) + 1))  # the stream's ids are dense: nothing missed
        assert [e["id"] for e in _history(b)][: len(ids)] == ids

    twice, generations = _exclusive_leases(history)
    assert twice == []
    # none displaced (the check would read a displacement's order, leased then freed, as held twice)
    assert not any(e["type"] == "lease.displaced" for e in history)
    granted = sorted({g for gs in generations.values() for g in gs})
    old, new = granted[0], granted[-1]
    assert old < new  # both leaders granted leases
    aborted = {tx_id for tx_id, tx in txs.items() if tx["state"] == "aborted"}
    for tx_id in aborted:  # running at the kill: leased by the dead leader, aborted by the new one
        assert txs[tx_id]["reason"] == "gateway restarted", txs[tx_id]
    at_the_kill = {
        n for tx_id, n in acked.items() if n < BEFORE_KILL and new not in generations.get(tx_id, ())
    }
    assert all(acked[tx_id] in at_the_kill for tx_id in aborted) and len(aborted) <= 2  # two voices
    assert all(tx["state"] == "finished" for tx_id, tx in txs.items() if tx_id not in aborted)
    # The log has every acknowledged transaction (its "queued" is stored before the POST answers) and
    # its transitions, except the last a dying leader made: TransactionService._publish submits the
    # document before it publishes, and the store's writer may commit it before the stream stored the
    # event, so a transaction running at the kill may lack "running" or its end there. Compared as
    # sets: NatsBus.publish_logged can log one publisher's events out of call order (a publish that
    # waits for a subscription change in flight is overtaken by a later one).
    unlogged = {
        tx_id
        for tx_id, tx in txs.items()
        if not {"queued", "running", tx["state"]} <= set(_states(tx_id, history))
    }
    assert all("queued" in _states(tx_id, history) for tx_id in txs)
    assert len(unlogged) <= 2 and {acked[tx_id] for tx_id in unlogged} <= at_the_kill, [
        (txs[tx_id], _of(tx_id, history)) for tx_id in unlogged
    ]
    assert len(names) == 2, names  # both workers served after the fail-over
    for process in (*workers, *gateways, second):
        assert process.terminate() == 0, process.lines[-20:]


def _figure_3_6_after_the_fail_over(client: httpx.Client) -> None:
    """The triggers registered with the dead leader fire on the new one: a greeting, then a fall
    (drive there, ask, nobody answers: aborted) and the call for help it leads to."""

    def ended(label: str) -> dict[str, Any] | None:
        response = client.get("/transactions")
        assert response.status_code == 200, response.text
        found = [tx for tx in response.json() if tx["label"] == label]
        return found[0] if found and found[0]["state"] not in ("queued", "running") else None

    for event, label in (("PersonDetected", "greet"), ("PersonFall", "help")):  # one after the other
        payload = {"person": "visitor"} if event == "PersonDetected" else {"x_cm": 700.0, "y_cm": 300.0}
        response = client.post("/events", json={"type": event, "payload": payload})
        assert response.status_code == 202, response.text
        done = _until(lambda label=label: ended(label), 60, f"the {label} transaction ended")
        assert done["state"] == "finished", done
    fall = ended("fall")
    assert fall is not None and fall["state"] == "aborted" and "LoomoWaitForUserResponse" in fall["reason"]


def _leased(seq: int, resource: str, holder: str, generation: int) -> dict[str, Any]:
    lease = {"resource_id": resource, "holder": holder, "epoch": (generation << 32) + seq, "priority": 5}
    return {"id": seq, "type": "resource.leased", "payload": {"lease": lease}}


def _freed(seq: int, resource: str, holder: str) -> dict[str, Any]:
    return {"id": seq, "type": "resource.freed", "payload": {"resource_id": resource, "holder": holder}}


_VOICE = {
    "id": 0,
    "type": "resource.registered",
    "payload": {"resource": {"id": "v", "sharing": "exclusive"}},
}
_SENSORS = {"id": 0, "type": "resource.registered", "payload": {"resource": {"id": "s", "sharing": "shared"}}}


@pytest.mark.parametrize(
    ("events", "twice"),
    [
        pytest.param(
            [_leased(1, "v", "tx-1", 1), _freed(2, "v", "tx-1"), _leased(3, "v", "tx-2", 1)], 0, id="in-turn"
        ),
        pytest.param([_leased(1, "v", "tx-1", 1), _leased(2, "v", "tx-2", 1)], 1, id="held-twice"),
        pytest.param(
            [_leased(1, "v", "tx-1", 1), _leased(2, "v", "tx-2", 2)], 0, id="fenced-by-a-new-leader"
        ),
        pytest.param(
            [
                _leased(1, "v", "tx-1", 1),
                _leased(2, "v", "tx-2", 2),
                _freed(3, "v", "tx-2"),
                _leased(4, "v", "tx-3", 1),
            ],
            1,
            id="granted-by-a-deposed-leader",
        ),
        pytest.param([_leased(1, "s", "tx-1", 1), _leased(2, "s", "tx-2", 1)], 0, id="shared"),
    ],
)
def test_the_lease_check_finds_a_resource_leased_twice_at_once(events, twice):
    found, _ = _exclusive_leases([_VOICE, _SENSORS, *events])
    assert len(found) == twice, found
