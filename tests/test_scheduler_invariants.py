"""Stateful tests of the transaction scheduler against the resource service.

Two identical robots (base, voice, head) run transactions through a fake
dispatcher that behaves like a robot on the manual clock. Random sequences of
register / remove / abort / emergency stop / heartbeat loss / clock advance /
tick must keep these invariants:

1. an exclusive resource never has two holders, and no two tasks run on one
   at the same time (an emergency stop may overlap only a fenced-off task);
2. a resource goes offline at the first check more than ``heartbeat_timeout``
   after its robot's last heartbeat, never earlier;
3. once the queue settles, no running transaction keeps an offline resource;
4. once the queue settles, no queued transaction could start, on free
   resources or by taking over from lower priorities;
5. once the queue settles, every lease belongs to a running transaction and
   every ended transaction is cleaned up;
6. epochs of a resource strictly increase with each new lease, and a displaced
   holder's lease is refused by ``check_lease``.
"""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Coroutine, Sequence
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import initialize, invariant, precondition, rule

from txrobot.services.exceptions import InvalidTransition, StaleLease
from txrobot.services.resource import ResourceConfig, ResourceService
from txrobot.services.transaction import TaskDispatcher, TransactionConfig, TransactionService
from txrobot.shared.bus import InProcessBus
from txrobot.shared.catalogue import Catalogue, default_catalogue
from txrobot.shared.clock import ManualClock
from txrobot.shared.models import (
    Lease,
    Resource,
    ResourceState,
    Sharing,
    Task,
    TaskResult,
    TaskStatus,
    Transaction,
    TransactionState,
)
from txrobot.shared.task_parameters import OpenParameters

from _machines import AsyncMachine

TIMEOUT = 3.0
ROBOTS = ("loomo-1", "loomo-2")
PARTS = {"base": "LoomoBase", "voice": "LoomoVoice", "head": "LoomoHead"}
TASK_PART = {"LoomoDrive": "base", "LoomoTalk": "voice", "LoomoRotateHead": "head", "Wait": None}
RIDS = tuple(f"{robot}.{part}" for robot in ROBOTS for part in PARTS)
RUNNING = TransactionState.RUNNING
QUEUED = TransactionState.QUEUED

durations = st.sampled_from([0.5, 1.0, 2.0, 4.0, 6.0])
tasks = st.builds(
    lambda kind, seconds, fail: (
        {"kind": kind, "parameters": {"seconds": seconds}}
        if kind == "Wait"
        else {"kind": kind, "parameters": {"location": "kitchen", "duration": seconds, "fail": fail}}
    ),
    st.sampled_from(["LoomoDrive", "LoomoDrive", "LoomoTalk", "LoomoRotateHead", "Wait"]),
    durations,
    st.sampled_from([False, False, False, False, True]),
)
task_lists = st.lists(st.lists(tasks, min_size=1, max_size=3), min_size=1, max_size=3)
priorities = st.integers(min_value=0, max_value=5)
steps = st.sampled_from([0.25, 0.5, 1.0, 2.0, 3.0, 3.5])


def scripted_catalogue() -> Catalogue:
    """The default task table, but the robot tasks take this test's script (duration, fail) as parameters."""
    catalogue = default_catalogue()
    for kind in ("LoomoDrive", "LoomoTalk", "LoomoRotateHead"):
        spec = catalogue.task_kinds[kind]
        catalogue.add_task_kind(kind, spec.resources, spec.description, OpenParameters)
    return catalogue


def robot_of(rid: str) -> str:
    return rid.split(".", 1)[0]


def resources_of(robot: str) -> list[Resource]:
    return [
        Resource(id=f"{robot}.{part}", robot=robot, kind=kind, sharing=Sharing.EXCLUSIVE)
        for part, kind in PARTS.items()
    ]


def needs(tx: Transaction) -> list[set[str]]:
    """The parts each task list needs."""
    return [{TASK_PART[t.kind] for t in tl.tasks if TASK_PART[t.kind]} for tl in tx.task_lists]


async def spin(rounds: int = 25) -> None:
    for _ in range(rounds):
        await asyncio.sleep(0)


@dataclass
class Run:
    robot: str
    kind: str
    leases: list[Lease]


class FakeRobots(TaskDispatcher):
    """Runs each task for its ``duration`` on the manual clock, like a robot would.

    A cancelled task keeps its resources for ``stop_delay`` more loop rounds.
    It refuses nothing but records every violation: a task of a transaction
    that is not running, a stale or foreign lease, or a resource already in use
    by another running task (an emergency stop may overlap a task whose lease
    is older: the robot fences that one off).
    """

    def __init__(self, clock: ManualClock, stop_delay: int) -> None:
        self.clock = clock
        self.stop_delay = stop_delay
        self.resources: ResourceService | None = None
        self.transactions: TransactionService | None = None
        self.running: dict[str, Run] = {}
        self.violations: list[str] = []

    async def run(self, robot: str, task: Task, leases: Sequence[Lease], run_id: str) -> TaskResult:
        assert self.resources is not None and self.transactions is not None
        tx = await self.transactions.get(run_id.split("/", 1)[0])
        if tx.state is not RUNNING:
            self.violations.append(f"{run_id} dispatched while {tx.state.value}")
        for lease in leases:
            await self._check(robot, task, lease, run_id)
        self.running[run_id] = Run(robot, task.kind, list(leases))
        try:
            await self.clock.sleep(float(task.parameters.get("duration", 0.5)))
        except asyncio.CancelledError:
            await spin(self.stop_delay)  # a robot takes a moment to stop
            raise
        finally:
            del self.running[run_id]
        if task.parameters.get("fail"):
            return TaskResult(run_id=run_id, status=TaskStatus.FAILED, reason="told to fail")
        return TaskResult(run_id=run_id, status=TaskStatus.SUCCEEDED)

    async def _check(self, robot: str, task: Task, lease: Lease, run_id: str) -> None:
        assert self.resources is not None
        if robot_of(lease.resource_id) != robot:
            self.violations.append(f"{run_id} on {robot} got a lease of {lease.resource_id}")
        try:
            await self.resources.check_lease(lease)
        except StaleLease:
            self.violations.append(f"{run_id} dispatched with stale lease {lease}")
        for other_id, other in self.running.items():
            for held in other.leases:
                if held.resource_id != lease.resource_id:
                    continue
                if task.kind == "EmergencyStop" and held.epoch < lease.epoch:
                    continue
                self.violations.append(f"{run_id} and {other_id} both run on {lease.resource_id}")


class SchedulerMachine(AsyncMachine):
    """Random client calls, heartbeat losses, clock steps and queue ticks."""

    rescan_interval = TransactionConfig.rescan_interval
    """The scheduler's full re-scan period (``tests/test_scheduler_incremental.py`` turns it off)."""

    @initialize(stop_delay=st.integers(min_value=1, max_value=6))
    def setup(self, stop_delay: int) -> None:
        self.run(self._setup(stop_delay))

    async def _setup(self, stop_delay: int) -> None:
        self.clock = ManualClock()
        self.bus = InProcessBus(self.clock)
        heartbeats = ResourceConfig(heartbeat_timeout=TIMEOUT, check_interval=0.25)
        self.svc = ResourceService(self.bus, clock=self.clock, config=heartbeats)
        self.robots = FakeRobots(self.clock, stop_delay)
        self.tx = TransactionService(
            self.bus,
            self.svc,
            catalogue=scripted_catalogue(),
            clock=self.clock,
            config=TransactionConfig(tick_interval=0.5, rescan_interval=self.rescan_interval),
            dispatcher=self.robots,
        )
        self.robots.resources, self.robots.transactions = self.svc, self.tx
        self.displaced = self.bus.subscribe("lease.displaced", maxsize=100_000, owner=None)
        for robot in ROBOTS:
            await self.svc.register_robot(robot, resources_of(robot))
        self.ids: list[str] = []
        self.last = dict.fromkeys(ROBOTS, 0.0)
        self.online = dict.fromkeys(ROBOTS, True)
        self.beating = dict.fromkeys(ROBOTS, True)
        self.newest_epoch = dict.fromkeys(RIDS, 0)
        self.seen_leases: set[tuple[str, str, int]] = set()
        self.emergencies = 0

    # -- helpers ---------------------------------------------------------

    async def observe(self) -> tuple:
        txs = tuple((t.id, t.state) for t in await self.tx.list())
        leases = tuple(
            sorted((lease.resource_id, lease.holder, lease.epoch) for lease in await self.svc.leases())
        )
        return txs, leases, tuple(sorted(self.robots.running))

    def pick(self, index: int) -> str:
        return self.ids[index % len(self.ids)]

    def call_refused(self, coro: Coroutine[Any, Any, Any], match: str) -> None:
        """A refused call raises InvalidTransition and changes nothing."""
        # Let cleanups already under way (an abort's lease frees) finish first, so that only the
        # refused call itself can change what is observed (CI saw a free land between the snapshots).
        self.run(spin())
        before = self.run(self.observe())
        with pytest.raises(InvalidTransition, match=match):
            self.run(coro)
        self.run(spin())
        assert self.run(self.observe()) == before

    # -- client calls ----------------------------------------------------

    @rule(batch=st.lists(st.tuples(priorities, task_lists), min_size=1, max_size=3))
    def register(self, batch: list[tuple[int, list[list[dict]]]]) -> None:
        for priority, lists in batch:
            body = {"priority": priority, "task_lists": [{"tasks": tasks} for tasks in lists]}
            tx = self.run(self.tx.register(body))
            assert tx.state is QUEUED
            self.ids.append(tx.id)

    @precondition(lambda self: self.ids)
    @rule(index=st.integers(min_value=0, max_value=1000))
    def remove(self, index: int) -> None:
        tx_id = self.pick(index)
        if self.run(self.tx.get(tx_id)).state is not QUEUED:
            self.call_refused(self.tx.remove(tx_id), "cannot become removed")
            return
        queued = self.tx.queued_count()
        assert self.run(self.tx.remove(tx_id)).state is TransactionState.REMOVED
        assert self.tx.queued_count() == queued - 1

    @precondition(lambda self: self.ids)
    @rule(index=st.integers(min_value=0, max_value=1000))
    def abort(self, index: int) -> None:
        tx_id = self.pick(index)
        if self.run(self.tx.get(tx_id)).state is not RUNNING:
            self.call_refused(self.tx.abort(tx_id), "cannot become aborted")
            return
        assert self.run(self.tx.abort(tx_id)).state is TransactionState.ABORTED

    @precondition(lambda self: self.emergencies < 2)
    @rule()
    def emergency_stop(self) -> None:
        """Every online base is taken at once; queued transactions needing a base are removed."""
        self.emergencies += 1
        tx = self.run(self.tx.emergency_stop())
        self.ids.append(tx.id)
        self.run(spin())
        for other in self.run(self.tx.list(QUEUED)):
            assert not any("base" in parts for parts in needs(other)), f"{other.id} still queued"

    # -- robots and time -------------------------------------------------

    @rule(robot=st.sampled_from(ROBOTS), beating=st.booleans())
    def heartbeats(self, robot: str, beating: bool) -> None:
        """The robot stops sending heartbeats, or resumes (with one right away)."""
        self.beating[robot] = beating
        if beating:
            self.run(self.heartbeat(robot))

    async def heartbeat(self, robot: str) -> None:
        await self.svc.heartbeat(robot)
        self.last[robot] = self.clock.now()
        self.online[robot] = True

    @rule(seconds=steps)
    def advance(self, seconds: float) -> None:
        """Time passes (tasks progress), then a heartbeat check, then the beating robots beat."""
        self.run(self._advance(seconds))

    async def _advance(self, seconds: float) -> None:
        await self.clock.advance(seconds)
        now = self.clock.now()
        going = {r for r in ROBOTS if self.online[r] and now - self.last[r] > TIMEOUT}
        gone = await self.svc.check_heartbeats()
        assert sorted(gone) == sorted(rid for rid in RIDS if robot_of(rid) in going)
        for robot in going:
            self.online[robot] = False
        for robot in ROBOTS:
            if self.beating[robot]:
                await self.heartbeat(robot)

    # -- the queue -------------------------------------------------------

    @rule()
    def tick_once(self) -> None:
        """One tick, with a little time for the cleanups it starts."""
        self.run(self.tick_in_order())
        self.run(spin(3))

    @rule()
    def let_cleanup_run(self) -> None:
        """After a while every aborted transaction is cleaned up and holds no lease (no tick needed)."""
        self.run(spin())
        for tx in self.run(self.tx.list(TransactionState.ABORTED)):
            self.run(self.tx.wait(tx.id, timeout=0))
            assert self.run(self.svc.leases(holder=tx.id)) == [], f"aborted {tx.id} still holds leases"

    async def tick_in_order(self) -> None:
        """One tick; whatever it starts must rank below every transaction it leaves queued and startable.

        The queue is served highest priority first, then first registered: a
        transaction ranked before one that started would have been started
        itself, so it must be unable to start in the state the tick leaves.
        (Tick and checks run without yielding, so no cleanup runs in between.)
        """
        before = {t.id: t.state for t in await self.tx.list()}
        await self.tx.tick()
        txs = {t.id: t for t in await self.tx.list()}
        started = [t for t in txs.values() if t.state is RUNNING and before.get(t.id) is QUEUED]
        if not started:
            return
        resources = {r.id: r for r in await self.svc.list_resources()}
        priority = {lease.holder: txs[lease.holder].priority for lease in await self.svc.leases()}
        last = max(started, key=self.rank)
        for tx in txs.values():
            if tx.state is QUEUED and self.rank(tx) < self.rank(last):
                assert not self.startable(tx, resources, priority), f"{last.id} started before {tx.id}"

    def rank(self, tx: Transaction) -> tuple[int, int]:
        return (-tx.priority, self.ids.index(tx.id))

    @rule()
    def settle(self) -> None:
        """Tick until nothing changes, then check the invariants of a settled queue."""
        self.run(self._settle())
        self.run(self.check_settled())

    async def _settle(self) -> None:
        unchanged = 0
        for _ in range(100):
            before = await self.observe()
            await self.tick_in_order()
            await spin()
            unchanged = unchanged + 1 if await self.observe() == before else 0
            if unchanged == 2:
                return
        raise AssertionError("the queue never settled")

    async def check_settled(self) -> None:
        txs = {t.id: t for t in await self.tx.list()}
        resources = {r.id: r for r in await self.svc.list_resources()}
        leases = await self.svc.leases()
        for lease in leases:
            state = txs[lease.holder].state
            assert state is RUNNING, f"{lease} kept by a {state.value} holder"
        for tx in txs.values():
            if tx.state is RUNNING:
                offline = [rid for rid in tx.leased if resources[rid].state is not ResourceState.ONLINE]
                assert not offline, f"running {tx.id} keeps offline {offline}"
            elif tx.state is not QUEUED:
                await self.tx.wait(tx.id, timeout=0.01)  # ended means cleaned up
        for run_id in self.robots.running:
            assert txs[run_id.split("/", 1)[0]].state is RUNNING, f"{run_id} still runs"
        priority = {lease.holder: txs[lease.holder].priority for lease in leases}
        for tx in txs.values():
            if tx.state is QUEUED:
                assert not self.startable(tx, resources, priority), f"{tx.id} could start but waits"

    def startable(self, tx: Transaction, resources: dict[str, Resource], priority: dict[str, int]) -> bool:
        """Whether some robot choice per task list is online, disjoint, and held only below tx's priority."""
        lists = [parts for parts in needs(tx) if parts]
        online = [r for r in ROBOTS if resources[f"{r}.base"].state is ResourceState.ONLINE]
        for choice in itertools.product(online, repeat=len(lists)):
            wanted = [f"{robot}.{part}" for robot, parts in zip(choice, lists, strict=True) for part in parts]
            if len(set(wanted)) < len(wanted):
                continue
            if all(priority[h] < tx.priority for rid in wanted for h in resources[rid].holders):
                return True
        return False

    # -- invariants after every step -------------------------------------

    @invariant()
    def exclusive_resources_have_one_holder_and_robots_no_conflicts(self) -> None:
        if not hasattr(self, "svc"):
            return
        for resource in self.run(self.svc.list_resources()):
            assert len(resource.holders) <= 1, f"{resource.id} has holders {resource.holders}"
            expected = ResourceState.ONLINE if self.online[resource.robot] else ResourceState.OFFLINE
            assert resource.state is expected, f"{resource.id} is {resource.state.value}"
        assert not self.robots.violations, self.robots.violations

    @invariant()
    def epochs_increase_and_displaced_leases_are_refused(self) -> None:
        if not hasattr(self, "svc"):
            return
        for lease in self.run(self.svc.leases()):
            token = (lease.resource_id, lease.holder, lease.epoch)
            if token not in self.seen_leases:
                newest = self.newest_epoch[lease.resource_id]
                assert lease.epoch > newest, f"{lease} does not increase the epoch"
                self.newest_epoch[lease.resource_id] = lease.epoch
                self.seen_leases.add(token)
        for resource in self.run(self.svc.list_resources()):
            assert resource.epoch >= self.newest_epoch[resource.id], f"{resource.id}'s epoch went back"
            self.newest_epoch[resource.id] = resource.epoch
        while (event := self.displaced.get_nowait()) is not None:
            old = Lease.model_validate(event.payload["lease"])
            with pytest.raises(StaleLease, match="is not current"):
                self.run(self.svc.check_lease(old))
            assert self.newest_epoch[old.resource_id] > old.epoch

    @invariant()
    def running_transactions_hold_their_leases(self) -> None:
        if not hasattr(self, "svc"):
            return
        txs = self.run(self.tx.list())
        for tx in txs:
            if tx.state is RUNNING:
                held = {lease.resource_id for lease in self.run(self.svc.leases(holder=tx.id))}
                assert held == set(tx.leased), f"running {tx.id} leased {tx.leased} but holds {held}"
        assert self.tx.queued_count() == sum(1 for tx in txs if tx.state is QUEUED)


SchedulerMachine.TestCase.settings = settings(max_examples=150, stateful_step_count=50, deadline=None)
TestSchedulerMachine = SchedulerMachine.TestCase
