"""``txrobot status|submit|events|estop`` as real processes against a gateway the test starts.

The gateway runs in the test's event loop, so the CLI runs through
``asyncio.create_subprocess_exec`` and never blocks it.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import sys
from dataclasses import dataclass

import pytest

from txrobot.cli import main
from txrobot.shared.models import ResourceState, TransactionState

from conftest import TOKEN, eventually

TXROBOT = [sys.executable, "-m", "txrobot.cli"]
TALK = {"task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "hello"}}]}]}
DRIVE = {"task_lists": [{"tasks": [{"kind": "LoomoDrive", "parameters": {"location": "kitchen"}}]}]}


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def env(gateway, tmp_path):
    """The CLI's environment: the test gateway's URL, its token only in the state folder's file."""
    state = tmp_path / "cli-state"
    state.mkdir()
    (state / "token").write_text(TOKEN + "\n")
    clean = {k: v for k, v in os.environ.items() if not k.startswith("TXROBOT_")}
    return {**clean, "TXROBOT_URL": gateway.url, "TXROBOT_STATE_DIR": str(state)}


async def txrobot(*args: str, env: dict[str, str], stdin: str | None = None, timeout: float = 20) -> Result:
    process = await asyncio.create_subprocess_exec(
        *TXROBOT,
        *args,
        stdin=asyncio.subprocess.PIPE if stdin is not None else asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
        env=env,
    )
    try:
        out, err = await asyncio.wait_for(
            process.communicate(stdin.encode() if stdin is not None else None), timeout
        )
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
    return Result(process.returncode, out.decode(), err.decode())


def one_line_error(result: Result, code: int = 1) -> str:
    assert result.returncode == code, result
    assert "Traceback" not in result.stderr, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def write_json(tmp_path, name: str, data) -> str:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return str(path)


def closed_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


# -- status ---------------------------------------------------------------------


async def test_status_shows_health_robots_and_counts(env, plane, thrift_loomo):
    await thrift_loomo("loomo-1", x_cm=250, y_cm=250)
    tx = await plane.transactions.register(TALK)
    await eventually(lambda: _ended(plane, tx.id), timeout=3)
    await plane.transactions.register(DRIVE | {"priority": 1})  # runs or queues
    await eventually(lambda: "loomo-1" in plane.world.poses, timeout=3)

    result = await txrobot("status", env=env)
    assert result.returncode == 0, result
    lines = result.stdout.splitlines()
    assert lines[0].startswith(f"gateway       {env['TXROBOT_URL']}  ok")
    assert lines[1] == "robots        1"
    robot = lines[2].split()
    assert robot[:3] == ["loomo-1", "online", "pose"] and robot[3].startswith("x=")
    assert lines[2].endswith("resources 5 (0 leased)") or lines[2].endswith("resources 5 (1 leased)")
    counts = lines[3].split()
    assert counts[0] == "transactions"
    by_state = dict(zip(counts[1::2], map(int, counts[2::2]), strict=True))
    assert set(by_state) == {s.value for s in TransactionState}
    assert by_state["finished"] >= 1 and sum(by_state.values()) == 2


async def _ended(plane, tx_id: str) -> bool:
    return (await plane.transactions.get(tx_id)).state is TransactionState.FINISHED


async def test_status_of_an_unreachable_gateway_is_one_line(env):
    url = f"http://127.0.0.1:{closed_port()}"
    line = one_line_error(await txrobot("status", "--url", url, env=env))
    assert line == f"txrobot status: cannot reach the txrobot gateway at {url}: connection refused"


async def test_a_bad_url_is_a_usage_error(env):
    line = one_line_error(await txrobot("status", "--url", "localhost:8765", env=env), code=2)
    assert "http://" in line


# -- submit ---------------------------------------------------------------------


async def test_submit_one_transaction_prints_its_id(env, plane, tmp_path):
    path = write_json(tmp_path, "tx.json", TALK | {"label": "hello"})
    result = await txrobot("submit", path, env=env)
    assert result.returncode == 0, result
    kind, tx_id, state, label = result.stdout.split()
    assert (kind, state, label) == ("transaction", "queued", "'hello'")
    assert (await plane.transactions.get(tx_id)).label == "hello"


async def test_submit_a_list_of_transactions_and_triggers(env, plane, tmp_path):
    trigger = {"event_type": "PersonDetected", "label": "greet", "transaction": TALK}
    path = write_json(tmp_path, "many.json", [TALK, trigger, DRIVE])
    result = await txrobot("submit", path, env=env)
    assert result.returncode == 0, result
    rows = [line.split() for line in result.stdout.splitlines()]
    assert [row[0] for row in rows] == ["transaction", "trigger", "transaction"]
    assert rows[1][2:4] == ["on", "PersonDetected"]
    assert [t.id for t in await plane.triggers.list()] == [rows[1][1]]
    for row in (rows[0], rows[2]):
        await plane.transactions.get(row[1])


async def test_submit_from_standard_input_with_an_explicit_token(env, plane):
    env = {**env, "TXROBOT_STATE_DIR": "/nonexistent"}
    result = await txrobot("submit", "-", "--token", TOKEN, env=env, stdin=json.dumps(TALK))
    assert result.returncode == 0, result
    assert result.stdout.startswith("transaction  tx-")


async def test_submit_prints_the_servers_message_and_exits_1(env, plane, tmp_path):
    path = write_json(tmp_path, "bad.json", TALK | {"priority": 500})
    line = one_line_error(await txrobot("submit", path, env=env))
    assert line.startswith("txrobot submit: transaction refused: priority 500 is outside 0..100")
    assert await plane.transactions.list() == []

    path = write_json(tmp_path, "second-bad.json", [TALK, {"task_lists": [{"tasks": [{"kind": "Fly"}]}]}])
    result = await txrobot("submit", path, env=env)
    line = one_line_error(result)
    assert "item 2 (transaction) refused" in line and "Fly" in line and "registered before it: tx-" in line
    assert result.stdout.startswith("transaction  tx-")


async def test_submit_without_a_token_says_so(env, tmp_path):
    env = {**env, "TXROBOT_STATE_DIR": str(tmp_path / "empty")}
    line = one_line_error(await txrobot("submit", write_json(tmp_path, "tx.json", TALK), env=env))
    assert "bearer token" in line and "--token" in line


async def test_a_missing_file_or_bad_json_exits_2_with_a_clear_message(tmp_path):
    """No gateway needed: the file is read before anything is sent."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("TXROBOT_")}
    env["TXROBOT_URL"] = f"http://127.0.0.1:{closed_port()}"
    bad = tmp_path / "bad.json"
    bad.write_text('{"task_lists": [}')
    missing = tmp_path / "nope.json"
    bad_json, no_file = await asyncio.gather(
        txrobot("submit", str(bad), env=env), txrobot("submit", str(missing), env=env)
    )
    assert one_line_error(bad_json, code=2) == (
        f"txrobot submit: {bad} is not valid JSON: Expecting value at line 1 column 17"
    )
    assert one_line_error(no_file, code=2) == f"txrobot submit: cannot read {missing}: no such file"


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        pytest.param("[]", "{path} holds an empty list: nothing to submit", id="empty-list"),
        pytest.param(
            "[{}, 3]",
            "item 2 of {path} is a JSON number, not an object (a transaction or a trigger)",
            id="not-an-object",
        ),
        pytest.param(
            '"text"', "{path} is a JSON string, not an object (a transaction or a trigger)", id="a-string"
        ),
        pytest.param(b"\xff\xfe", "cannot read {path}: not UTF-8 text", id="binary"),
        pytest.param(None, "cannot read {path}: it is a directory", id="a-directory"),
    ],
)
def test_unusable_input_exits_2(tmp_path, capsys, monkeypatch, content, expected):
    """The same checks in-process (fast): nothing reaches the (absent) server."""
    monkeypatch.setenv("TXROBOT_URL", f"http://127.0.0.1:{closed_port()}")
    path = tmp_path / "input.json"
    if content is None:
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    assert main(["submit", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == f"txrobot submit: {expected.format(path=path)}\n"


# -- events ---------------------------------------------------------------------


async def start_events(*args: str, env: dict[str, str]) -> asyncio.subprocess.Process:
    """Start ``txrobot events``; returns once it has subscribed."""
    process = await asyncio.create_subprocess_exec(
        *TXROBOT,
        "events",
        *args,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
        env=env,
    )
    line = await asyncio.wait_for(process.stderr.readline(), 15)
    assert line.startswith(b"txrobot events: listening to"), line
    return process


async def finish(process: asyncio.subprocess.Process, timeout: float = 10) -> Result:
    try:
        out, err = await asyncio.wait_for(process.communicate(), timeout)
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
    return Result(process.returncode, out.decode(), err.decode())


async def test_events_prints_a_transactions_events_in_order(env, plane, thrift_loomo):
    await thrift_loomo("loomo-1")
    process = await start_events("transaction.*", "--count", "3", env=env)
    tx = await plane.transactions.register(DRIVE)
    result = await finish(process)
    assert result.returncode == 0, result
    rows = [line.split(maxsplit=4) for line in result.stdout.splitlines()]
    assert [row[2] for row in rows] == ["transaction.queued", "transaction.running", "transaction.finished"]
    assert all(row[3] == "transaction" for row in rows)
    assert [row[4].split()[:3] for row in rows] == [
        [tx.id, state, "p=0"] for state in ("queued", "running", "finished")
    ]
    assert "leased=loomo-1-base" in rows[1][4]
    seqs = [int(row[1]) for row in rows]
    assert seqs == sorted(seqs)


async def test_events_as_json_with_several_topics(env, plane):
    process = await start_events("PersonDetected", "PersonFall", "--count", "2", "--json", env=env)
    await plane.bus.publish("Topic", {"ignored": True})
    await plane.bus.publish("PersonFall", {"x_cm": 1.0})
    await plane.bus.publish("PersonDetected", {"person": "visitor"})
    result = await finish(process)
    assert result.returncode == 0, result
    events = [json.loads(line) for line in result.stdout.splitlines()]
    assert [(e["type"], e["payload"]) for e in events] == [
        ("PersonFall", {"x_cm": 1.0}),
        ("PersonDetected", {"person": "visitor"}),
    ]


async def test_events_stops_cleanly_on_ctrl_c(env, plane):
    process = await start_events(env=env)  # default topic **
    await plane.bus.publish("Topic", {"n": 1})
    line = await asyncio.wait_for(process.stdout.readline(), 10)
    assert line.split()[2:] == [b"Topic", b"-", b'{"n":1}'], line
    process.send_signal(signal.SIGINT)
    result = await finish(process)
    assert result.returncode == 0, result
    assert "Traceback" not in result.stderr


async def test_events_with_a_wrong_token_is_one_line(env):
    line = one_line_error(await txrobot("events", "--token", "wrong", env=env))
    assert line == "txrobot events: the event stream needs a valid bearer token (the token was not accepted)"


async def test_events_of_an_unreachable_gateway_is_one_line(env):
    url = f"http://127.0.0.1:{closed_port()}"
    line = one_line_error(await txrobot("events", "--url", url, env=env))
    assert line.endswith("connection refused")


# -- estop ----------------------------------------------------------------------


async def test_estop_stops_every_robot(env, plane, thrift_loomo):
    await thrift_loomo("loomo-1")
    # Regression (a full run on 2 loaded cores): the registration's ping of the node timed out, the
    # robot was registered offline until the next ping, and the stop found no base to lease.
    await eventually(lambda: _base_online(plane), timeout=10)
    result = await txrobot("estop", env=env)
    assert result.returncode == 0, result
    words = result.stdout.split()
    assert words[:2] == ["emergency", "stop"] and "(priority 101):" in result.stdout
    stop = await plane.transactions.get(words[2])
    assert stop.priority == 101
    assert any(r.startswith("loomo-1") for r in stop.leased) and stop.leased[0] in result.stdout


async def _base_online(plane) -> bool:
    return (await plane.resources.get("loomo-1-base")).state is ResourceState.ONLINE


async def test_estop_with_a_wrong_token_exits_1(env):
    line = one_line_error(await txrobot("estop", "--token", "wrong", env=env))
    assert line.startswith("txrobot estop: a valid bearer token is required")


async def test_events_after_an_id_replays_the_missed_ones(env, plane):
    published = [await plane.bus.publish("PersonDetected", {"i": i}) for i in range(3)]
    process = await start_events("PersonDetected", "--after", str(published[0].seq), "--count", "2", env=env)
    result = await finish(process)
    assert result.returncode == 0, result
    rows = [line.split() for line in result.stdout.splitlines()]
    assert [int(row[1]) for row in rows] == [p.seq for p in published[1:]]
    assert f"resume with --after {published[2].seq}" in result.stderr


async def test_events_reconnects_after_a_gateway_restart_and_prints_what_it_missed(env, plane, gateway):
    process = await start_events("PersonDetected", "--count", "4", "--json", env=env)
    await plane.bus.publish("PersonDetected", {"i": 0})
    assert json.loads(await asyncio.wait_for(process.stdout.readline(), 10))["payload"] == {"i": 0}
    await gateway.stop()
    line = await asyncio.wait_for(process.stderr.readline(), 10)
    assert b"reconnecting" in line, line
    for i in (1, 2):  # published while the gateway is down
        await plane.bus.publish("PersonDetected", {"i": i})
    gateway.config.port = gateway.port
    await gateway.start()
    replayed = [json.loads(await asyncio.wait_for(process.stdout.readline(), 20)) for _ in range(2)]
    await plane.bus.publish("PersonDetected", {"i": 3})
    result = await finish(process, timeout=20)
    assert result.returncode == 0, result
    printed = [e["payload"]["i"] for e in replayed] + [
        json.loads(x)["payload"]["i"] for x in result.stdout.splitlines()
    ]
    assert printed == [1, 2, 3]  # nothing missed, nothing twice
    assert "2 missed events replayed" in result.stderr, result.stderr
