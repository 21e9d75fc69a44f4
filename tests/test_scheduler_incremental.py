"""The incremental queue tick (issue 20) starts exactly what a full re-scan would.

Between its periodic full re-scans the scheduler plans only the queue lanes a
registration or a resource change may have unblocked. A missed wake-up would
leave a startable transaction waiting; these tests look for one:

* twin control planes get the same random calls, one re-scanning the whole
  queue on every tick (``rescan_interval=0``, the behaviour before), the other
  never (``inf``); after every step both must show the same transactions, in
  the same states, with the same leases;
* the scheduler invariants of ``test_scheduler_invariants.py`` hold with the
  re-scan turned off;
* unit tests of the indexed queue and of the resource service's change feed.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Sequence
from typing import Any

import pytest
import test_scheduler_invariants as invariants
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import initialize, precondition, rule

from txrobot.services.resource import ResourceConfig, ResourceService
from txrobot.services.transaction import TaskDispatcher, TransactionConfig, TransactionService
from txrobot.services.transaction._queue import IndexedQueue
from txrobot.services.transaction._record import Record
from txrobot.shared.bus import InProcessBus
from txrobot.shared.clock import ManualClock
from txrobot.shared.models import Lease, Resource, Sharing, Task, TaskResult, TaskStatus, Transaction

from _machines import AsyncMachine

ROBOTS = ("r1", "r2", "r3")
PARTS = {"base": "LoomoBase", "voice": "LoomoVoice", "head": "LoomoHead"}
QUEUED, RUNNING = "queued", "running"

tasks = st.builds(
    lambda kind, seconds: (
        {"kind": kind, "parameters": {"seconds": seconds}}
        if kind == "Wait"
        else {"kind": kind, "parameters": {"location": "kitchen", "duration": seconds}}
    ),
    st.sampled_from(["LoomoDrive", "LoomoDrive", "LoomoTalk", "LoomoRotateHead", "Wait"]),
    st.sampled_from([0.5, 1.0, 2.0, 4.0]),
)
task_lists = st.lists(st.lists(tasks, min_size=1, max_size=2), min_size=1, max_size=3)
priorities = st.integers(min_value=0, max_value=4)
rids = st.sampled_from([f"{robot}.{part}" for robot in ROBOTS for part in PARTS])


def resources_of(robot: str, parts: Sequence[str] = tuple(PARTS)) -> list[Resource]:
    exclusive = [
        Resource(id=f"{robot}.{part}", robot=robot, kind=PARTS[part], sharing=Sharing.EXCLUSIVE)
        for part in parts
    ]
    shared = Resource(id=f"{robot}.sensors", robot=robot, kind="LoomoSensors", sharing=Sharing.SHARED)
    return [*exclusive, shared]


class ClockRobots(TaskDispatcher):
    """Runs each task for its ``duration`` on the manual clock and succeeds."""

    def __init__(self, clock: ManualClock) -> None:
        self.clock = clock

    async def run(self, robot: str, task: Task, leases: Sequence[Lease], run_id: str) -> TaskResult:
        await self.clock.sleep(float(task.parameters.get("duration", 0.5)))
        return TaskResult(run_id=run_id, status=TaskStatus.SUCCEEDED)

    async def robot_lost(self, robot: str) -> None:
        return None


class Plane:
    """One resource service and one (never started) transaction service on a manual clock."""

    def __init__(self, rescan_interval: float) -> None:
        self.clock = ManualClock()
        self.bus = InProcessBus(self.clock)
        self.res = ResourceService(self.bus, clock=self.clock, config=ResourceConfig(heartbeat_timeout=1e9))
        self.tx = TransactionService(
            self.bus,
            self.res,
            catalogue=invariants.scripted_catalogue(),
            clock=self.clock,
            config=TransactionConfig(rescan_interval=rescan_interval),
            dispatcher=ClockRobots(self.clock),
        )

    async def observe(self) -> tuple:
        txs = tuple((t.id, t.state.value, tuple(t.leased), t.reason) for t in await self.tx.list())
        leases = sorted((x.resource_id, x.holder, x.epoch, x.priority) for x in await self.res.leases())
        resources = sorted((r.id, r.state.value, tuple(r.holders)) for r in await self.res.list_resources())
        return txs, tuple(leases), tuple(resources), self.tx.queued_count()


class TwinMachine(AsyncMachine):
    """The same random calls on a full-re-scan plane and an incremental one."""

    @initialize()
    def setup(self) -> None:
        self.run(self._setup())

    async def _setup(self) -> None:
        self.full, self.incremental = Plane(rescan_interval=0.0), Plane(rescan_interval=math.inf)
        self.planes = (self.full, self.incremental)
        self.ids: list[str] = []
        self.outside: dict[str, str] = {}  # resource id -> the outside holder leasing it
        for robot in ROBOTS:
            await self.each(lambda p, robot=robot: p.res.register_robot(robot, resources_of(robot)))
        self.registered = dict.fromkeys(ROBOTS, True)

    async def each(self, call) -> list[Any]:
        """Make the same call on both planes, then let both run until only the clock can move them."""
        results = [await call(plane) for plane in self.planes]
        for _ in range(40):
            await asyncio.sleep(0)
        return results

    def same(self) -> None:
        full, incremental = (self.run(plane.observe()) for plane in self.planes)
        assert incremental == full

    # -- client calls ----------------------------------------------------

    @rule(batch=st.lists(st.tuples(priorities, task_lists), min_size=1, max_size=3))
    def register(self, batch: list[tuple[int, list[list[dict]]]]) -> None:
        for priority, lists in batch:
            body = {"priority": priority, "task_lists": [{"tasks": tasks} for tasks in lists]}
            got = self.run(self.each(lambda p, body=body: p.tx.register(body)))
            assert got[0].id == got[1].id
            self.ids.append(got[0].id)
        self.same()

    @precondition(lambda self: self.ids)
    @rule(index=st.integers(min_value=0, max_value=1000))
    def remove_or_abort(self, index: int) -> None:
        tx_id = self.ids[index % len(self.ids)]
        state = self.run(self.full.tx.get(tx_id)).state.value
        if state == QUEUED:
            self.run(self.each(lambda p: p.tx.remove(tx_id)))
        elif state == RUNNING:
            self.run(self.each(lambda p: p.tx.abort(tx_id)))
        self.same()

    @rule(rid=rids, priority=priorities)
    def outside_lease(self, rid: str, priority: int) -> None:
        """Another program leases a free resource, or frees the one it holds."""
        holder = self.outside.pop(rid, None)
        if holder is not None and not self.run(self.full.res.leases(holder)):
            holder = None  # a higher priority took it over
        if holder is not None:
            self.run(self.each(lambda p: p.res.free(holder, [rid])))
        else:
            resource = {r.id: r for r in self.run(self.full.res.list_resources())}.get(rid)
            if resource is not None and not resource.holders and resource.state.value == "online":
                self.run(self.each(lambda p: p.res.acquire(f"outside-{rid}", [rid], priority)))
                self.outside[rid] = f"outside-{rid}"
        self.same()

    # -- robots and time -------------------------------------------------

    @rule(robot=st.sampled_from(ROBOTS), reachable=st.booleans())
    def reachability(self, robot: str, reachable: bool) -> None:
        """The robot's resources go offline (unreachable) or come back."""
        if self.registered[robot]:
            self.run(self.each(lambda p: p.res.set_reachable(robot, None if reachable else "test")))
        self.same()

    @rule(robot=st.sampled_from(ROBOTS), parts=st.lists(st.sampled_from(tuple(PARTS)), unique=True))
    def reregister(self, robot: str, parts: list[str]) -> None:
        """The robot leaves (no parts) or registers again with some parts: resources come and go."""
        if not parts:
            if self.registered[robot]:
                self.run(self.each(lambda p: p.res.unregister_robot(robot)))
                self.registered[robot] = False
        else:
            self.run(self.each(lambda p: p.res.register_robot(robot, resources_of(robot, parts))))
            self.registered[robot] = True
        kept = {f"{robot}.{part}" for part in parts}
        for rid in [rid for rid in self.outside if rid.startswith(f"{robot}.") and rid not in kept]:
            del self.outside[rid]  # a resource that goes away takes its lease with it
        self.same()

    @rule(seconds=st.sampled_from([0.5, 1.0, 2.0, 4.0]))
    def advance(self, seconds: float) -> None:
        self.run(self.each(lambda p: p.clock.advance(seconds)))
        self.same()

    @rule()
    def tick(self) -> None:
        self.run(self.each(lambda p: p.tx.tick()))
        self.same()

    @rule()
    def settle(self) -> None:
        """Tick and let time pass until nothing changes."""
        for _ in range(30):
            before = self.run(self.full.observe())
            self.run(self.each(lambda p: p.tx.tick()))
            self.run(self.each(lambda p: p.clock.advance(0.5)))
            self.same()
            if self.run(self.full.observe()) == before:
                return


TwinMachine.TestCase.settings = settings(max_examples=100, stateful_step_count=40, deadline=None)
TestTwinMachine = TwinMachine.TestCase


class NoRescanMachine(invariants.SchedulerMachine):
    """The scheduler invariants with the safety net off: every tick is incremental."""

    rescan_interval = math.inf


NoRescanMachine.TestCase.settings = settings(max_examples=60, stateful_step_count=50, deadline=None)
TestNoRescanMachine = NoRescanMachine.TestCase


# -- a scenario by hand --------------------------------------------------------


async def test_a_waiting_transaction_starts_once_its_resource_is_freed():
    plane = Plane(rescan_interval=math.inf)
    await plane.res.register_robot("r1", resources_of("r1"))
    drive = {"kind": "LoomoDrive", "parameters": {"location": "kitchen", "duration": 1.0}}
    first = await plane.tx.register({"priority": 1, "task_lists": [{"tasks": [drive]}]})
    second = await plane.tx.register({"priority": 1, "task_lists": [{"tasks": [drive]}]})
    await plane.tx.tick()
    assert [(await plane.tx.get(t.id)).state.value for t in (first, second)] == [RUNNING, QUEUED]
    await plane.tx.tick()  # nothing changed: the blocked lane stays blocked
    assert plane.tx._queue.pending == 0
    await invariants.spin()  # the runner reaches the robot
    await plane.clock.advance(1.0)
    await plane.tx.tick()
    assert [(await plane.tx.get(t.id)).state.value for t in (first, second)] == ["finished", RUNNING]


async def test_an_outside_free_and_a_robot_coming_back_wake_the_queue():
    plane = Plane(rescan_interval=math.inf)
    await plane.res.register_robot("r1", resources_of("r1"))
    await plane.res.acquire("other-program", ["r1.voice"], 9)
    talk = {"kind": "LoomoTalk", "parameters": {"text": "hi", "duration": 1.0}}
    waiting = await plane.tx.register({"priority": 2, "task_lists": [{"tasks": [talk]}]})
    await plane.tx.tick()
    assert (await plane.tx.get(waiting.id)).state.value == QUEUED
    await plane.res.set_reachable("r1", "gone")
    await plane.res.free("other-program", ["r1.voice"])
    await plane.tx.tick()
    assert (await plane.tx.get(waiting.id)).state.value == QUEUED  # free, but offline
    await plane.res.set_reachable("r1", None)
    await plane.tx.tick()
    assert (await plane.tx.get(waiting.id)).state.value == RUNNING


# -- the indexed queue ---------------------------------------------------------


def record(order: int, priority: int, *needs: tuple[str, ...]) -> Record:
    tx = Transaction(id=f"t{order}", priority=priority, task_lists=[])
    return Record(tx=tx, order=order, needs=tuple(needs))


def test_the_queue_iterates_by_priority_then_registration():
    queue = IndexedQueue()
    records = [record(1, 1, ("A",)), record(2, 5, ("B",)), record(3, 1, ("B",)), record(4, 5, ("A",))]
    for r in records:
        queue.add(r)
    assert [r.order for r in queue] == [2, 4, 1, 3]
    assert [r.order for r in queue.ready()] == [2, 4, 1, 3]  # the caller handles none: one per lane
    assert len(queue) == 4


def test_a_blocked_lane_waits_for_a_kind_it_needs():
    queue = IndexedQueue()
    a1, a2, b1 = record(1, 1, ("A",)), record(2, 1, ("A",)), record(3, 1, ("B", "C"))
    for r in (a1, a2, b1):
        queue.add(r)
    seen = []
    for r in queue.ready():
        seen.append(r.order)
        if r is a1:
            queue.remove(a1)  # started: the lane's next record follows in order
        else:
            queue.block(r.signature)
    assert seen == [1, 2, 3]
    assert queue.pending == 0 and list(queue.ready()) == []
    queue.wake(["Z"])
    assert list(queue.ready()) == []
    queue.wake(["C"])
    assert list(queue.ready()) == [b1]
    queue.add(record(4, 1, ("A",)))  # a new record of a blocked lane does not wake it
    assert list(queue.ready()) == [b1]


def test_a_record_restored_out_of_order_takes_its_place():
    queue = IndexedQueue()
    late, early = record(7, 1, ("A",)), record(3, 1, ("A",))
    queue.add(late)
    queue.add(early)
    assert list(queue) == [early, late]


@pytest.mark.parametrize(
    "twice", [pytest.param(False, id="never-queued"), pytest.param(True, id="removed-already")]
)
def test_removing_what_is_not_queued_is_refused(twice: bool):
    queue = IndexedQueue()
    r = record(1, 1, ("A",))
    if twice:
        queue.add(r)
        queue.remove(r)
    with pytest.raises(ValueError, match="is not queued"):
        queue.remove(r)
    assert len(queue) == 0


# -- the resource service's change feed ----------------------------------------


async def test_the_resource_service_reports_every_change_to_its_watchers():
    clock = ManualClock()
    res = ResourceService(InProcessBus(clock), clock=clock, config=ResourceConfig(heartbeat_timeout=1.0))
    seen: list[str] = []
    res.watch(seen.append)
    await res.register_robot("r1", resources_of("r1", ["base"]))
    assert sorted(seen) == ["r1.base", "r1.sensors"]
    seen.clear()
    await res.acquire("h", ["r1.base"], 1)
    await res.free("h", ["r1.base"])
    assert seen == ["r1.base", "r1.base"]
    seen.clear()
    await clock.advance(2.0)
    await res.check_heartbeats()
    assert sorted(seen) == ["r1.base", "r1.sensors"]
    seen.clear()
    await res.unregister_robot("r1")
    assert sorted(seen) == ["r1.base", "r1.sensors"]
    assert await res.snapshot_of(["r1.base"]) == ([], [])
