"""The transaction service (thesis 3.2.1, figures 3.1 and 3.2).

A transaction is a priority and a list of task lists: the lists run
concurrently, the tasks of one list in sequence. The service queues
transactions by priority, leases their resources from the resource service
when it starts them, holds the leases until they end, and aborts them when a
task fails, when a higher priority takes their resources over, when a leased
resource goes offline, or on request. Queue ticks run only while no
transaction is being cleaned up. Every state change is a
``transaction.<state>`` event; every task start and end a ``task.*`` event.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import math
from collections import deque
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from txrobot.services.checked import Checked
from txrobot.services.durable import TASK_RESULTS, Durable
from txrobot.services.exceptions import (
    DuplicateId,
    PriorityTooLow,
    ResourceUnavailable,
    UnknownResource,
    UnknownTransaction,
)
from txrobot.services.resource import ResourceService
from txrobot.shared.bus import Bus, SubscriptionClosed
from txrobot.shared.catalogue import EMERGENCY_STOP, INTERNAL_TASKS, Catalogue, default_catalogue
from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.models import ResourceState, Task, TaskResult, TaskStatus, Transaction, TransactionState
from txrobot.shared.robot.bus_protocol import CancelTask, cancel_topic
from txrobot.shared.store import Store
from txrobot.shared.task_parameters import TASK_TIMING, TaskSite
from txrobot.shared.timestamps import wall_time

from ._persist import COLLECTION, RESTART_REASON, apply_results, doc_of, orphan_runs, parse_docs
from ._planner import Plan, Planner, ResourceView
from ._queue import IndexedQueue
from ._record import Record
from ._validation import Locations, check_parameters, parse_transaction
from .bus_dispatcher import BusTaskDispatcher
from .dispatcher import TaskDispatcher
from .weights import AttributeWeight, default_weights

__all__ = ["Positions", "TransactionConfig", "TransactionInput", "TransactionService"]

log = logging.getLogger(__name__)

_WATCHED = "resource.*"

#: What :meth:`TransactionService.register` takes: a checked transaction, a model or its JSON data.
TransactionInput = Checked[Transaction] | Transaction | Mapping[str, Any]

#: A robot's position (map centimetres), if known: what a drive's timeout starts from.
Positions = Callable[[str], tuple[float, float] | None]


@dataclass
class TransactionConfig:
    """Settings of the transaction service."""

    max_priority: int = 100
    """Highest priority a client may give; emergency stops rank one above."""
    tick_interval: float = 0.5
    """Seconds between periodic queue ticks (besides the ticks events cause)."""
    history: int = 10_000
    """Ended transactions kept for queries; the oldest are forgotten first."""
    per_list_candidates: int = 8
    """Resource choices kept per task list in the take-over search."""
    beam: int = 64
    """Partial combinations kept in the take-over search."""
    rescan_interval: float = 5.0
    """Seconds between full re-scans of the queue (0: every tick is one). In between, a tick plans
    only what a registration or a resource change may have unblocked; the re-scan is the safety
    net for what no change notification covers (a robot's pose read by a weight, a lost free)."""

    @property
    def emergency_priority(self) -> int:
        """The priority of emergency stops."""
        return self.max_priority + 1


class _TaskFailed(Exception):
    pass


def _outcome(result: TaskResult) -> str:
    return f"{result.status.value}: {result.reason or 'no reason given'}"


class TransactionService:
    """Queues, schedules, runs and ends transactions."""

    def __init__(
        self,
        bus: Bus,
        resources: ResourceService,
        *,
        catalogue: Catalogue | None = None,
        clock: Clock | None = None,
        config: TransactionConfig | None = None,
        dispatcher: TaskDispatcher | None = None,
        weights: Mapping[str, AttributeWeight] | None = None,
        locations: Callable[[], Locations] | None = None,
        positions: Positions | None = None,
        store: Store | None = None,
    ) -> None:
        """``locations`` gives the map's named locations (a drive must name one of them; unchecked
        without it), ``positions`` a robot's position (a drive's timeout starts from it), ``store``
        where transactions are kept (none: memory only); :meth:`start` restores them."""
        self._bus = bus
        self._resources = resources
        self._catalogue = catalogue or default_catalogue()
        self._clock = clock or MonotonicClock()
        self.config = config or TransactionConfig()
        self._dispatcher = dispatcher or BusTaskDispatcher(bus)
        self.weights: dict[str, AttributeWeight] = {**default_weights(), **(weights or {})}
        self._locations = locations
        self._positions = positions
        self._planner = Planner(self.config.per_list_candidates, self.config.beam)
        self._records: dict[str, Record] = {}
        self._queue = IndexedQueue()
        self._view: ResourceView | None = None
        self._changed: set[str] = set()  # resources changed since the view last read them
        self._rescan = False
        self._rescanned_at = -math.inf
        resources.watch(self._resource_changed)
        self._cleaning: set[Record] = set()
        self._unsettled: dict[str, Record] = {}
        self._settling: set[Record] = set()
        self._history: deque[str] = deque()
        self._order = itertools.count(1)
        self._ids = itertools.count(1)
        self._wake = asyncio.Event()
        self._tick_lock = asyncio.Lock()
        self._tasks: list[asyncio.Task[None]] = []
        self._durable = Durable(store, COLLECTION)
        self._results = Durable(store, TASK_RESULTS)
        self._orphans: dict[str, list[str]] = {}
        self._restored = False

    # -- lifecycle -------------------------------------------------------

    async def start(self) -> None:
        """Start the queue loop and the resource watcher (idempotent)."""
        if self._tasks:
            return
        await self._restore()
        await self._dispatcher.start()
        watched = self._bus.subscribe(_WATCHED, maxsize=65536, owner=None)
        displaced = self._bus.subscribe("lease.displaced", maxsize=65536, owner=None)
        self._tasks = [
            asyncio.create_task(self._loop(), name="transaction-queue"),
            asyncio.create_task(self._periodic(), name="transaction-periodic"),
            asyncio.create_task(self._watch(watched), name="transaction-watch"),
            asyncio.create_task(self._watch(displaced), name="transaction-displaced"),
        ]
        if self._orphans:
            registered = self._bus.subscribe("robot.registered", maxsize=65536, owner=None)
            orphans = asyncio.create_task(self._cancel_orphans(registered), name="transaction-orphans")
            self._tasks.append(orphans)
        self.request_tick()

    async def stop(self) -> None:
        """Abort running transactions, wait for their cleanup, stop (idempotent)."""
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks = []
        for record in [r for r in self._records.values() if r.state is TransactionState.RUNNING]:
            await self._abort(record, "the transaction service stopped", call="stop")
        for record in list(self._cleaning):
            with contextlib.suppress(TimeoutError):  # a robot that never confirms must not hold the shutdown
                async with asyncio.timeout(5):
                    await record.settled.wait()
        await self._dispatcher.stop()

    def request_tick(self) -> None:
        """Ask the queue loop for a tick soon."""
        self._wake.set()

    # -- public API ------------------------------------------------------

    def check(self, data: TransactionInput, *, template: bool = False) -> Checked[Transaction]:
        """The transaction as :meth:`register` would accept it, sealed so that it is not validated again.

        A ``template`` (a trigger's) may give parameters as ``"$event.PATH"`` references; they are
        checked when the trigger fires (:meth:`with_parameters`).
        """
        if isinstance(data, Checked) and data.checked_by(self):
            return data
        raw = data.value if isinstance(data, Checked) else data
        tx = parse_transaction(
            raw,
            catalogue=self._catalogue,
            weights=self.weights,
            max_priority=self.config.max_priority,
            locations=self._map(),
            template=template,
        )
        return Checked(tx, self)

    def validate(self, data: TransactionInput, *, template: bool = False) -> Transaction:
        """The transaction as :meth:`register` would accept it, without registering it."""
        return self.check(data, template=template).value.model_copy(deep=True)

    def with_parameters(
        self, template: Checked[Transaction], parameters: Sequence[Sequence[dict[str, Any]]]
    ) -> Checked[Transaction]:
        """``template`` (checked) with each task's parameters replaced; only the parameters are checked.

        ``parameters[i][j]`` are the new parameters of task ``j`` of task list ``i`` (a trigger's
        ``$event.`` substitution changes nothing else).
        """
        tx = self.check(template).value.model_copy(deep=True)
        shape = [len(task_list.tasks) for task_list in tx.task_lists]
        if [len(row) for row in parameters] != shape:
            raise ValueError(f"parameters for {shape} tasks per list expected")
        for task_list, row in zip(tx.task_lists, parameters, strict=True):
            for task, values in zip(task_list.tasks, row, strict=True):
                task.parameters = dict(values)
        check_parameters(tx, self._catalogue, locations=self._map())
        return Checked(tx, self)

    async def register(self, data: TransactionInput) -> Transaction:
        """Validate (unless this service checked it already) and queue a transaction.

        Returns it with its id and state.
        """
        tx = self.check(data).value.model_copy(deep=True)
        tx.id = tx.id or self._next_id()
        if tx.id in self._records:
            raise DuplicateId(f"transaction id {tx.id!r} is taken", transaction=tx.id)
        tx.created_at = wall_time()  # a moment to report; scheduling runs on self._clock
        record = self._new_record(tx)
        self._records[tx.id] = record
        self._unsettled[tx.id] = record
        if record.emergency:
            await self._publish(record)
            await self._emergency(record)
        else:
            self._enqueue(record)
            await self._publish(record)
            self.request_tick()
        registered = tx.model_copy(deep=True)  # as registered: the tick may start it during the commit
        await self._durable.commit()  # acknowledged only once committed
        return registered

    async def emergency_stop(self, *, label: str = "emergency stop") -> Transaction:
        """Register an emergency stop: above every priority, stops every base."""
        task = Task(kind=EMERGENCY_STOP)
        return await self.register({"task_lists": [{"tasks": [task.model_dump()]}], "label": label})

    async def remove(self, transaction_id: str) -> Transaction:
        """Remove a queued transaction."""
        record = self._record(transaction_id)
        record.move(
            TransactionState.REMOVED, call="remove", reason="removed on request", now=self._clock.now()
        )
        self._dequeue(record)
        await self._end(record)
        await self._durable.commit()
        return record.tx.model_copy(deep=True)

    async def abort(self, transaction_id: str, reason: str = "aborted on request") -> Transaction:
        """Abort a running transaction; its cleanup runs in the background."""
        record = self._record(transaction_id)
        await self._abort(record, reason, call="abort")
        await self._durable.commit()
        return record.tx.model_copy(deep=True)

    async def get(self, transaction_id: str) -> Transaction:
        """One transaction, as a copy."""
        return self._record(transaction_id).tx.model_copy(deep=True)

    def runs_of(self, robot: str) -> list[str]:
        """The task runs on ``robot`` whose results the service awaits."""
        return self._dispatcher.runs_of(robot)

    async def list(self, state: TransactionState | None = None) -> list[Transaction]:
        """Transactions known (queued, running and recent history), oldest first."""
        return [
            r.tx.model_copy(deep=True) for r in self._records.values() if state is None or r.state is state
        ]

    async def wait(self, transaction_id: str, timeout: float | None = None) -> Transaction:
        """Wait until the transaction has ended and its cleanup is done."""
        record = self._record(transaction_id)
        async with asyncio.timeout(timeout):
            await record.settled.wait()
        return record.tx.model_copy(deep=True)

    def queued_count(self) -> int:
        """Transactions waiting in the queue."""
        return len(self._queue)

    # -- the queue tick (figure 3.2) ---------------------------------------

    async def tick(self) -> None:
        """One queue tick: start what can start, take over where it pays off.

        The queue is served in order, but only its lanes that a registration or a resource change
        may have unblocked are planned (``_queue.py``), on a view kept up to date from the resource
        service's change notifications; every ``rescan_interval`` seconds, and after a start the
        resource service refused, the view is read anew and every lane planned.
        """
        async with self._tick_lock:
            if self._cleaning:
                return
            rescan = self._rescan_due()
            if rescan:
                await self._resources.reclaim(self._unsettled.keys(), scope=self._records.keys())
            lost = await self._refresh_view(rescan)
            if await self._abort_offline(None if rescan else lost):
                return
            try:
                await self._serve()
            except BaseException:
                self._rescan = True  # the view may be half updated: read it all again next time
                raise

    async def _serve(self) -> None:
        """Plan the queue's lanes to examine, in queue order; start what can start."""
        view = self._view
        assert view is not None
        for record in self._queue.ready():
            plan = self._planner.plan(view, record.needs, record.tx.priority, self._weigher(record))
            if plan is None:
                self._queue.block(record.signature)
                continue
            if not await self._start(record, plan, view):
                self._rescan = True  # the view and the resource service disagree: read it all again
                self.request_tick()
                return
            if plan.victims:
                return
            view.take(record.id, record.tx.priority, plan.resource_ids)

    def _enqueue(self, record: Record) -> None:
        """Put a queued record in the queue (registration, restore after a restart)."""
        self._queue.add(record)

    def _dequeue(self, record: Record) -> None:
        """Take a record out of the queue (it started or was removed)."""
        self._queue.remove(record)

    def _resource_changed(self, resource_id: str) -> None:
        self._changed.add(resource_id)

    def _rescan_due(self) -> bool:
        now = self._clock.now()
        due = self._rescan or self._view is None or now - self._rescanned_at >= self.config.rescan_interval
        if due:
            self._rescan, self._rescanned_at = False, now
        return due

    async def _refresh_view(self, rescan: bool) -> set[str]:
        """Bring the planner's view up to date; returns the changed resources now offline or gone.

        A re-scan reads every resource and wakes every lane (and returns nothing: the offline
        check then looks at every lease).
        """
        if rescan:
            self._changed.clear()
            self._view = ResourceView.build(*await self._resources.snapshot())
            self._queue.wake_all()
            return set()
        if not self._changed:
            return set()
        changed, self._changed = self._changed, set()
        resources, leases = await self._resources.snapshot_of(changed)
        assert self._view is not None
        self._queue.wake(self._view.sync(changed, resources, leases))
        return changed - {r.id for r in resources if r.state is ResourceState.ONLINE}

    async def _start(self, record: Record, plan: Plan, view: ResourceView) -> bool:
        ids, priority = plan.resource_ids, record.tx.priority
        try:
            if not ids:
                granted = []
            elif plan.victims:
                granted, _ = await self._resources.take(record.id, ids, priority)
            else:
                granted = await self._resources.acquire(record.id, ids, priority)
        except (ResourceUnavailable, PriorityTooLow, UnknownResource) as exc:
            log.info("start of %s lost a race: %s", record.id, exc)
            return False
        victims = [self._records[v] for v in sorted(plan.victims) if v in self._records]
        for victim in victims:
            if victim.state is TransactionState.RUNNING:
                await self._abort(victim, f"taken over by {record.id}", call="take over")
        self._dequeue(record)
        self._launch(record, plan, granted, {rid: view.resources[rid].robot for rid in ids}, victims)
        await self._publish(record)
        return True

    def _launch(
        self, record: Record, plan: Plan, granted: list, robots: dict[str, str], victims: list
    ) -> None:
        record.move(TransactionState.RUNNING, call="start")
        record.plan, record.robots, record.waits_for = plan, robots, victims
        record.leases = {lease.resource_id: lease for lease in granted}
        record.tx.assign_trusted(leased=list(record.leases))
        record.runner = asyncio.create_task(self._execute(record), name=f"transaction-{record.id}")
        record.runner.add_done_callback(lambda _task: self._ensure_settled(record))

    def _ensure_settled(self, record: Record) -> None:
        # A runner cancelled before its first step never runs its own cleanup.
        if not record.settled.is_set() and record not in self._settling:
            self._settling.add(record)
            task = asyncio.get_running_loop().create_task(self._settle(record))
            task.add_done_callback(lambda _t: self._settling.discard(record))

    async def _abort_offline(self, lost: set[str] | None = None) -> bool:
        """Abort the running transactions leasing an offline resource: one of ``lost``, or any."""
        if lost is not None and not lost:
            return False
        running = [
            r
            for r in self._unsettled.values()
            if r.leases  # queued ones hold nothing: the cheap test first
            and r.state is TransactionState.RUNNING
            and (lost is None or not lost.isdisjoint(r.leases))
        ]
        if not running:
            return False
        states = await self._resources.states({rid for r in running for rid in r.leases})
        aborted = False
        for record in running:
            lost = [rid for rid in record.leases if states.get(rid) is not ResourceState.ONLINE]
            if lost:
                for rid in lost:
                    await self._dispatcher.robot_lost(record.robots.get(rid, ""))
                await self._abort(record, f"resource {lost[0]!r} went offline", call="resource offline")
                aborted = True
        return aborted

    # -- emergency stop ---------------------------------------------------

    async def _emergency(self, record: Record) -> None:
        kinds = set(self._catalogue.task_kinds[EMERGENCY_STOP].resources)
        stopping = {r.id for r in self._records.values() if r.emergency and r is not record}
        bases = [
            r
            for r in await self._resources.list_resources()
            if r.kind in kinds and r.state is ResourceState.ONLINE and not stopping & set(r.holders)
        ]
        granted, displaced = [], []
        if bases:
            granted, displaced = await self._resources.take(
                record.id, [r.id for r in bases], record.tx.priority
            )
        for holder in dict.fromkeys(lease.holder for lease in displaced):
            victim = self._records.get(holder)
            if victim is not None and victim.state is TransactionState.RUNNING:
                await self._abort(victim, "emergency stop", call="emergency stop")
        for queued in [r for r in self._queue if any(kinds & set(needs) for needs in r.needs)]:
            queued.move(
                TransactionState.REMOVED,
                call="emergency stop",
                reason="emergency stop",
                now=self._clock.now(),
            )
            self._dequeue(queued)
            await self._end(queued)
        plan = Plan((), 0, frozenset(), 0.0)
        self._launch(record, plan, granted, {r.id: r.robot for r in bases}, [])
        await self._publish(record)

    # -- running ----------------------------------------------------------

    async def _execute(self, record: Record) -> None:
        failure = None
        try:
            for victim in record.waits_for:
                await victim.settled.wait()
            failure = await self._run_lists(record)
        except asyncio.CancelledError:
            current = asyncio.current_task()
            if current is not None:
                current.uncancel()
        if record.state is TransactionState.RUNNING:
            if failure is None:
                await self._finish(record)
                return
            await self._abort(record, failure, call="task failed", cancel=False)
        await self._settle(record)

    async def _run_lists(self, record: Record) -> str | None:
        if record.emergency:
            return await self._run_emergency(record)
        failure: str | None = None
        try:
            async with asyncio.TaskGroup() as group:
                for index in range(len(record.tx.task_lists)):
                    group.create_task(self._run_list(record, index))
        except* _TaskFailed as failures:
            failure = str(failures.exceptions[0])
        return failure

    async def _run_list(self, record: Record, index: int) -> None:
        assert record.plan is not None
        chosen = record.plan.candidates[index].resources
        by_kind = dict(zip(record.needs[index], chosen, strict=True))
        for position, task in enumerate(record.tx.task_lists[index].tasks):
            await self._run_task(record, index, position, task, [by_kind[k] for k in task.resources])

    async def _run_emergency(self, record: Record) -> str | None:
        """Stop every leased base at once; the failure names every robot that did not confirm."""
        task = record.tx.task_lists[0].tasks[0]
        rids = list(record.leases)
        results = await asyncio.gather(*(self._dispatch(record, 0, 0, task, [rid]) for rid in rids))
        outcomes = {record.robots[rid]: result for rid, result in zip(rids, results, strict=True)}
        unconfirmed = {robot: r for robot, r in outcomes.items() if r.status is not TaskStatus.SUCCEEDED}
        task.output = {
            "confirmed": sorted(robot for robot in outcomes if robot not in unconfirmed),
            "unconfirmed": sorted(unconfirmed),
        }
        task.status = TaskStatus.FAILED if unconfirmed else TaskStatus.SUCCEEDED
        if not unconfirmed:
            return None
        task.reason = "emergency stop not confirmed by " + ", ".join(
            f"{robot} ({_outcome(result)})" for robot, result in sorted(unconfirmed.items())
        )
        return task.reason

    async def _run_task(self, record: Record, index: int, position: int, task: Task, rids: list[str]) -> None:
        try:
            result = await self._dispatch(record, index, position, task, rids)
        except asyncio.CancelledError:
            task.status, task.reason = TaskStatus.CANCELLED, record.tx.reason or "cancelled"
            raise
        task.status, task.reason, task.output = result.status, result.reason, dict(result.output)
        self._durable.save(record.id, doc_of(record))  # the task's end, with the result it replaces
        self._results.drop(result.run_id)
        if result.status is not TaskStatus.SUCCEEDED:
            robot = record.robots[rids[0]] if rids else ""
            where = f" on {robot}" if robot else ""
            raise _TaskFailed(f"task {task.kind}{where} {_outcome(result)}")

    async def _dispatch(
        self, record: Record, index: int, position: int, task: Task, rids: list[str]
    ) -> TaskResult:
        """Run one task (on the robot of ``rids``, or here) within its timeout; publish ``task.*`` events."""
        run_id = f"{record.id}/{index}/{position}"
        robot = record.robots[rids[0]] if rids else ""
        if record.emergency:
            run_id = f"{run_id}/{robot}"
        context = {
            "transaction": record.id,
            "list": index,
            "position": position,
            "kind": task.kind,
            "robot": robot,
        }
        await self._bus.publish("task.started", {**context, "run_id": run_id}, source="transaction")
        if task.kind in INTERNAL_TASKS:
            run = self._run_internal(task, run_id)
        else:
            run = self._dispatcher.run(robot, task, [record.leases[rid] for rid in rids], run_id)
        result = await self._within(run, self._limit(task, robot), run_id)
        outcome = {**context, "run_id": run_id, "reason": result.reason, "output": result.output}
        if result.status is TaskStatus.SUCCEEDED:
            await self._bus.publish("task.finished", outcome, source="transaction")
        else:
            await self._bus.publish(
                "task.failed", {**outcome, "status": result.status.value}, source="transaction"
            )
        return result

    def _limit(self, task: Task, robot: str) -> float:
        """Seconds ``task`` may run: its ``timeout_s``, else what its kind derives from its parameters."""
        locations = self._map() or {}
        start = self._positions(robot) if self._positions is not None and robot else None
        try:
            parameters = self._catalogue.task_kinds[task.kind].check(task.parameters)
        except ValueError:  # checked on submission; a catalogue changed since gets the longest limit
            return TASK_TIMING.max_s
        return parameters.limit_s(TaskSite(start=start, locations=locations))

    async def _within(self, run: Awaitable[TaskResult], limit: float, run_id: str) -> TaskResult:
        """``run``'s result, or FAILED after ``limit`` seconds (``run`` is cancelled: the robot is told)."""
        runner = asyncio.ensure_future(run)
        timer = asyncio.ensure_future(self._clock.sleep(limit))
        try:
            await asyncio.wait((runner, timer), return_when=asyncio.FIRST_COMPLETED)
        finally:
            timer.cancel()
            if not runner.done():
                runner.cancel()
                await asyncio.wait((runner,))  # the dispatcher sends the cancel and awaits the robot
        if runner.cancelled():
            reason = f"timed out: no result within {limit:g} s (the robot was told to cancel)"
            return TaskResult(run_id=run_id, status=TaskStatus.FAILED, reason=reason)
        return runner.result()

    async def _run_internal(self, task: Task, run_id: str) -> TaskResult:
        await self._clock.sleep(float(task.parameters["seconds"]))
        return TaskResult(run_id=run_id, status=TaskStatus.SUCCEEDED)

    # -- ending -----------------------------------------------------------

    async def _abort(self, record: Record, reason: str, *, call: str, cancel: bool = True) -> None:
        record.move(TransactionState.ABORTED, call=call, reason=reason, now=self._clock.now())
        self._cleaning.add(record)
        await self._publish(record)
        if cancel and record.runner is not None:
            record.runner.cancel()

    async def _finish(self, record: Record) -> None:
        record.move(TransactionState.FINISHED, call="finish", now=self._clock.now())
        await self._resources.free_all(record.id)
        await self._end(record)

    async def _settle(self, record: Record) -> None:
        try:
            await self._resources.free_all(record.id)
        finally:
            self._cleaning.discard(record)
            self._durable.save(record.id, doc_of(record))  # the tasks' final statuses, once all ended
            await self._end(record, publish=False)

    async def _end(self, record: Record, *, publish: bool = True) -> None:
        if publish:
            await self._publish(record)
        record.settled.set()
        self._unsettled.pop(record.id, None)
        self._history.append(record.id)
        while len(self._history) > self.config.history:
            forgotten = self._history.popleft()
            self._records.pop(forgotten, None)
            self._durable.drop(forgotten)
        self.request_tick()

    # -- helpers ----------------------------------------------------------

    def _map(self) -> Locations | None:
        return self._locations() if self._locations is not None else None

    def _next_id(self) -> str:
        while (candidate := f"tx-{(n := next(self._ids))}") in self._records:
            pass
        self._durable.count(n)  # ids are never reused, across restarts too
        return candidate

    def _new_record(self, tx: Transaction, *, order: int | None = None) -> Record:
        needs = tuple(
            tuple(sorted({kind for task in task_list.tasks for kind in task.resources}))
            for task_list in tx.task_lists
        )
        emergency = tx.task_lists[0].tasks[0].kind == EMERGENCY_STOP
        if emergency:
            tx.priority = self.config.emergency_priority
        return Record(
            tx=tx, order=next(self._order) if order is None else order, needs=needs, emergency=emergency
        )

    def _weigher(self, record: Record):
        if not record.tx.attributes:
            return None
        attributes = [(self.weights[name], argument) for name, argument in record.tx.attributes.items()]
        lists = record.tx.task_lists

        def weigh(index: int, robot: str) -> float:
            return sum(weight.weight(argument, lists[index].tasks, robot) for weight, argument in attributes)

        return weigh

    def _record(self, transaction_id: str) -> Record:
        record = self._records.get(transaction_id)
        if record is None:
            raise UnknownTransaction(f"no transaction {transaction_id!r}", transaction=transaction_id)
        return record

    async def _publish(self, record: Record) -> None:
        # Submitted with the event, so both are in the same commit; acknowledgements wait for it. The
        # event carries the document's dump of the transaction (neither is changed once made).
        doc = doc_of(record)
        self._durable.save(record.id, doc)
        await self._bus.publish(
            f"transaction.{record.state.value}", {"transaction": doc["tx"]}, source="transaction"
        )

    # -- restart ------------------------------------------------------------

    async def _restore(self) -> None:
        """Bring back what the store kept: queued transactions queued, running ones aborted."""
        if self._restored or not self._durable.kept:
            return
        self._restored = True
        self._ids = itertools.count(await self._durable.counter() + 1)
        docs = parse_docs(await self._durable.load())
        results = await self._results.load()
        for tx, order, robots in docs:
            finished = apply_results(tx, results)  # results robots were told were accepted
            record = self._new_record(tx, order=order)
            self._records[tx.id] = record
            if tx.state is TransactionState.QUEUED:
                self._unsettled[tx.id] = record
                self._enqueue(record)
                continue
            if tx.state is TransactionState.RUNNING:
                for robot, runs in orphan_runs(tx, robots).items():
                    self._orphans.setdefault(robot, []).extend(runs)
                if finished:
                    record.move(TransactionState.FINISHED, call="restart")
                else:
                    record.move(TransactionState.ABORTED, call="restart", reason=RESTART_REASON)
                await self._publish(record)
            record.settled.set()
            self._history.append(tx.id)
        self._order = itertools.count(max((order for _, order, _ in docs), default=0) + 1)
        for run_id in results:
            self._results.drop(run_id)
        await self._durable.commit()

    async def _cancel_orphans(self, registrations) -> None:
        """Tell each robot that comes back to cancel the runs of transactions a restart aborted."""
        with contextlib.suppress(SubscriptionClosed):
            async for event in registrations:
                robot = str(event.payload.get("robot", ""))
                for run_id in self._orphans.pop(robot, []):
                    payload = CancelTask(run_id=run_id).model_dump()
                    await self._bus.publish(cancel_topic(robot), payload, source="transaction")

    async def _loop(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            try:
                await self.tick()
            except Exception:  # a tick must never kill the queue
                log.exception("queue tick failed")

    async def _periodic(self) -> None:
        while True:
            await self._clock.sleep(self.config.tick_interval)
            self.request_tick()

    async def _watch(self, subscription) -> None:
        with contextlib.suppress(SubscriptionClosed):
            async for event in subscription:
                await self._on_resource_event(event)

    async def _on_resource_event(self, event) -> None:
        if event.type in ("resource.offline", "resource.removed"):
            rid = event.payload["resource"]["id"]
            await self._dispatcher.robot_lost(event.payload["resource"]["robot"])
            for record in [r for r in self._unsettled.values() if r.state is TransactionState.RUNNING]:
                if rid in record.leases:
                    await self._abort(record, f"resource {rid!r} went offline", call="resource offline")
        elif event.type == "lease.displaced":
            record = self._records.get(event.payload["lease"]["holder"])
            if record is not None and record.state is TransactionState.RUNNING:
                await self._abort(record, f"lease taken by {event.payload['by']}", call="lease displaced")
        self.request_tick()
