"""Queue tick and admission time of the transaction service.

Run from the repository root::

    .venv/bin/python benchmarks/bench_scheduler.py            # full run (about 1.5 minutes)
    .venv/bin/python benchmarks/bench_scheduler.py --quick    # smoke run (seconds)
    .venv/bin/python benchmarks/bench_scheduler.py --clock cpu  # process CPU time (a shared machine)

The services run on a :class:`ManualClock` and an :class:`InProcessBus`; the
transaction service is never started: the script calls ``await tx.tick()``
itself and times exactly that call. The dispatcher holds every task until
the end of the run, so started transactions stay running. Each robot has an
exclusive ``LoomoBase`` and ``LoomoVoice`` and a shared ``LoomoSensors``.
Queued transactions are, seeded at random, 80 % one task list (``LoomoDrive``
then ``LoomoTalk``: base and voice of one robot) and 20 % two task lists
(``LoomoDrive`` each: the bases of two robots).

Tick kinds, for each robot count R (10, 100, 1000) and Q queued (10,000):

* ``empty``: every robot busy at priority 100, nothing queued: the fixed
  per-tick cost (reclaim, resource snapshot, offline check) and the baseline
  of the ``steady`` row.
* ``steady``: every robot busy at priority 100, Q queued at random priorities
  0..100: nothing can start and no take-over is possible; the steady-state
  cost of a tick. The scheduler's tick is incremental (issue 20): after the
  first (warm-up) round nothing has changed, so it plans nothing.
* ``rescan``: the same, but each tick a full re-scan (``rescan_interval=0``):
  every lane planned on a view read anew, as every tick did before issue 20
  and as the periodic safety net does every ``rescan_interval`` seconds.
* ``admission``: fresh services, R idle robots, Q queued at random priorities
  0..100: the first tick, which starts as many as fit (``started``; the
  per-start column divides by it). The runners the tick creates start after
  it returns; ``admission+launch`` is the time until every started task list
  has reached the dispatcher.
* ``take-over``: every robot busy at a random low priority 1..50, Q queued at
  priority 0 (they can take nothing over), and one priority-100 transaction
  with two task lists at the head of the queue: the tick plans its take-over
  search over all robots, takes two bases over and returns. Between rounds
  the winner is aborted and two low-priority transactions refill its robots.

Every figure is the median (and p90) of ``--rounds`` rounds; "growth" is the
median divided by the one at the previous robot count (10x fewer robots by
default) and "vs empty" the median divided by the ``empty`` tick's at the
same robot count, measured in the same run. Registration throughput is timed on the Q ``register`` calls
that build the admission rounds. A tick kind whose median exceeds
``--profile-above`` seconds is run once more under cProfile and its hot spots
are printed. This script never asserts a timing.
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import math
import os
import pstats
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from _stats import TIMES, growth, machine_line, median, percentile, print_table, quiet_gc

from txrobot.services.resource import ResourceConfig, ResourceService
from txrobot.services.transaction import TaskDispatcher, TransactionConfig, TransactionService
from txrobot.shared.bus import InProcessBus
from txrobot.shared.clock import ManualClock
from txrobot.shared.models import Resource, Sharing, TaskResult, TaskStatus, TransactionState

DRIVE_AND_TALK = {
    "tasks": [
        {"kind": "LoomoDrive", "parameters": {"location": "kitchen"}},
        {"kind": "LoomoTalk", "parameters": {"text": "hi"}},
    ]
}
"""One task list needing the base and the voice of one robot."""
DRIVE = {"tasks": [{"kind": "LoomoDrive", "parameters": {"location": "kitchen"}}]}
"""One task list needing a base; two of them need the bases of two robots."""
TWO_LIST_SHARE = 0.2


class HoldDispatcher(TaskDispatcher):
    """Holds every task until :attr:`release` is set (or returns at once if ``hold`` is false)."""

    def __init__(self, hold: bool = True) -> None:
        self.hold = hold
        self.release = asyncio.Event()
        self.runs = 0

    async def run(self, robot, task, leases, run_id) -> TaskResult:
        self.runs += 1
        if self.hold:
            await self.release.wait()
        return TaskResult(run_id=run_id, status=TaskStatus.SUCCEEDED)


@dataclass
class System:
    clock: ManualClock
    bus: InProcessBus
    res: ResourceService
    tx: TransactionService
    dispatcher: HoldDispatcher
    robots: int
    holders: dict[str, str] = field(default_factory=dict)
    """Robot -> id of the low-priority transaction running on it (take-over scenario)."""


async def make_system(robots: int) -> System:
    clock = ManualClock()
    bus = InProcessBus(clock)
    res = ResourceService(bus, clock=clock, config=ResourceConfig(heartbeat_timeout=1e6))
    dispatcher = HoldDispatcher()
    tx = TransactionService(bus, res, clock=clock, config=TransactionConfig(), dispatcher=dispatcher)
    for i in range(robots):
        robot = f"r{i}"
        await res.register_robot(
            robot,
            [
                Resource(id=f"{robot}-base", robot=robot, kind="LoomoBase", sharing=Sharing.EXCLUSIVE),
                Resource(id=f"{robot}-voice", robot=robot, kind="LoomoVoice", sharing=Sharing.EXCLUSIVE),
                Resource(id=f"{robot}-sensors", robot=robot, kind="LoomoSensors", sharing=Sharing.SHARED),
            ],
        )
    return System(clock, bus, res, tx, dispatcher, robots)


async def close(system: System) -> None:
    """Abort what still runs and wait for its cleanup, so no task outlives its system."""
    await system.tx.stop()
    await settle()


async def settle(rounds: int = 20) -> None:
    """Let the loop run what the last tick scheduled (runners, cleanups)."""
    for _ in range(rounds):
        await asyncio.sleep(0)


def transaction(rng: random.Random, priority: int | None = None) -> dict[str, Any]:
    """A queued transaction: random priority 0..100 unless given, one or two task lists."""
    two = rng.random() < TWO_LIST_SHARE
    return {
        "priority": rng.randint(0, 100) if priority is None else priority,
        "task_lists": [DRIVE, DRIVE] if two else [DRIVE_AND_TALK],
    }


async def register_many(tx: TransactionService, specs: Sequence[dict[str, Any]]) -> float:
    """Register ``specs``; returns the seconds the calls took."""
    start = time.perf_counter()
    for spec in specs:
        await tx.register(spec)
    return time.perf_counter() - start


async def timed_tick(tx: TransactionService) -> float:
    start = clock()
    await tx.tick()
    return clock() - start


clock: Callable[[], float] = time.perf_counter
"""What the timed figures read: wall time, or the process's CPU time with ``--clock cpu``."""


async def occupy_all(system: System, priority: Callable[[], int]) -> None:
    """Start one drive-and-talk transaction per robot, at ``priority()`` each."""
    ids = []
    for _ in range(system.robots):
        ids.append((await system.tx.register({"priority": priority(), "task_lists": [DRIVE_AND_TALK]})).id)
    await system.tx.tick()
    await settle()
    for tid in ids:
        got = await system.tx.get(tid)
        if got.state is not TransactionState.RUNNING:
            raise RuntimeError(f"setup: {tid} did not start ({got.state.value})")
        system.holders[got.leased[0].rsplit("-", 1)[0]] = tid


# -- measurements --------------------------------------------------------------------


@dataclass
class Row:
    robots: int
    queued: int
    kind: str
    times: list[float]
    started: int = 0
    note: str = ""

    @property
    def median(self) -> float:
        return median(self.times)

    @property
    def p90(self) -> float:
        return percentile(self.times, 90)


async def measure_busy(robots: int, queued: int, rounds: int, seed: int) -> tuple[Row, Row, Row]:
    """``empty``, ``steady`` and ``rescan`` ticks: every robot busy at priority 100."""
    system = await make_system(robots)
    await occupy_all(system, lambda: 100)
    tx = system.tx
    empty = []
    for index in range(rounds + 1):
        with quiet_gc():
            elapsed = await timed_tick(tx)
        if index:  # the first round warms up
            empty.append(elapsed)
    rng = random.Random(seed)
    await register_many(tx, [transaction(rng) for _ in range(queued)])
    running = system.dispatcher.runs
    steady = []
    for index in range(rounds + 1):
        with quiet_gc():
            elapsed = await timed_tick(tx)
        await settle()
        if index:
            steady.append(elapsed)
    interval = getattr(tx.config, "rescan_interval", None)  # none before issue 20: every tick re-scanned
    if interval is not None:
        tx.config.rescan_interval = 0.0
    rescan = []
    for _ in range(rounds):
        with quiet_gc():
            rescan.append(await timed_tick(tx))
        await settle()
    if interval is not None:
        tx.config.rescan_interval = interval
    started = queued - tx.queued_count()
    note = "" if started == 0 and system.dispatcher.runs == running else f"unexpected: {started} started"
    await close(system)
    return (
        Row(robots, 0, "empty", empty),
        Row(robots, queued, "steady", steady, started, note),
        Row(robots, queued, "rescan", rescan, started, note),
    )


async def measure_admission(robots: int, queued: int, rounds: int, seed: int) -> tuple[Row, Row, list[float]]:
    """The first tick on idle robots, on a fresh system each round; also registration rates."""
    ticks, launches, rates, started = [], [], [], []
    for _ in range(rounds):
        system = await make_system(robots)
        rng = random.Random(seed)
        specs = [transaction(rng) for _ in range(queued)]
        with quiet_gc():
            seconds = await register_many(system.tx, specs)
        rates.append(queued / seconds)
        with quiet_gc():
            start = clock()
            await system.tx.tick()
            ticked = clock()
            count = queued - system.tx.queued_count()
            # Listing does not yield, so no runner has moved yet; its time is left out.
            lists = sum(len(t.task_lists) for t in await system.tx.list(TransactionState.RUNNING))
            launch_start = clock()
            while system.dispatcher.runs < lists:
                await asyncio.sleep(0)
            launched = clock()
        ticks.append(ticked - start)
        launches.append((ticked - start) + (launched - launch_start))
        started.append(count)
        await close(system)
    count = int(median(started))
    return (
        Row(robots, queued, "admission", ticks, count),
        Row(robots, queued, "admission+launch", launches, count),
        rates,
    )


async def refill(system: System, rng: random.Random, robots_free: list[str]) -> None:
    """Start a low-priority drive-and-talk transaction on each robot in ``robots_free``."""
    ids = [
        (await system.tx.register({"priority": rng.randint(1, 50), "task_lists": [DRIVE_AND_TALK]})).id
        for _ in robots_free
    ]
    await system.tx.tick()
    await settle()
    for tid in ids:
        got = await system.tx.get(tid)
        if got.state is not TransactionState.RUNNING:
            raise RuntimeError(f"refill: {tid} did not start ({got.state.value})")
        system.holders[got.leased[0].rsplit("-", 1)[0]] = tid


async def measure_takeover(robots: int, queued: int, rounds: int, seed: int) -> Row:
    """A tick in which a priority-100 two-list transaction takes two bases over."""
    system = await make_system(robots)
    rng = random.Random(seed)
    await occupy_all(system, lambda: rng.randint(1, 50))
    tx = system.tx
    await register_many(tx, [transaction(rng, priority=0) for _ in range(queued)])
    await tx.tick()  # nothing starts: priority 0 displaces nothing
    await settle()
    times, notes = [], set()
    for index in range(rounds + 1):
        winner = await tx.register({"priority": 100, "task_lists": [DRIVE, DRIVE]})
        with quiet_gc():
            elapsed = await timed_tick(tx)
        got = await tx.get(winner.id)
        taken = sorted({rid.rsplit("-", 1)[0] for rid in got.leased})
        if got.state is not TransactionState.RUNNING or len(taken) != 2:
            notes.add(f"round {index}: winner {got.state.value} on {taken}")
        victims = [system.holders.pop(robot) for robot in taken if robot in system.holders]
        for victim in victims:
            await tx.wait(victim, timeout=30)
        if index:
            times.append(elapsed)
        await tx.abort(winner.id, "benchmark round over")
        await tx.wait(winner.id, timeout=30)
        await refill(system, rng, taken)
    await close(system)
    return Row(robots, queued + 1, "take-over", times, 1, "; ".join(sorted(notes)))


# -- profiling -----------------------------------------------------------------------


async def profile_tick(kind: str, robots: int, queued: int, seed: int, top: int) -> list[list[Any]]:
    """One tick of ``kind`` under cProfile; the ``top`` functions by own time."""
    if kind.startswith("admission"):
        system = await make_system(robots)
        rng = random.Random(seed)
        await register_many(system.tx, [transaction(rng) for _ in range(queued)])
    elif kind == "steady":
        system = await make_system(robots)
        await occupy_all(system, lambda: 100)
        rng = random.Random(seed)
        await register_many(system.tx, [transaction(rng) for _ in range(queued)])
    else:
        return []
    profiler = cProfile.Profile()
    profiler.enable()
    await system.tx.tick()
    profiler.disable()
    await close(system)
    stats = pstats.Stats(profiler)
    total = stats.total_tt  # type: ignore[attr-defined]
    rows = []
    entries = sorted(stats.stats.items(), key=lambda item: item[1][2], reverse=True)  # type: ignore[attr-defined]
    for (filename, line, name), (_cc, ncalls, tottime, cumtime, _callers) in entries[:top]:
        where = _short(filename)
        rows.append([f"{where}:{line} {name}", ncalls, tottime, 100 * tottime / total, cumtime])
    return rows


def _short(filename: str) -> str:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if filename.startswith(root):
        return os.path.relpath(filename, root)
    return os.path.basename(filename) if os.sep in filename else filename


# -- main ----------------------------------------------------------------------------


async def main(args: argparse.Namespace) -> None:
    robot_counts = [int(r) for r in args.robots.split(",")]
    print("bench_scheduler: transaction service queue tick and admission time")
    print(machine_line())
    print(
        f"rounds={args.rounds} queued={args.queued:,} robots={robot_counts} seed={args.seed} "
        f"clock={args.clock}; figures are medians of rounds, p90 over rounds"
    )
    rows: list[Row] = []
    registration: list[tuple[int, list[float]]] = []
    for robots in robot_counts:
        phase = time.perf_counter()
        empty, steady, rescan = await measure_busy(robots, args.queued, args.rounds, args.seed)
        admission, launch, rates = await measure_admission(robots, args.queued, args.rounds, args.seed)
        takeover = await measure_takeover(robots, args.queued, args.rounds, args.seed)
        rows += [empty, steady, rescan, admission, launch, takeover]
        registration.append((robots, rates))
        print(f"  measured R={robots} in {time.perf_counter() - phase:.1f} s", flush=True)

    kinds = ["empty", "steady", "rescan", "admission", "admission+launch", "take-over"]
    by_kind = {k: [r for r in rows if r.kind == k] for k in kinds}
    growth_of: dict[int, float] = {}
    for k in kinds:
        for row, g in zip(by_kind[k], growth([r.median for r in by_kind[k]]), strict=True):
            growth_of[id(row)] = g
    empty_of = {r.robots: r.median for r in by_kind["empty"]}
    table = []
    for k in kinds:
        for row in by_kind[k]:
            admits = row.started and k.startswith("admission")
            per_start = row.median / row.started * 1000 if admits else math.nan
            table.append(
                [
                    row.robots,
                    row.queued,
                    row.kind,
                    row.started if k != "empty" else None,
                    row.median * 1000,
                    row.p90 * 1000,
                    per_start,
                    growth_of[id(row)],
                    row.median / empty_of[row.robots] if k != "empty" else None,
                    row.note,
                ]
            )
    print_table(
        [
            "robots",
            "queued",
            "tick kind",
            "started",
            "median ms",
            "p90 ms",
            "ms/start",
            f"growth {TIMES}",
            f"vs empty {TIMES}",
            "note",
        ],
        table,
        title=f"Queue tick time (median of {args.rounds} rounds; growth = median / median at the previous "
        "robot count; vs empty = median / empty tick's median)",
        formats=[",", ",", None, ",", ".2f", ".2f", ".3f", ".1f", ".1f", None],
    )

    reg_rows = []
    for robots, rates in registration:
        rate = median(rates)
        reg_rows.append([robots, args.queued, rate, percentile(rates, 10), 1e6 / rate])
    print_table(
        ["robots", "calls/round", "median calls/s", "p10 calls/s", "µs/call"],
        reg_rows,
        title="Registration throughput (tx.register into a growing queue, median of rounds)",
        formats=[",", ",", ",.0f", ",.0f", ".1f"],
    )

    slow = [r for r in rows if r.median > args.profile_above and r.kind in ("steady", "admission")]
    for row in slow:
        hot = await profile_tick(row.kind, row.robots, args.queued, args.seed, args.profile_top)
        print_table(
            ["function", "calls", "own s", "own %", "cum s"],
            hot,
            title=f"Hot spots: one {row.kind} tick at {row.robots} robots, {args.queued:,} queued, "
            f"under cProfile (median {row.median:.2f} s > {args.profile_above} s; cProfile roughly doubles "
            "the time), by own time",
            formats=[None, ",", ".3f", ".1f", ".3f"],
        )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help="smoke run: 10 and 100 robots, 1,000 queued, 2 rounds"
    )
    parser.add_argument("--robots", default="10,100,1000", help="comma-separated robot counts")
    parser.add_argument("--queued", type=int, default=10_000, help="queued transactions")
    parser.add_argument("--rounds", type=int, default=5, help="rounds per tick kind (median reported)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the random priorities")
    parser.add_argument(
        "--profile-above", type=float, default=2.0, help="profile steady/admission ticks slower than this (s)"
    )
    parser.add_argument("--profile-top", type=int, default=12, help="functions listed per profile")
    parser.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="time ticks by wall clock or by this process's CPU time (steadier on a shared machine)",
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.robots = "10,100"
        args.queued = min(args.queued, 1_000)
        args.rounds = min(args.rounds, 2)
    return args


if __name__ == "__main__":
    started = time.perf_counter()
    arguments = parse_args()
    if arguments.clock == "cpu":
        clock = time.process_time
    asyncio.run(main(arguments))
    print(f"\ntotal wall time {time.perf_counter() - started:.1f} s")
