"""Robot ports side by side (issue 20): a robot registers with any of several ports and may move.

Each gateway process of ``txrobot serve`` has its own robot port on one bus; here the ports are
:class:`RobotBridge` objects on one control plane's bus (the multi-process version is in
tests/test_serve_processes.py). Registrations and heartbeats through a port in another process go
over the bus (:class:`RemoteRobots`), heartbeats batched per round trip.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Sequence

import pytest

from txrobot.services.exceptions import UnknownRobot
from txrobot.services.remote import LEADING_TOPIC, RemoteRobots, RobotsApi, RpcServer, ServiceUnreachable
from txrobot.services.resource import ResourceConfig
from txrobot.services.robots import CONNECTED_TOPIC, RobotBridge
from txrobot.services.transaction import TransactionConfig
from txrobot.shared.bus import InProcessBus
from txrobot.shared.models import Resource, ResourceState, TransactionState
from txrobot.shared.robot.thrift_link import ThriftLink, ThriftUplink
from txrobot.system import ControlPlane, ControlPlaneConfig
from txrobot.twin import FakeLoomo

from conftest import TIME_SCALE, eventually


def _config() -> ControlPlaneConfig:
    # a heartbeat timeout (3 s) longer than a move between ports takes, as in a deployment
    return ControlPlaneConfig(
        resource=ResourceConfig(heartbeat_timeout=3.0, check_interval=0.05),
        transaction=TransactionConfig(tick_interval=0.05),
    )


@pytest.fixture
async def plane() -> AsyncIterator[ControlPlane]:
    async with ControlPlane(config=_config()) as control_plane:
        yield control_plane


async def _port(plane: ControlPlane, name: str, resources: object | None = None) -> RobotBridge:
    bridge = RobotBridge(
        plane.bus,
        resources or plane.resources,  # type: ignore[arg-type]
        credentials=plane.credentials,
        store=plane.store,
        runs=plane,
        name=name,
        reping_interval=0.1,
    )
    await bridge.start()
    return bridge


def _loomo(
    plane: ControlPlane, port: RobotBridge, *fallbacks: RobotBridge, time_scale: float = TIME_SCALE
) -> ThriftLink:
    """loomo-1 over Thrift at ``port``, moving on to ``fallbacks`` when its connection fails."""
    return ThriftLink(
        FakeLoomo("loomo-1", time_scale=time_scale),
        "127.0.0.1",
        port.port,
        fallbacks=[("127.0.0.1", other.port) for other in fallbacks],
        heartbeat_interval=0.05,
        secret=plane.credentials.issue("loomo-1"),
    )


def _talk(words: int) -> dict:
    text = " ".join(["word"] * words)
    return {"priority": 5, "task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": text}}]}]}


async def test_a_robot_moves_to_the_next_port_when_its_port_dies_and_its_running_task_still_reports(plane):
    first, second = await _port(plane, "port-a"), await _port(plane, "port-b")
    connected = plane.bus.subscribe(CONNECTED_TOPIC)
    link = _loomo(plane, first, second, time_scale=0.3)  # about 10 s of speech at the real pace: 3 s
    try:
        await link.start()
        assert (await connected.get(timeout=2)).payload == {"robot": "loomo-1", "port": "port-a"}
        tx = await plane.transactions.register(_talk(30))
        await eventually(lambda: plane.transactions.runs_of("loomo-1"), timeout=5)
        running = plane.transactions.runs_of("loomo-1")

        await first.stop()  # its connections close: the node moves on to port-b and registers there

        assert (await connected.get(timeout=5)).payload == {"robot": "loomo-1", "port": "port-b"}
        assert second.robots == ["loomo-1"]
        assert second._sessions["loomo-1"].runs >= set(running)  # learnt from the scheduler
        done = await plane.transactions.wait(tx.id, timeout=20)
        assert done.state is TransactionState.FINISHED, done.reason  # its result came through port-b
        again = await plane.transactions.register(_talk(1))
        assert (await plane.transactions.wait(again.id, timeout=10)).state is TransactionState.FINISHED
    finally:
        await link.stop()
        await first.stop()
        await second.stop()


async def test_a_port_closes_its_session_of_a_robot_that_registered_with_another_port(plane):
    """The robot lost its connection to port-a only (port-a lives on): port-b serves it alone."""
    first, second = await _port(plane, "port-a"), await _port(plane, "port-b")
    link = _loomo(plane, first, second)
    try:
        await link.start()
        assert first.robots == ["loomo-1"]
        uplink = link.uplink
        assert isinstance(uplink, ThriftUplink)
        uplink._client.close()
        uplink._move_on()
        await eventually(lambda: first.robots == [] and second.robots == ["loomo-1"], timeout=5)
        # its commands are served by port-b alone now: a task runs once
        tx = await plane.transactions.register(_talk(1))
        assert (await plane.transactions.wait(tx.id, timeout=10)).state is TransactionState.FINISHED
        assert first.robots == []
    finally:
        await link.stop()
        await first.stop()
        await second.stop()


class CountingRegistry:
    """The robots part of a resource service that counts its ``heartbeats`` calls."""

    def __init__(self, robots: Sequence[str], *, block: asyncio.Event | None = None) -> None:
        self.known = set(robots)
        self.beats: list[str] = []
        self.calls = 0
        self.block = block

    async def register_robot(
        self, robot: str, resources: Sequence[Resource], *, unreachable: str | None = None
    ) -> list[Resource]:
        self.known.add(robot)
        return list(resources)

    async def heartbeats(self, robots: list[str]) -> list[str]:
        self.calls += 1
        if self.block is not None:
            await self.block.wait()
        self.beats.extend(r for r in robots if r in self.known)
        return [r for r in robots if r not in self.known]

    async def unregister_robot(self, robot: str) -> None:
        self.known.discard(robot)

    async def set_reachable(self, robot: str, reason: str | None) -> None:
        return None


async def test_heartbeats_arriving_during_a_call_go_together_in_the_next_and_each_returns_once_kept():
    bus = InProcessBus()
    gate = asyncio.Event()
    registry = CountingRegistry([f"r{i}" for i in range(50)], block=gate)
    robots = RemoteRobots(bus, timeout=5)
    async with RpcServer(bus, "robots", registry, RobotsApi):
        beats = [asyncio.create_task(robots.heartbeat("r0"))]
        await eventually(lambda: registry.calls == 1)
        beats += [asyncio.create_task(robots.heartbeat(f"r{i}")) for i in range(1, 50)]
        await asyncio.sleep(0.05)
        assert registry.calls == 1  # at most one call in flight
        assert not any(beat.done() for beat in beats)  # none returns before the scheduler has it
        gate.set()
        await asyncio.gather(*beats)
    assert sorted(registry.beats) == sorted(f"r{i}" for i in range(50))
    assert registry.calls == 2  # the first beat alone, then the 49 that came while it was away
    await bus.close()


async def test_an_unknown_robots_beat_fails_alone_and_without_a_server_every_beat_fails():
    bus = InProcessBus()
    registry = CountingRegistry(["loomo-1"])
    robots = RemoteRobots(bus, timeout=0.2)
    async with RpcServer(bus, "robots", registry, RobotsApi):
        known, unknown = await asyncio.gather(
            robots.heartbeat("loomo-1"), robots.heartbeat("ghost"), return_exceptions=True
        )
        assert known is None
        assert isinstance(unknown, UnknownRobot) and unknown.context["robot"] == "ghost"
    with pytest.raises(ServiceUnreachable, match="the robots service did not answer heartbeats"):
        await robots.heartbeat("loomo-1")
    await bus.close()


async def test_resource_heartbeats_beat_the_known_robots_and_name_the_unknown(plane):
    node = FakeLoomo("loomo-1")
    await plane.resources.register_robot("loomo-1", node.resources())
    await plane.resources.set_reachable("loomo-1", None)
    assert await plane.resources.heartbeats(["ghost", "loomo-1", "nobody"]) == ["ghost", "nobody"]
    assert (await plane.resources.get("loomo-1-base")).state is ResourceState.ONLINE


async def test_a_port_registers_and_beats_through_the_remote_robots_proxy(plane):
    """A gateway's port in front of the scheduler's resource service, over the bus."""
    async with RpcServer(plane.bus, "robots", plane.resources, RobotsApi):
        port = await _port(plane, "port-remote", RemoteRobots(plane.bus, timeout=5))
        link = _loomo(plane, port)
        try:
            await link.start()
            await eventually(lambda: plane.resources.unreachable("loomo-1") is None)
            tx = await plane.transactions.register(_talk(1))
            assert (await plane.transactions.wait(tx.id, timeout=10)).state is TransactionState.FINISHED
            # the node's beats reach the service: a robot it forgot registers again through the port
            await plane.resources.unregister_robot("loomo-1")
            await eventually(lambda: "loomo-1" in plane.resources._robots, timeout=5)
        finally:
            await link.stop()
            await port.stop()


async def test_a_heartbeat_call_held_by_a_hung_leader_is_sent_again_to_the_one_that_announces_it_leads():
    """Regression (bench_failover_processes, hang row): the frozen leader, still subscribed, kept
    each batch for the whole beat timeout after the new one served, which missed two lease periods."""
    bus = InProcessBus()
    hung = CountingRegistry(["loomo-1"], block=asyncio.Event())  # never answers
    robots = RemoteRobots(bus, timeout=30, beat_timeout=30)
    async with RpcServer(bus, "robots", hung, RobotsApi):
        beat = asyncio.create_task(robots.heartbeat("loomo-1"))
        await eventually(lambda: hung.calls == 1)
        fresh = CountingRegistry(["loomo-1"])
        async with RpcServer(bus, "robots", fresh, RobotsApi):
            await bus.publish(LEADING_TOPIC, {"term": 2}, source="scheduler")
            async with asyncio.timeout(5):  # not the 30 s the hung one would keep it
                await beat
        assert fresh.beats == ["loomo-1"]
    await robots.aclose()
    await bus.close()
