"""A robot node process killed mid-task, with a second node that keeps working.

Both robots are real ``txrobot node`` processes speaking Thrift to the gateway that runs in the test's
event loop. SIGKILL gives the node no chance to say goodbye: the gateway only notices the missing
heartbeats (the test plane's timeout is 0.4 s, checked every 0.05 s).
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from conftest import TOKEN, eventually, fast_config

AUTH = {"Authorization": f"Bearer {TOKEN}"}
HEARTBEAT_TIMEOUT = fast_config().resource.heartbeat_timeout
ROOT = Path(__file__).resolve().parents[1]


def node_secret(robot: str) -> str:
    """The secret the node processes of this module present (configured by ``_node_secrets``)."""
    return f"{robot}-test-secret-0123456789"


@pytest.fixture(autouse=True)
def _node_secrets(plane) -> None:
    for robot in ("loomo-1", "loomo-2"):
        plane.credentials.configure(robot, node_secret(robot))


class NodeProcess:
    """One ``txrobot node`` subprocess."""

    def __init__(self, robot: str, proc: asyncio.subprocess.Process, stderr: Path) -> None:
        self.robot = robot
        self.proc = proc
        self.stderr = stderr
        self.stdout: list[str] = []

    @classmethod
    async def start(cls, robot: str, gateway_port: int, tmp_path: Path, *, x: float = 0.0) -> NodeProcess:
        stderr = tmp_path / f"{robot}.stderr"
        with stderr.open("wb") as sink:
            proc = await asyncio.create_subprocess_exec(
                sys.executable,
                "-m",
                "txrobot.cli",
                "node",
                "--robot",
                robot,
                "--gateway",
                f"127.0.0.1:{gateway_port}",
                "--time-scale",
                "0.01",
                "--heartbeat",
                "0.05",
                "--x",
                str(x),
                "--connect-timeout",
                "10",
                "--secret",
                node_secret(robot),
                stdout=asyncio.subprocess.PIPE,
                stderr=sink,
                cwd=ROOT,
            )
        return cls(robot, proc, stderr)

    async def registered(self, timeout: float = 20.0) -> str:
        """The node's "registered" line (fails with its stderr if it exits or takes too long)."""
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                raw = await asyncio.wait_for(self.proc.stdout.readline(), deadline - time.monotonic())
            except TimeoutError:
                break
            if not raw:
                break
            line = raw.decode().strip()
            self.stdout.append(line)
            if "registered" in line:
                return line
        raise AssertionError(
            f"node {self.robot} did not register: stdout {self.stdout!r}, stderr {self.stderr.read_text()!r}"
        )

    def kill(self) -> None:
        if self.proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signal.SIGKILL)

    async def reap(self) -> None:
        self.kill()
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.proc.wait(), 5)


def drive(x_cm: float, robot: str | None = None, *, priority: int = 5, label: str = "") -> dict[str, Any]:
    body: dict[str, Any] = {
        "priority": priority,
        "label": label,
        "task_lists": [{"tasks": [{"kind": "LoomoDrive", "parameters": {"x_cm": x_cm, "y_cm": 0.0}}]}],
    }
    if robot:
        body["attributes"] = {"prefer_robot": robot}
    return body


async def get(client: httpx.AsyncClient, path: str) -> Any:
    response = await client.get(path)
    assert response.status_code == 200, response.text
    return response.json()


@pytest.mark.timeout(60)
async def test_a_killed_node_goes_offline_its_transaction_aborts_and_the_other_robot_keeps_working(
    plane, gateway, tmp_path
):
    offline_events = plane.bus.subscribe("resource.offline", maxsize=1000, owner=None)
    nodes: list[NodeProcess] = []
    try:
        nodes = [
            await NodeProcess.start("loomo-1", plane.bridge.port, tmp_path),
            await NodeProcess.start("loomo-2", plane.bridge.port, tmp_path, x=1000.0),
        ]
        lines = await asyncio.gather(*(node.registered() for node in nodes))
        assert all(f"127.0.0.1:{plane.bridge.port}" in line for line in lines), lines
        doomed_node, survivor_node = nodes
        async with httpx.AsyncClient(base_url=gateway.url, timeout=10) as client:
            await _scenario(plane, client, doomed_node, survivor_node, offline_events)

            # A fresh loomo-1 process registers again and gets work again.
            nodes.append(await NodeProcess.start("loomo-1", plane.bridge.port, tmp_path))
            await nodes[-1].registered()
            await eventually(lambda: _online(client, "loomo-1"), timeout=5)
            back = await client.post("/transactions", json=drive(50.0, "loomo-1", label="back"), headers=AUTH)
            assert back.status_code == 201, back.text
            finished = await eventually(lambda: _ended(client, back.json()["id"]), timeout=10)
            assert finished["state"] == "finished", finished
            assert "loomo-1-base" in finished["leased"]
    finally:
        offline_events.close()
        for node in nodes:
            await node.reap()
    assert all(node.proc.returncode is not None for node in nodes)


async def _scenario(plane, client, doomed_node, survivor_node, offline_events) -> None:
    robots = await get(client, "/robots")
    assert sorted((r["id"], r["online"]) for r in robots) == [("loomo-1", True), ("loomo-2", True)]

    # A long drive lands on loomo-1 (1000 s of simulated driving = 10 s), a shorter one on loomo-2.
    long = (
        await client.post("/transactions", json=drive(100_000, "loomo-1", label="long"), headers=AUTH)
    ).json()
    short = (
        await client.post("/transactions", json=drive(1000 + 10_000, "loomo-2", label="short"), headers=AUTH)
    ).json()

    async def running(tx_id: str) -> dict[str, Any] | None:
        tx = await get(client, f"/transactions/{tx_id}")
        return tx if tx["state"] == "running" else None

    long = await eventually(lambda: running(long["id"]), timeout=5)
    short = await eventually(lambda: running(short["id"]), timeout=5)
    assert "loomo-1-base" in long["leased"] and all(r.startswith("loomo-1-") for r in long["leased"])
    assert "loomo-2-base" in short["leased"]
    base = await get(client, "/resources/loomo-1-base")
    assert base["holders"] == [long["id"]] and base["state"] == "online"
    await asyncio.sleep(0.1)  # mid-task: the drive is moving

    # -- SIGKILL the node: no unregister, no result, just silence ----------------------------------------
    doomed_node.kill()
    killed_at = time.monotonic()
    await asyncio.wait_for(doomed_node.proc.wait(), 5)
    assert doomed_node.proc.returncode == -signal.SIGKILL

    async def aborted():
        tx = await get(client, f"/transactions/{long['id']}")
        return tx if tx["state"] == "aborted" else None

    ended = await eventually(aborted, timeout=HEARTBEAT_TIMEOUT + 3)
    noticed_after = time.monotonic() - killed_at
    assert "offline" in ended["reason"] and "loomo-1" in ended["reason"], ended["reason"]
    # Not before the heartbeat timeout (less the last beat's head start), and not much after it.
    assert HEARTBEAT_TIMEOUT - 0.1 <= noticed_after <= HEARTBEAT_TIMEOUT + 2.5, noticed_after

    # Its resources are offline and hold nothing; the survivor's are untouched.
    async def dead_robot_released():
        resources = await get(client, "/resources?robot=loomo-1")
        return resources if all(r["holders"] == [] for r in resources) else None

    resources = await eventually(dead_robot_released, timeout=3)
    assert {r["id"] for r in resources} == {
        f"loomo-1-{part}" for part in ("base", "voice", "head", "display", "sensors")
    }
    assert all(r["state"] == "offline" for r in resources), resources
    robots = {r["id"]: r for r in await get(client, "/robots")}
    assert robots["loomo-1"]["online"] is False and robots["loomo-2"]["online"] is True
    assert all(r["state"] == "online" for r in robots["loomo-2"]["resources"])
    offline = []
    while (event := offline_events.get_nowait()) is not None:
        offline.append(event.payload)
    assert offline and all("loomo-1" in str(payload) for payload in offline), offline
    assert not any("loomo-2" in str(payload) for payload in offline)

    # -- The other robot keeps working --------------------------------------------------------------
    assert (await get(client, f"/transactions/{short['id']}"))["state"] in ("running", "finished")
    done = await eventually(lambda: _ended(client, short["id"]), timeout=10)
    assert done["state"] == "finished", done
    # A new transaction (no preference) can only run on loomo-2 now, and does.
    again = await client.post("/transactions", json=drive(0.0, label="again"), headers=AUTH)
    assert again.status_code == 201, again.text
    finished = await eventually(lambda: _ended(client, again.json()["id"]), timeout=10)
    assert finished["state"] == "finished", finished
    assert "loomo-2-base" in finished["leased"] and not any(
        r.startswith("loomo-1") for r in finished["leased"]
    )
    assert survivor_node.proc.returncode is None
    # The survivor still beats: it stays online well past another heartbeat timeout.
    await asyncio.sleep(HEARTBEAT_TIMEOUT + 0.1)
    assert (await get(client, "/robots/loomo-2"))["online"] is True
    # Nothing is left holding a resource.
    assert all(r["holders"] == [] for r in await get(client, "/resources"))


async def _online(client: httpx.AsyncClient, robot: str) -> bool:
    return (await get(client, f"/robots/{robot}"))["online"] is True


async def _ended(client: httpx.AsyncClient, tx_id: str) -> dict[str, Any] | None:
    tx = await get(client, f"/transactions/{tx_id}")
    return tx if tx["state"] in ("finished", "aborted", "removed") else None
