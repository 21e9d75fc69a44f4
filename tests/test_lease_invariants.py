"""Property-based and stateful tests of the resource service's leases and heartbeats.

A reference model (holders, epochs, priorities, online state) follows every
call; after each step the service must agree with it. Checked: an exclusive
resource never has two holders, acquire/take are all or nothing, a failing
call changes nothing (state and events), shared resources accept many
holders, double frees raise, every new exclusive lease increments the epoch,
a displaced (or freed) holder's lease is refused by ``check_lease``, and
resources go offline exactly when their robot's last heartbeat is more than
``heartbeat_timeout`` old at a check.
"""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.stateful import initialize, invariant, precondition, rule

from txrobot.services.exceptions import (
    InvalidArgument,
    LeaseNotHeld,
    PriorityTooLow,
    ResourceUnavailable,
    ServiceError,
    StaleLease,
    UnknownResource,
)
from txrobot.services.resource import ResourceConfig, ResourceService
from txrobot.shared.bus import InProcessBus
from txrobot.shared.clock import ManualClock
from txrobot.shared.models import Lease, Resource, ResourceState, Sharing

from _machines import AsyncMachine

TIMEOUT = 3.0
CHECK_INTERVAL = 0.25
ROBOTS = ("loomo-1", "loomo-2")
KINDS = {
    "base": ("LoomoBase", Sharing.EXCLUSIVE),
    "voice": ("LoomoVoice", Sharing.EXCLUSIVE),
    "sensors": ("LoomoSensors", Sharing.SHARED),
}
RIDS = tuple(f"{robot}.{name}" for robot in ROBOTS for name in KINDS)
UNKNOWN = "loomo-9.base"
HOLDERS = ("alice", "bob", "carol")

resource_ids = st.lists(st.sampled_from([*RIDS, *RIDS, UNKNOWN]), max_size=4)
holders = st.sampled_from(HOLDERS)
priorities = st.integers(min_value=0, max_value=4)
#: Dyadic steps keep the clock's float arithmetic exact, so boundaries are hit exactly.
steps = st.sampled_from([0.25, 0.5, 1.0, 1.25, 2.0, 2.75, 3.0, 3.25])


def robot_of(rid: str) -> str:
    return rid.split(".", 1)[0]


def sharing_of(rid: str) -> Sharing:
    return KINDS[rid.split(".", 1)[1]][1]


def resources_of(robot: str) -> list[Resource]:
    return [
        Resource(id=f"{robot}.{name}", robot=robot, kind=kind, sharing=sharing)
        for name, (kind, sharing) in KINDS.items()
    ]


def key(lease: Lease) -> tuple[str, str, int, int]:
    return (lease.resource_id, lease.holder, lease.epoch, lease.priority)


def make_service() -> tuple[ManualClock, InProcessBus, ResourceService]:
    clock = ManualClock()
    bus = InProcessBus(clock)
    config = ResourceConfig(heartbeat_timeout=TIMEOUT, check_interval=CHECK_INTERVAL)
    return clock, bus, ResourceService(bus, clock=clock, config=config)


async def snapshot(svc: ResourceService) -> tuple[list[dict], list[dict]]:
    """Everything a caller can observe of the service's state."""
    resources = [r.model_dump(mode="json") for r in await svc.list_resources()]
    leases = sorted((lease.model_dump(mode="json") for lease in await svc.leases()), key=str)
    return resources, leases


class LeaseMachine(AsyncMachine):
    """Random acquire / take / free / free_all / reclaim / heartbeat / clock steps against a model."""

    @initialize()
    def setup(self) -> None:
        self.clock, self.bus, self.svc = make_service()
        self.events = self.bus.subscribe("**", maxsize=100_000, owner=None)
        self.displaced = self.bus.subscribe("lease.displaced", maxsize=100_000, owner=None)
        for robot in ROBOTS:
            self.run(self.svc.register_robot(robot, resources_of(robot)))
        # resource id -> holder -> (epoch, priority)
        self.held: dict[str, dict[str, tuple[int, int]]] = {rid: {} for rid in RIDS}
        self.epoch = dict.fromkeys(RIDS, 0)
        self.online = dict.fromkeys(ROBOTS, True)
        self.last = dict.fromkeys(ROBOTS, 0.0)
        self.issued: list[Lease] = []

    # -- model helpers ---------------------------------------------------

    def drain(self) -> None:
        while self.events.get_nowait() is not None:
            pass

    def expected_errors(self, holder: str, rids: list[str], take_priority: int | None) -> set[type]:
        """Every error the spec allows for this request (empty: it must succeed)."""
        ids = list(dict.fromkeys(rids))
        if not ids:
            return {InvalidArgument}
        errors: set[type] = set()
        if UNKNOWN in ids:
            errors.add(UnknownResource)
        known = [rid for rid in ids if rid != UNKNOWN]
        if any(not self.online[robot_of(rid)] for rid in known):
            errors.add(ResourceUnavailable)
        others = [
            prio
            for rid in known
            if sharing_of(rid) is Sharing.EXCLUSIVE
            for other, (_, prio) in self.held[rid].items()
            if other != holder
        ]
        if take_priority is None and others:
            errors.add(ResourceUnavailable)
        if take_priority is not None and any(prio >= take_priority for prio in others):
            errors.add(PriorityTooLow)
        return errors

    def grant(self, holder: str, rids: list[str], priority: int) -> list[Lease]:
        granted = []
        for rid in dict.fromkeys(rids):
            if holder in self.held[rid]:
                epoch = self.held[rid][holder][0]
            else:
                if sharing_of(rid) is Sharing.EXCLUSIVE:
                    self.epoch[rid] += 1
                epoch = self.epoch[rid]
            self.held[rid][holder] = (epoch, priority)
            granted.append(Lease(resource_id=rid, holder=holder, epoch=epoch, priority=priority))
        return granted

    def call_failing(self, coro: Coroutine[Any, Any, Any], allowed: set[type]) -> None:
        """Run a call the model says must fail; it must change nothing."""
        before = self.run(snapshot(self.svc))
        self.drain()
        with pytest.raises(ServiceError) as info:
            self.run(coro)
        assert isinstance(info.value, tuple(allowed)), f"raised {info.value!r}, expected one of {allowed}"
        assert self.run(snapshot(self.svc)) == before
        assert self.events.get_nowait() is None, "a failing call published an event"

    # -- rules -----------------------------------------------------------

    @rule(holder=holders, rids=resource_ids, priority=priorities)
    def acquire(self, holder: str, rids: list[str], priority: int) -> None:
        errors = self.expected_errors(holder, rids, take_priority=None)
        if errors:
            self.call_failing(self.svc.acquire(holder, rids, priority), errors)
            return
        granted = self.run(self.svc.acquire(holder, rids, priority))
        expected = self.grant(holder, rids, priority)
        assert [key(lease) for lease in granted] == [key(lease) for lease in expected]
        self.issued.extend(granted)

    @rule(holder=holders, rids=resource_ids, priority=priorities)
    def take(self, holder: str, rids: list[str], priority: int) -> None:
        errors = self.expected_errors(holder, rids, take_priority=priority)
        if errors:
            self.call_failing(self.svc.take(holder, rids, priority), errors)
            return
        victims = set()
        for rid in dict.fromkeys(rids):
            if sharing_of(rid) is Sharing.EXCLUSIVE:
                for other in [h for h in self.held[rid] if h != holder]:
                    epoch, prio = self.held[rid].pop(other)
                    victims.add((rid, other, epoch, prio))
        granted, displaced = self.run(self.svc.take(holder, rids, priority))
        expected = self.grant(holder, rids, priority)
        assert [key(lease) for lease in granted] == [key(lease) for lease in expected]
        assert {key(lease) for lease in displaced} == victims
        told = set()
        while (event := self.displaced.get_nowait()) is not None:
            lease = event.payload["lease"]
            told.add((lease["resource_id"], lease["holder"], event.payload["by"]))
        assert told == {(rid, other, holder) for rid, other, _, _ in victims}
        new_epochs = {lease.resource_id: lease.epoch for lease in granted}
        for lease in displaced:
            assert new_epochs[lease.resource_id] > lease.epoch
            with pytest.raises(StaleLease, match="is not current"):
                self.run(self.svc.check_lease(lease))
        self.issued.extend(granted)

    @rule(holder=holders, rids=st.lists(st.sampled_from([*RIDS, UNKNOWN]), max_size=3))
    def free(self, holder: str, rids: list[str]) -> None:
        if any(rid == UNKNOWN or holder not in self.held[rid] for rid in rids):
            self.call_failing(self.svc.free(holder, rids), {LeaseNotHeld})
            return
        self.run(self.svc.free(holder, rids))
        for rid in dict.fromkeys(rids):
            del self.held[rid][holder]

    @rule(holder=holders)
    def free_all(self, holder: str) -> None:
        mine = sorted(rid for rid in RIDS if holder in self.held[rid])
        assert sorted(self.run(self.svc.free_all(holder))) == mine
        for rid in mine:
            del self.held[rid][holder]
        assert self.run(self.svc.free_all(holder)) == []

    @rule(alive=st.frozensets(holders), scope=st.none() | st.frozensets(holders))
    def reclaim(self, alive: frozenset[str], scope: frozenset[str] | None) -> None:
        """Leases of holders not alive (and in scope, if given) are freed, no others."""
        orphans = {
            (rid, h)
            for rid in RIDS
            for h in self.held[rid]
            if h not in alive and (scope is None or h in scope)
        }
        freed = self.run(self.svc.reclaim(alive, scope=scope))
        assert {(lease.resource_id, lease.holder) for lease in freed} == orphans
        for rid, holder in orphans:
            del self.held[rid][holder]

    @rule(robot=st.sampled_from(ROBOTS))
    def heartbeat(self, robot: str) -> None:
        self.run(self.svc.heartbeat(robot))
        self.last[robot] = self.clock.now()
        self.online[robot] = True

    @rule(robot=st.sampled_from(ROBOTS), unregister_first=st.booleans())
    def register_again(self, robot: str, unregister_first: bool) -> None:
        """Re-registering keeps leases and epochs; unregistering first ends the leases but not the epochs."""
        if unregister_first:
            self.run(self.svc.unregister_robot(robot))
            for rid in RIDS:
                if robot_of(rid) == robot:
                    self.held[rid].clear()
        self.run(self.svc.register_robot(robot, resources_of(robot)))
        self.last[robot] = self.clock.now()
        self.online[robot] = True

    @rule(seconds=steps)
    def advance_and_check(self, seconds: float) -> None:
        self.run(self.clock.advance(seconds))
        self.expect_check()

    @precondition(lambda self: any(self.last[r] + TIMEOUT > self.clock.now() for r in ROBOTS))
    @rule(robot=st.sampled_from(ROBOTS))
    def check_at_the_boundary(self, robot: str) -> None:
        """At exactly timeout after the last heartbeat the robot is still online; just after, offline."""
        boundary = self.last[robot] + TIMEOUT
        if boundary <= self.clock.now():
            return
        self.run(self.clock.advance(boundary - self.clock.now()))
        assert self.clock.now() == boundary
        self.expect_check()
        assert self.online[robot]
        self.run(self.clock.advance(CHECK_INTERVAL))
        self.expect_check()
        assert not self.online[robot]

    def expect_check(self) -> None:
        now = self.clock.now()
        going = {r for r in ROBOTS if self.online[r] and now - self.last[r] > TIMEOUT}
        gone = self.run(self.svc.check_heartbeats())
        assert sorted(gone) == sorted(rid for rid in RIDS if robot_of(rid) in going)
        for robot in going:
            self.online[robot] = False

    # -- invariants ------------------------------------------------------

    @invariant()
    def service_matches_model(self) -> None:
        if not hasattr(self, "svc"):
            return
        for resource in self.run(self.svc.list_resources()):
            rid = resource.id
            if resource.sharing is Sharing.EXCLUSIVE:
                assert len(resource.holders) <= 1, f"{rid} has holders {resource.holders}"
            assert sorted(resource.holders) == sorted(self.held[rid])
            assert resource.epoch == self.epoch[rid]
            expected = ResourceState.ONLINE if self.online[resource.robot] else ResourceState.OFFLINE
            assert resource.state is expected
        leases = {key(lease) for lease in self.run(self.svc.leases())}
        model = {(rid, h, e, p) for rid in RIDS for h, (e, p) in self.held[rid].items()}
        assert leases == model
        resources, snapshot_leases = self.run(self.svc.snapshot())
        listed = self.run(self.svc.list_resources())
        assert [r.model_dump() for r in resources] == [r.model_dump() for r in listed]
        assert {key(lease) for lease in snapshot_leases} == model

    @invariant()
    def only_current_leases_pass_the_check(self) -> None:
        if not hasattr(self, "svc"):
            return
        for lease in self.issued:
            current = self.held[lease.resource_id].get(lease.holder, (None,))[0] == lease.epoch
            if current:
                self.run(self.svc.check_lease(lease))
            else:
                with pytest.raises(StaleLease):
                    self.run(self.svc.check_lease(lease))


LeaseMachine.TestCase.settings = settings(max_examples=200, stateful_step_count=50, deadline=None)
TestLeaseMachine = LeaseMachine.TestCase


# -- flat properties ------------------------------------------------------


@given(count=st.integers(min_value=2, max_value=8), priority=priorities)
def test_a_shared_resource_accepts_many_holders(count: int, priority: int) -> None:
    """Any number of holders lease a shared resource at once; its epoch does not move."""

    async def scenario() -> None:
        _, _, svc = make_service()
        await svc.register_robot("loomo-1", resources_of("loomo-1"))
        names = [f"h{i}" for i in range(count)]
        for name in names:
            await svc.acquire(name, ["loomo-1.sensors"], priority)
        shared = await svc.get("loomo-1.sensors")
        assert sorted(shared.holders) == sorted(names)
        assert shared.epoch == 0
        for lease in await svc.leases():
            await svc.check_lease(lease)

    asyncio.run(scenario())


@given(rids=st.lists(st.sampled_from(RIDS), min_size=1, max_size=4), blocked=st.sampled_from(RIDS))
def test_a_failed_acquire_of_a_set_changes_nothing(rids: list[str], blocked: str) -> None:
    """If one exclusive resource of the set is held by another, nothing of the set is leased."""

    async def scenario() -> None:
        _, _, svc = make_service()
        for robot in ROBOTS:
            await svc.register_robot(robot, resources_of(robot))
        await svc.acquire("bob", [blocked], 1)
        before = await snapshot(svc)
        if sharing_of(blocked) is Sharing.EXCLUSIVE and blocked in rids:
            with pytest.raises(ResourceUnavailable, match="is leased by"):
                await svc.acquire("alice", [*rids, blocked], 1)
            assert await snapshot(svc) == before
            assert await svc.leases(holder="alice") == []
        else:
            await svc.acquire("alice", rids, 1)
            assert {lease.resource_id for lease in await svc.leases(holder="alice")} == set(rids)

    asyncio.run(scenario())


def test_double_free_raises_and_changes_nothing() -> None:
    """Freeing a set twice raises LeaseNotHeld the second time and leaves every lease as it was."""

    async def scenario() -> None:
        _, _, svc = make_service()
        await svc.register_robot("loomo-1", resources_of("loomo-1"))
        await svc.acquire("alice", ["loomo-1.base", "loomo-1.voice"], 1)
        await svc.acquire("bob", ["loomo-1.sensors"], 1)
        await svc.free("alice", ["loomo-1.base"])
        before = await snapshot(svc)
        with pytest.raises(LeaseNotHeld, match=r"holds no lease of 'loomo-1\.base'"):
            await svc.free("alice", ["loomo-1.voice", "loomo-1.base"])
        assert await snapshot(svc) == before
        assert [lease.resource_id for lease in await svc.leases(holder="alice")] == ["loomo-1.voice"]

    asyncio.run(scenario())


@given(rounds=st.lists(st.sampled_from(["acquire", "take"]), min_size=1, max_size=12))
def test_epochs_strictly_increase_per_exclusive_resource(rounds: list[str]) -> None:
    """Each new holder of an exclusive resource gets a larger epoch than every earlier one."""

    async def scenario() -> None:
        _, _, svc = make_service()
        await svc.register_robot("loomo-1", resources_of("loomo-1"))
        seen: list[int] = []
        for index, how in enumerate(rounds):
            holder = f"h{index}"
            if how == "take":
                granted, _ = await svc.take(holder, ["loomo-1.base"], index + 1)
            else:
                await svc.free_all(f"h{index - 1}")
                granted = await svc.acquire(holder, ["loomo-1.base"], index + 1)
            seen.append(granted[0].epoch)
        assert seen == sorted(set(seen))
        assert (await svc.get("loomo-1.base")).epoch == seen[-1]

    asyncio.run(scenario())


def test_epochs_keep_increasing_after_a_robot_re_registers() -> None:
    """A robot that unregisters and registers again must not restart its resources' epochs.

    Robot nodes fence commands by epoch only (an epoch not older than the newest
    seen is accepted), so reusing epoch 1 lets an old holder's late command
    through and makes the robot refuse the new holder's commands.
    """

    async def scenario() -> None:
        _, _, svc = make_service()
        await svc.register_robot("loomo-1", resources_of("loomo-1"))
        first = (await svc.acquire("alice", ["loomo-1.base"], 1))[0]
        await svc.unregister_robot("loomo-1")
        await svc.register_robot("loomo-1", resources_of("loomo-1"))
        second = (await svc.acquire("bob", ["loomo-1.base"], 1))[0]
        assert second.epoch > first.epoch, f"epoch restarted: {first.epoch} then {second.epoch}"

    asyncio.run(scenario())


@given(
    beats=st.lists(st.sampled_from([0.25, 0.5, 1.0, 2.0, 2.75, 3.0]), max_size=5),
    offset=st.sampled_from([0.0, 0.0625, 0.125, 0.1875]),
)
def test_the_checker_takes_a_silent_robot_offline_within_one_interval_after_the_timeout(
    beats: list[float], offset: float
) -> None:
    """With the service started, a robot goes offline no earlier than timeout after its last
    heartbeat and no later than timeout + check_interval."""

    async def scenario() -> None:
        clock, _, svc = make_service()
        await clock.advance(offset)
        await svc.register_robot("loomo-1", resources_of("loomo-1"))
        await svc.start()
        try:
            for gap in beats:
                await clock.advance(gap)
                await svc.heartbeat("loomo-1")
            last = clock.now()
            step = 1 / 64
            went = None
            while went is None and clock.now() < last + TIMEOUT + 2 * CHECK_INTERVAL:
                await clock.advance(step)
                if (await svc.get("loomo-1.base")).state is ResourceState.OFFLINE:
                    went = clock.now()
            assert went is not None, "the robot never went offline"
            assert last + TIMEOUT < went <= last + TIMEOUT + CHECK_INTERVAL + step
        finally:
            await svc.stop()

    asyncio.run(scenario())
