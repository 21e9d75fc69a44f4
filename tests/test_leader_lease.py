"""The leader lease (issue 20) on a real nats-server and PostgreSQL: one leader at a time, fencing, terms.

Periods are short (0.4 s) so the tests stay quick; each test has a lease name of its own, so tests
sharing the module's server never meet.
"""

from __future__ import annotations

import asyncio
import contextlib
import uuid
from collections.abc import AsyncIterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from txrobot.services.leadership import (
    LeaderLease,
    LeadershipError,
    LeaseLost,
    NatsKvLease,
    NotLeader,
    make_leader_lease,
)
from txrobot.services.resource import ResourceService
from txrobot.shared.bus import InProcessBus
from txrobot.twin import FakeLoomo

import _nats
import _postgres

nats_server = _nats.nats_server  # the fixtures, by their names
postgres_server = _postgres.postgres_server
postgres_url = _postgres.postgres_url

PERIOD = 0.4


def _name() -> str:
    return f"l{uuid.uuid4().hex[:12]}"


@pytest.fixture
async def pair(nats_server: str) -> AsyncIterator[tuple[LeaderLease, LeaderLease]]:
    """Two contenders ("a", "b") for one lease, each on a NATS connection of its own."""
    name = _name()
    a = await make_leader_lease(nats_server, name, "a", period=PERIOD)
    b = await make_leader_lease(nats_server, name, "b", period=PERIOD)
    try:
        yield a, b
    finally:
        await a.close()
        await b.close()


async def _stop(task: asyncio.Task[None]) -> None:
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task
    assert task.cancelled(), task  # it did not end on an error of its own


async def test_one_contender_leads_and_the_other_waits(pair):
    a, b = pair
    assert isinstance(a, NatsKvLease)
    term = await a.acquire(timeout=2)
    assert a.is_leader() and a.current_term() == term
    keeper = asyncio.create_task(a.keep())
    try:
        for _ in range(5):  # over two periods: a renews, b never gets it
            assert await b.try_acquire() is None
            await asyncio.sleep(PERIOD / 3)
        assert a.is_leader() and not b.is_leader() and b.current_term() is None
        assert not a.lost.is_set()
    finally:
        await _stop(keeper)


async def test_a_standby_takes_over_within_two_periods_after_the_leader_stops_renewing(pair):
    a, b = pair
    loop = asyncio.get_running_loop()
    first = await a.acquire(timeout=2)
    await a.renew()
    last_renewal = loop.time()  # then a "dies": no more renewals, no release
    second = await b.acquire(timeout=4 * PERIOD)
    took = loop.time() - last_renewal
    assert took < 2 * PERIOD, f"take-over after {took:.3f} s, period {PERIOD} s"
    assert second > first
    assert not a.is_leader()  # its own validity ran out before b could take over
    with pytest.raises(LeaseLost, match="lost the lease"):
        await a.renew()
    assert a.lost.is_set()


async def test_a_released_lease_is_taken_at_once(pair):
    a, b = pair
    first = await a.acquire(timeout=2)
    await a.release()
    assert not a.is_leader() and not a.lost.is_set()
    second = await b.acquire(timeout=PERIOD / 2)
    assert second > first


async def test_a_deposed_leaders_grant_is_refused_and_the_next_term_fences_it_off(pair):
    a, b = pair
    old, new = ResourceService(InProcessBus(), leader=a), ResourceService(InProcessBus(), leader=b)
    term_a = await a.acquire(timeout=2)
    await old.restore(term=term_a)
    await old.register_robot("loomo-1", FakeLoomo("loomo-1").resources())
    [lease_a] = await old.acquire("tx-1", ["loomo-1-base"], priority=5)
    assert lease_a.epoch >> 32 == term_a  # the term is in the epoch

    term_b = await b.acquire(timeout=4 * PERIOD)  # a stopped renewing
    await new.restore(term=term_b)
    await new.register_robot("loomo-1", FakeLoomo("loomo-1").resources())
    with pytest.raises(NotLeader, match="does not lead"):
        await old.acquire("tx-2", ["loomo-1-voice"], priority=5)
    with pytest.raises(NotLeader):
        await old.take("tx-3", ["loomo-1-base"], priority=9)
    [lease_b] = await new.acquire("tx-2", ["loomo-1-base"], priority=5)
    assert lease_b.epoch > lease_a.epoch  # robots that saw a's fence accept b's lease, not a's late ones
    await b.release()  # b steps down: it grants nothing more either
    with pytest.raises(NotLeader):
        await new.acquire("tx-4", ["loomo-1-voice"], priority=5)


async def test_a_service_that_leads_again_raises_its_epochs_to_the_new_term(pair):
    a, b = pair
    service = ResourceService(InProcessBus(), leader=a)
    first = await a.acquire(timeout=2)
    await service.restore(term=first)
    await service.register_robot("loomo-1", FakeLoomo("loomo-1").resources())
    [before] = await service.acquire("tx-1", ["loomo-1-base"], priority=5)
    await service.free("tx-1", ["loomo-1-base"])
    await a.release()
    await b.acquire(timeout=1)
    await b.release()
    again = await a.acquire(timeout=1)
    assert again > first
    [after] = await service.acquire("tx-2", ["loomo-1-base"], priority=5)
    assert after.epoch > before.epoch and after.epoch >> 32 == again


async def test_an_unknown_lease_url_and_a_bucket_of_another_period_are_refused(nats_server):
    with pytest.raises(ValueError, match="unknown leader lease URL"):
        await make_leader_lease("zookeeper://x:2181", "scheduler", "a", period=1.0)
    name = _name()
    a = await make_leader_lease(nats_server, name, "a", period=PERIOD)
    b = await make_leader_lease(nats_server, name, "b", period=2 * PERIOD)
    try:
        await a.acquire(timeout=2)
        with pytest.raises(LeadershipError, match="made for a lease period"):
            await b.try_acquire()
    finally:
        await a.close()
        await b.close()


class _Contender:
    """Campaigns for the lease until killed: acquire, then renew until lost, again."""

    def __init__(self, lease: LeaderLease, terms: list[tuple[int, str]]) -> None:
        self.lease = lease
        self.terms = terms
        self.task: asyncio.Task[None] | None = None

    def start(self) -> None:
        if self.task is None:
            self.task = asyncio.create_task(self._campaign())

    async def kill(self) -> None:
        """The process stops dead: no renewal, no release (its term runs out by itself)."""
        if self.task is not None:
            await _stop(self.task)
            self.task = None

    async def _campaign(self) -> None:
        while True:
            # a contender revived while its term still runs gets that term back: (term, holder) pairs
            self.terms.append((await self.lease.acquire(), self.lease.holder))
            await self.lease.keep()


_STEPS = st.lists(
    st.tuples(st.sampled_from(["kill", "revive", "wait"]), st.sampled_from([0, 1, 2])),
    min_size=3,
    max_size=8,
)


@settings(max_examples=6, deadline=None)
@given(steps=_STEPS)
def test_random_kills_and_revivals_never_give_two_leaders_and_terms_only_rise(nats_server, steps):
    async def scenario() -> None:
        name, terms = _name(), []
        leases = [await make_leader_lease(nats_server, name, f"c{i}", period=PERIOD) for i in range(3)]
        contenders = [_Contender(lease, terms) for lease in leases]
        overlaps = 0

        async def watch() -> None:
            nonlocal overlaps
            while True:
                overlaps += sum(lease.is_leader() for lease in leases) > 1
                await asyncio.sleep(0.005)

        watcher = asyncio.create_task(watch())
        try:
            for contender in contenders:
                contender.start()
            for action, index in steps:
                if action == "kill":
                    await contenders[index].kill()
                elif action == "revive":
                    contenders[index].start()
                await asyncio.sleep(PERIOD / 2)
            contenders[0].start()  # someone is alive at the end: a leader within two periods
            async with asyncio.timeout(2 * PERIOD + 0.5):
                while not any(lease.is_leader() for lease in leases):
                    await asyncio.sleep(0.01)
        finally:
            for task in [watcher, *(c.task for c in contenders if c.task is not None)]:
                task.cancel()
            for lease in leases:
                with contextlib.suppress(Exception):
                    await lease.close()
        for contender in contenders:
            await contender.kill()  # each campaign ran until cancelled, never failing
        assert overlaps == 0
        held = [term for term, _ in dict.fromkeys(terms)]  # a revived contender may get its own term again
        assert held == sorted(set(held)), terms  # each term had one holder, and terms only rose

    asyncio.run(asyncio.wait_for(scenario(), timeout=30))


async def test_the_postgresql_lease_takes_over_after_the_leaders_session_went_idle(postgres_url):
    name = "scheduler"
    a = await make_leader_lease(postgres_url, name, "a", period=PERIOD)
    b = await make_leader_lease(postgres_url, name, "b", period=PERIOD)
    loop = asyncio.get_running_loop()
    try:
        first = await a.acquire(timeout=2)
        await a.renew()
        assert await b.try_acquire() is None
        last_renewal = loop.time()  # a hangs: the server ends its idle session, and the lock with it
        second = await b.acquire(timeout=4 * PERIOD)
        took = loop.time() - last_renewal
        assert took < 2 * PERIOD, f"take-over after {took:.3f} s, period {PERIOD} s"
        assert second > first and not a.is_leader()
        with pytest.raises(LeaseLost, match="expired"):
            await a.renew()
        await b.release()
        assert await a.acquire(timeout=2) > second  # a new session, a new term
    finally:
        await a.close()
        await b.close()
