"""Event ids across processes (issue 20): what numbering the events on the NATS server costs.

Run from the repository root::

    .venv/bin/python benchmarks/bench_eventlog.py            # about half a minute
    .venv/bin/python benchmarks/bench_eventlog.py --quick    # smoke run

Three ways to publish a logged event, measured in alternating rounds in one run on one
nats-server (started here, or ``--nats-url``), each with a subscriber on a connection of its own:

* ``in-process``: the in-process bus with :class:`EventLog` (memory store): the one-process default;
* ``nats, local ids``: :class:`EventLog` over a NatsBus, ids numbered by the publishing process (what
  one process on NATS did before; wrong as soon as a second process publishes);
* ``nats, stream ids``: :class:`StreamEventLog`: a JetStream publish, the stream's sequence is the id,
  republished to the subscribers (candidate (a), the one chosen).

For each: the publish (until ``await bus.publish`` returns) and publish→deliver, one event at a
time, p50 and p99 in µs with the ratio to ``nats, local ids`` (the median of per-round ratios); then
the rate with two publishers at once (events/s). Candidate (b), ids from a store sequence taken in
blocks, costs one counter round trip per block but breaks resumption; a simulation counts the
events a client resuming after the last id it received would miss (two publishers, blocks of
``--block`` ids, events interleaved one by one). The machine is shared: the load average is printed
at the start and the end. This script never asserts a timing.
"""

from __future__ import annotations

import argparse
import asyncio
import time
import uuid
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from _stats import load_line, machine_line, median, print_table, summarize
from bench_bus import nats_server

from txrobot.services.eventlog import EventLog, LoggedBus, StreamEventLog
from txrobot.shared.bus import Bus, InProcessBus, NatsBus
from txrobot.shared.store import make_store


@dataclass
class Setup:
    publishers: list[Bus]
    subscriber: Bus
    closers: list[Callable[[], Awaitable[None]]]

    async def close(self) -> None:
        for close in self.closers:
            await close()


async def in_process() -> Setup:
    store = make_store("memory:")
    await store.open()
    bus = InProcessBus()
    log = EventLog(store, bus)
    await log.start()
    logged = LoggedBus(bus, log)
    return Setup([logged, logged], logged, [log.stop, logged.close, store.close])


async def nats_local(url: str) -> Setup:
    prefix = f"b{uuid.uuid4().hex[:10]}"
    publishers, closers = [], []
    for _ in range(2):
        store = make_store("memory:")
        await store.open()
        bus = await NatsBus.connect(url, prefix=prefix)
        log = EventLog(store, bus)  # type: ignore[arg-type]
        await log.start()
        publishers.append(LoggedBus(bus, log))
        closers += [log.stop, bus.close, store.close]
    subscriber = await NatsBus.connect(url, prefix=prefix)
    return Setup(publishers, subscriber, [*closers, subscriber.close])


async def nats_stream(url: str) -> Setup:
    prefix = f"b{uuid.uuid4().hex[:10]}"
    publishers, closers = [], []
    for _ in range(2):
        bus = await NatsBus.connect(url, prefix=prefix)
        log = StreamEventLog(bus)
        await log.start()
        publishers.append(LoggedBus(bus, log))
        closers += [log.stop, bus.close]
    subscriber = await NatsBus.connect(url, prefix=prefix)
    return Setup(publishers, subscriber, [*closers, subscriber.close])


async def latency_round(setup: Setup, events: int) -> tuple[list[float], list[float]]:
    sub = setup.subscriber.subscribe("bench.logged", maxsize=events + 10)
    if isinstance(setup.subscriber, NatsBus):
        await setup.subscriber.flush()
    publish, deliver = [], []
    for i in range(events):
        start = time.perf_counter()
        await setup.publishers[i % 2].publish("bench.logged", {"i": i})
        published = time.perf_counter()
        await sub.get(timeout=10)
        done = time.perf_counter()
        publish.append((published - start) * 1e6)
        deliver.append((done - start) * 1e6)
    sub.close()
    return publish, deliver


async def rate_round(setup: Setup, events: int) -> float:
    async def burst(bus: Bus) -> None:
        for i in range(events // 2):
            await bus.publish("bench.rate", {"i": i})

    start = time.perf_counter()
    await asyncio.gather(*(burst(bus) for bus in setup.publishers))
    return events / (time.perf_counter() - start)


def block_misses(events: int, block: int) -> tuple[int, int]:
    """Candidate (b): two publishers take ids in blocks and publish alternately; a client that
    received every event so far resumes after the highest id it saw. How many of the events it is
    shown later have an id below that (so ``after=`` would skip them), and of how many."""
    block_of = [(1, block), (block + 1, 2 * block)]  # each publisher's current block, inclusive
    next_id, top = [1, block + 1], 2 * block
    seen_max, missed = 0, 0
    for i in range(events):
        who = i % 2
        event_id = next_id[who]
        next_id[who] += 1
        if next_id[who] > block_of[who][1]:  # used up: the next block from the store
            block_of[who], next_id[who], top = (top + 1, top + block), top + 1, top + block
        if event_id < seen_max:
            missed += 1
        seen_max = max(seen_max, event_id)
    return missed, events


async def main(args: argparse.Namespace) -> None:
    print(machine_line())
    print(load_line("start"))
    with nats_server(args.nats_url) as url:
        makers: dict[str, Callable[[], Awaitable[Setup]]] = {
            "in-process": in_process,
            "nats, local ids": lambda: nats_local(url),
            "nats, stream ids": lambda: nats_stream(url),
        }
        publish: dict[str, list[float]] = {name: [] for name in makers}
        deliver: dict[str, list[float]] = {name: [] for name in makers}
        p50s: dict[str, list[tuple[float, float]]] = {name: [] for name in makers}
        rates: dict[str, list[float]] = {name: [] for name in makers}
        for _ in range(args.rounds):
            for name, make in makers.items():
                setup = await make()
                try:
                    pub, dlv = await latency_round(setup, args.events)
                    publish[name] += pub
                    deliver[name] += dlv
                    p50s[name].append((median(pub), median(dlv)))
                    rates[name].append(await rate_round(setup, args.rate_events))
                finally:
                    await setup.close()
        base = "nats, local ids"
        rows = []
        for name in makers:
            pub, dlv = summarize(publish[name]), summarize(deliver[name])
            ratio_pub = median([p[0] / b[0] for p, b in zip(p50s[name], p50s[base], strict=True)])
            ratio_dlv = median([p[1] / b[1] for p, b in zip(p50s[name], p50s[base], strict=True)])
            rows.append(
                (name, pub.p50, pub.p99, ratio_pub, dlv.p50, dlv.p99, ratio_dlv, median(rates[name]))
            )
        headers = ["publisher", "publish p50 µs", "p99", "/ local", "→deliver p50 µs", "p99", "/ local"]
        print_table(
            [*headers, "events/s (2 pubs)"],
            rows,
            title=f"logged events: {args.rounds} rounds of {args.events} one at a time, "
            f"{args.rate_events} for the rate",
            formats=[None, ".0f", ".0f", ".2f", ".0f", ".0f", ".2f", ",.0f"],
        )
    missed, total = block_misses(args.events * 10, args.block)
    print(
        f"\ncandidate (b), blocks of {args.block} ids: a client resuming after the last id it received "
        f"would skip {missed} of {total} events ({missed / total:.0%}); with a sequence per event (block 1) "
        f"ids interleave in commit order only if commits do (none here: {block_misses(total, 1)[0]} skipped)"
    )
    print(load_line("end"))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--nats-url", help="a running NATS server (default: start one)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--events", type=int, default=400, help="events per latency round")
    parser.add_argument("--rate-events", type=int, default=2000, help="events per rate round")
    parser.add_argument("--block", type=int, default=100, help="ids per block for candidate (b)")
    parser.add_argument("--quick", action="store_true", help="a smoke run")
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds, args.events, args.rate_events = 1, 50, 200
    return args


if __name__ == "__main__":
    asyncio.run(main(parse_args()))
