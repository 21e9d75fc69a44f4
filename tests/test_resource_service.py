"""Resource service: registration, heartbeats, leases, fencing, bad input."""

from __future__ import annotations

import asyncio

import pytest

from txrobot.services.exceptions import (
    DuplicateId,
    InvalidArgument,
    LeaseNotHeld,
    PriorityTooLow,
    ResourceUnavailable,
    StaleLease,
    UnknownResource,
    UnknownResourceKind,
    UnknownRobot,
)
from txrobot.services.parameters import ParameterService, default_parameters
from txrobot.services.resource import ResourceConfig, ResourceService
from txrobot.shared.bus import InProcessBus
from txrobot.shared.clock import ManualClock
from txrobot.shared.models import Resource, ResourceState, Sharing
from txrobot.twin import FakeLoomo


def loomo(robot: str) -> list[Resource]:
    return FakeLoomo(robot).resources()


@pytest.fixture
def clock():
    return ManualClock()


@pytest.fixture
def bus(clock):
    return InProcessBus(clock)


@pytest.fixture
async def svc(bus, clock):
    service = ResourceService(
        bus, clock=clock, config=ResourceConfig(heartbeat_timeout=3.0, check_interval=0.5)
    )
    await service.register_robot("loomo-1", loomo("loomo-1"))
    await service.register_robot("loomo-2", loomo("loomo-2"))
    return service


async def snapshot(svc):
    return [r.model_dump() for r in await svc.list_resources()], [
        lease.model_dump() for lease in await svc.leases()
    ]


async def test_registered_resources_are_online_and_grouped_by_robot(svc):
    robots = await svc.robots()
    assert robots["loomo-1"] == [f"loomo-1-{s}" for s in ("base", "voice", "head", "display", "sensors")]
    assert all(r.state is ResourceState.ONLINE for r in await svc.list_resources())
    sensors = await svc.get("loomo-1-sensors")
    assert sensors.sharing is Sharing.SHARED and sensors.kind == "LoomoSensors"


@pytest.mark.parametrize(
    ("resources", "error", "match"),
    [
        pytest.param(
            [{"id": "x", "kind": "Laser", "sharing": "exclusive"}],
            UnknownResourceKind,
            "Laser",
            id="unknown-kind",
        ),
        pytest.param(
            [{"id": "x", "kind": "LoomoSensors", "sharing": "exclusive"}],
            InvalidArgument,
            "shared",
            id="wrong-sharing",
        ),
        pytest.param([], InvalidArgument, "no resources", id="empty"),
        pytest.param(
            [{"id": "bad id!", "kind": "LoomoBase", "sharing": "exclusive"}],
            InvalidArgument,
            "invalid",
            id="bad-id",
        ),
        pytest.param(
            [{"id": "loomo-1-base", "kind": "LoomoBase", "sharing": "exclusive"}],
            DuplicateId,
            "belongs",
            id="stolen-id",
        ),
        pytest.param(
            [{"id": "x", "kind": "LoomoBase", "sharing": "exclusive"}] * 2,
            DuplicateId,
            "twice",
            id="listed-twice",
        ),
        pytest.param(
            [{"id": "x", "kind": "LoomoBase", "sharing": "sometimes"}],
            InvalidArgument,
            "sharing",
            id="bad-enum",
        ),
    ],
)
async def test_bad_registration_is_refused_and_changes_nothing(svc, resources, error, match):
    before = await snapshot(svc)
    with pytest.raises(error, match=match):
        await svc.register_robot("loomo-3", resources)
    assert await snapshot(svc) == before
    assert "loomo-3" not in await svc.robots()


async def test_robot_id_must_be_topic_safe(svc):
    with pytest.raises(InvalidArgument, match="robot"):
        await svc.register_robot("loomo.3", loomo("loomo-3"))


async def test_resources_go_offline_only_after_the_timeout(svc, clock, bus):
    events = bus.subscribe("resource.*")
    await clock.advance(3.0)
    assert await svc.check_heartbeats() == []  # exactly at the timeout: still online
    await svc.heartbeat("loomo-1")
    await clock.advance(0.01)
    offline = await svc.check_heartbeats()
    assert sorted(offline) == sorted(r.id for r in loomo("loomo-2"))
    assert (await svc.get("loomo-1-base")).state is ResourceState.ONLINE
    assert {
        e.payload["resource"]["id"]
        for e in [events.get_nowait() for _ in range(events.qsize())]
        if e.type == "resource.offline"
    } == set(offline)


async def test_heartbeat_brings_offline_resources_back(svc, clock, bus):
    await clock.advance(5)
    await svc.check_heartbeats()
    events = bus.subscribe("resource.online")
    await svc.heartbeat("loomo-2")
    assert (await svc.get("loomo-2-base")).state is ResourceState.ONLINE
    assert events.qsize() == 5


async def test_checker_task_detects_within_timeout_plus_one_tick(bus, clock):
    svc = ResourceService(bus, clock=clock, config=ResourceConfig(heartbeat_timeout=1.0, check_interval=0.25))
    await svc.register_robot("loomo-1", loomo("loomo-1"))
    await svc.start()
    try:
        await clock.advance(1.0)
        assert (await svc.get("loomo-1-base")).state is ResourceState.ONLINE
        await clock.advance(0.25)
        assert (await svc.get("loomo-1-base")).state is ResourceState.OFFLINE
    finally:
        await svc.stop()
        await svc.stop()


async def test_a_stall_of_this_process_is_not_held_against_the_robots(bus, clock):
    """Regression: a stalled event loop woke the checker before the robots' queued heartbeats
    were read, and took healthy robots offline (test_each_step_is_an_event_on_the_bus in CI)."""
    svc = ResourceService(bus, clock=clock, config=ResourceConfig(heartbeat_timeout=1.0, check_interval=0.25))
    await svc.register_robot("loomo-1", loomo("loomo-1"))
    events = bus.subscribe("resource.offline")
    await svc.start()
    try:
        await clock.advance(0.0)  # the checker is asleep
        await clock.stall(1.5)  # the checker wakes late, before the beat below is read
        await svc.heartbeat("loomo-1")
        await clock.advance(0.25)
        assert (await svc.get("loomo-1-base")).state is ResourceState.ONLINE
        assert events.qsize() == 0
    finally:
        await svc.stop()


async def test_a_robot_silent_through_a_stall_still_goes_offline(bus, clock):
    svc = ResourceService(bus, clock=clock, config=ResourceConfig(heartbeat_timeout=1.0, check_interval=0.25))
    await svc.register_robot("loomo-1", loomo("loomo-1"))
    await svc.start()
    try:
        await clock.advance(0.0)  # the checker is asleep
        await clock.stall(1.5)
        assert (await svc.get("loomo-1-base")).state is ResourceState.ONLINE  # one interval's grace
        await clock.advance(0.25)
        assert (await svc.get("loomo-1-base")).state is ResourceState.OFFLINE
    finally:
        await svc.stop()


async def test_heartbeat_timeout_follows_the_parameter_server(bus, clock):
    params = ParameterService(bus, default_parameters())
    svc = ResourceService(bus, clock=clock)
    await svc.start(parameters=bus)
    try:
        await params.set("heartbeat.timeout", 7.5)
        await asyncio.sleep(0)
        assert svc.config.heartbeat_timeout == 7.5
    finally:
        await svc.stop()


async def test_unknown_robot_heartbeat_is_an_error(svc):
    with pytest.raises(UnknownRobot):
        await svc.heartbeat("ghost")


async def test_acquire_is_all_or_nothing(svc):
    await svc.acquire("a", ["loomo-1-base"], 1)
    before = await snapshot(svc)
    with pytest.raises(ResourceUnavailable, match="loomo-1-base"):
        await svc.acquire("b", ["loomo-1-voice", "loomo-1-base"], 1)
    assert await snapshot(svc) == before


async def test_acquire_refuses_offline_and_unknown_resources(svc, clock):
    await svc.heartbeat("loomo-1")
    await clock.advance(3.5)
    await svc.heartbeat("loomo-1")
    await svc.check_heartbeats()
    with pytest.raises(ResourceUnavailable, match="offline"):
        await svc.acquire("a", ["loomo-2-base"], 1)
    with pytest.raises(UnknownResource):
        await svc.acquire("a", ["nope"], 1)
    with pytest.raises(InvalidArgument, match="at least one"):
        await svc.acquire("a", [], 1)
    with pytest.raises(InvalidArgument, match="list"):
        await svc.acquire("a", "loomo-1-base", 1)


async def test_shared_resources_take_many_holders(svc):
    await svc.acquire("a", ["loomo-1-sensors"], 1)
    await svc.acquire("b", ["loomo-1-sensors"], 1)
    assert (await svc.get("loomo-1-sensors")).holders == ["a", "b"]


async def test_take_displaces_lower_priority_and_fences_its_epoch(svc, bus):
    displaced_events = bus.subscribe("lease.displaced")
    (old,) = await svc.acquire("low", ["loomo-1-base"], 1)
    granted, displaced = await svc.take("high", ["loomo-1-base"], 5)
    assert [lease.holder for lease in displaced] == ["low"]
    assert granted[0].epoch > old.epoch
    assert (await svc.get("loomo-1-base")).holders == ["high"]
    with pytest.raises(StaleLease):
        await svc.check_lease(old)
    await svc.check_lease(granted[0])
    event = displaced_events.get_nowait()
    assert event.payload["lease"]["holder"] == "low" and event.payload["by"] == "high"


@pytest.mark.parametrize("priority", [pytest.param(5, id="equal"), pytest.param(9, id="higher")])
async def test_take_never_displaces_equal_or_higher_priority(svc, priority):
    await svc.acquire("holder", ["loomo-1-base"], priority)
    before = await snapshot(svc)
    with pytest.raises(PriorityTooLow):
        await svc.take("challenger", ["loomo-1-base", "loomo-1-voice"], 5)
    assert await snapshot(svc) == before


async def test_double_free_is_an_error_and_changes_nothing(svc):
    await svc.acquire("a", ["loomo-1-base", "loomo-1-voice"], 1)
    await svc.free("a", ["loomo-1-base"])
    before = await snapshot(svc)
    with pytest.raises(LeaseNotHeld, match="loomo-1-base"):
        await svc.free("a", ["loomo-1-voice", "loomo-1-base"])
    assert await snapshot(svc) == before
    assert await svc.free_all("a") == ["loomo-1-voice"]
    assert await svc.free_all("a") == []


async def test_reclaim_frees_leases_of_vanished_holders(svc):
    await svc.acquire("alive", ["loomo-1-base"], 1)
    await svc.acquire("gone", ["loomo-2-base", "loomo-2-sensors"], 1)
    reclaimed = await svc.reclaim({"alive"})
    assert sorted(lease.resource_id for lease in reclaimed) == ["loomo-2-base", "loomo-2-sensors"]
    assert [lease.holder for lease in await svc.leases()] == ["alive"]


async def test_reregistration_keeps_epochs_and_drops_missing_resources(svc):
    await svc.acquire("a", ["loomo-1-base"], 1)
    epoch = (await svc.get("loomo-1-base")).epoch
    await svc.register_robot("loomo-1", [r for r in loomo("loomo-1") if r.kind != "LoomoHead"])
    assert (await svc.get("loomo-1-base")).epoch == epoch
    assert (await svc.get("loomo-1-base")).holders == ["a"]
    with pytest.raises(UnknownResource):
        await svc.get("loomo-1-head")


async def test_unregister_removes_resources(svc):
    await svc.unregister_robot("loomo-2")
    assert "loomo-2" not in await svc.robots()
    with pytest.raises(UnknownRobot):
        await svc.unregister_robot("loomo-2")


def test_config_must_be_positive(bus):
    with pytest.raises(InvalidArgument, match="positive"):
        ResourceService(bus, config=ResourceConfig(heartbeat_timeout=0))
