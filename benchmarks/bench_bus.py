"""Publish→deliver latency and throughput of the in-process bus.

Run from the repository root::

    .venv/bin/python benchmarks/bench_bus.py            # full run (about 2 minutes)
    .venv/bin/python benchmarks/bench_bus.py --quick    # smoke run (seconds)

What it measures, with 1, 10 and 100 subscribers (each an asyncio task that
awaits ``sub.get()`` in a loop):

* **latency**: one message at a time. The publisher stamps
  ``time.perf_counter_ns()`` into the payload just before ``publish`` and then
  waits until the last subscriber has the message, so nothing queues up; each
  subscriber records ``perf_counter_ns() - stamp`` as soon as ``get()``
  returns. "all" is over every delivery (subscriber k of N waits for the k-1
  before it, so this grows with N); "last" is the fan-out completion time
  (when the last subscriber has it).
* **throughput**: a burst of messages published back to back, then drained by
  the subscribers (queues large enough that nothing is dropped).
* the same harness on bare ``asyncio.Queue`` objects (one per subscriber,
  ``put_nowait`` fan-out) as the **baseline** measured in the same run; the
  tables print bus/baseline ratios (the median of the per-round ratios).
* exact vs wildcard patterns (``bench.x``, ``bench.*``, ``bench.**``, ``**``) for
  100 subscribers, including the publish cost when the bus's route cache
  misses (it is cleared whenever a subscription opens or closes).
* the anchor of the issue: ROS 2 intra-process delivery, ~140 µs mean on a
  laptop (irobot-ros/ros2-performance), next to our mean and p50.

Every figure is the median over ``--rounds`` rounds (bus and baseline rounds
alternate); the machine is noisy, so read ratios, not absolute numbers. This
script never asserts a timing.
"""

from __future__ import annotations

import argparse
import asyncio
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from _stats import TIMES, machine_line, median, print_table, quiet_gc, summarize

from txrobot.shared.bus import InProcessBus, Overflow

ROS2_INTRA_PROCESS_MEAN_US = 140.0
"""irobot-ros/ros2-performance: intra-process publish→deliver mean on a laptop."""

TOPIC = "bench.x"
PATTERNS = ("bench.x", "bench.*", "bench.**", "**")

Publish = Callable[[dict[str, Any]], Awaitable[Any]]


@dataclass
class Endpoints:
    """A publish function and one getter per subscriber, for the bus or the baseline."""

    publish: Publish
    getters: list[Callable[[], Awaitable[dict[str, Any]]]]
    dropped: Callable[[], int]
    close: Callable[[], None]


def bus_endpoints(subscribers: int, pattern: str, maxsize: int) -> Endpoints:
    bus = InProcessBus()
    subs = [
        bus.subscribe(pattern, maxsize=maxsize, overflow=Overflow.DROP_OLDEST, owner=None)
        for _ in range(subscribers)
    ]

    async def publish(payload: dict[str, Any]) -> Any:
        return await bus.publish(TOPIC, payload)

    def getter(sub):
        async def get() -> dict[str, Any]:
            return (await sub.get()).payload

        return get

    def close() -> None:
        for sub in subs:
            sub.close()

    return Endpoints(publish, [getter(s) for s in subs], lambda: sum(s.dropped for s in subs), close)


def queue_endpoints(subscribers: int, maxsize: int) -> Endpoints:
    queues: list[asyncio.Queue[dict[str, Any]]] = [asyncio.Queue(maxsize) for _ in range(subscribers)]

    async def publish(payload: dict[str, Any]) -> Any:
        for queue in queues:
            queue.put_nowait(payload)
        return payload

    def getter(queue):
        async def get() -> dict[str, Any]:  # the same extra coroutine layer as the bus getter
            return await queue.get()

        return get

    return Endpoints(publish, [getter(q) for q in queues], lambda: 0, lambda: None)


def make_endpoints(impl: str, subscribers: int, pattern: str, maxsize: int) -> Endpoints:
    if impl == "bus":
        return bus_endpoints(subscribers, pattern, maxsize)
    return queue_endpoints(subscribers, maxsize)


# -- latency -------------------------------------------------------------------


@dataclass
class LatencyRound:
    all_ns: list[int]
    last_ns: list[int]


async def latency_round(
    impl: str, subscribers: int, pattern: str, messages: int, warmup: int
) -> LatencyRound:
    """Publish ``messages`` one at a time; each waits until every subscriber has it."""
    ends = make_endpoints(impl, subscribers, pattern, maxsize=16)
    all_ns: list[int] = []
    last_ns: list[int] = []
    remaining = [0]
    done = asyncio.Event()
    perf = time.perf_counter_ns

    async def consume(get: Callable[[], Awaitable[dict[str, Any]]]) -> None:
        record = all_ns.append
        while True:
            payload = await get()
            elapsed = perf() - payload["t0"]
            record(elapsed)
            remaining[0] -= 1
            if remaining[0] == 0:
                last_ns.append(elapsed)
                done.set()

    tasks = [asyncio.create_task(consume(get)) for get in ends.getters]
    await asyncio.sleep(0)  # every consumer is now waiting in get()
    publish = ends.publish
    with quiet_gc():
        for i in range(warmup + messages):
            if i == warmup:
                all_ns.clear()
                last_ns.clear()
            remaining[0] = subscribers
            done.clear()
            await publish({"t0": perf(), "i": i})
            await done.wait()
    for task in tasks:
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    ends.close()
    return LatencyRound(all_ns, last_ns)


# -- throughput ----------------------------------------------------------------


@dataclass
class ThroughputRound:
    seconds: float
    publish_seconds: float
    messages: int
    deliveries: int
    dropped: int


async def throughput_round(impl: str, subscribers: int, pattern: str, messages: int) -> ThroughputRound:
    """Publish ``messages`` back to back, then let the subscribers drain them."""
    ends = make_endpoints(impl, subscribers, pattern, maxsize=messages + 1)
    delivered = [0]

    async def consume(get: Callable[[], Awaitable[dict[str, Any]]]) -> None:
        for _ in range(messages):
            await get()
        delivered[0] += messages

    tasks = [asyncio.create_task(consume(get)) for get in ends.getters]
    await asyncio.sleep(0)
    publish = ends.publish
    with quiet_gc():
        start = time.perf_counter()
        for i in range(messages):
            await publish({"i": i})
        published = time.perf_counter()
        await asyncio.gather(*tasks)
        end = time.perf_counter()
    dropped = ends.dropped()
    ends.close()
    return ThroughputRound(end - start, published - start, messages, delivered[0], dropped)


# -- route cache -----------------------------------------------------------------


async def publish_cost_round(subscribers: int, pattern: str, samples: int) -> tuple[list[int], list[int]]:
    """Publish-only time with a cached route and right after the route cache was cleared.

    The bus caches each topic's route (its matching subscriptions) and clears
    the cache whenever a subscription opens or closes; opening and closing an
    unrelated subscription forces the next publish to match every pattern
    again. Nobody reads, so the queues (maxsize 16) drop their oldest events.
    """
    bus = InProcessBus()
    subs = [bus.subscribe(pattern, maxsize=16, owner=None) for _ in range(subscribers)]
    perf = time.perf_counter_ns
    warm: list[int] = []
    cold: list[int] = []
    await bus.publish(TOPIC, {"i": -1})
    with quiet_gc():
        for i in range(samples):
            bus.subscribe("unrelated.topic", owner=None).close()  # clears the route cache
            start = perf()
            await bus.publish(TOPIC, {"i": i})
            middle = perf()
            await bus.publish(TOPIC, {"i": i})
            end = perf()
            cold.append(middle - start)
            warm.append(end - middle)
    for sub in subs:
        sub.close()
    return warm, cold


# -- the runs ------------------------------------------------------------------


@dataclass
class LatencyResult:
    mean_us: float
    p50_us: float
    p99_us: float
    last_mean_us: float
    last_p50_us: float
    deliveries: int


def summarize_latency(rounds: list[LatencyRound]) -> LatencyResult:
    alls = [summarize(r.all_ns) for r in rounds]
    lasts = [summarize(r.last_ns) for r in rounds]
    return LatencyResult(
        mean_us=median(s.mean for s in alls) / 1000,
        p50_us=median(s.p50 for s in alls) / 1000,
        p99_us=median(s.p99 for s in alls) / 1000,
        last_mean_us=median(s.mean for s in lasts) / 1000,
        last_p50_us=median(s.p50 for s in lasts) / 1000,
        deliveries=alls[0].count,
    )


async def compare_latency(
    subscribers: int, pattern: str, messages: int, warmup: int, rounds: int, baseline: bool = True
) -> tuple[LatencyResult, LatencyResult | None, float, float]:
    """Bus (and baseline) latency; returns the two results and the median per-round mean / last ratios."""
    bus_rounds, queue_rounds, ratios, last_ratios = [], [], [], []
    for index in range(rounds):
        order = ("bus", "queue") if index % 2 == 0 else ("queue", "bus")
        got = {}
        for impl in order:
            if impl == "queue" and not baseline:
                continue
            got[impl] = await latency_round(impl, subscribers, pattern, messages, warmup)
        bus_rounds.append(got["bus"])
        if baseline:
            queue_rounds.append(got["queue"])
            b, q = summarize(got["bus"].all_ns), summarize(got["queue"].all_ns)
            ratios.append(b.mean / q.mean)
            bl, ql = summarize(got["bus"].last_ns), summarize(got["queue"].last_ns)
            last_ratios.append(bl.mean / ql.mean)
    bus = summarize_latency(bus_rounds)
    queue = summarize_latency(queue_rounds) if baseline else None
    return bus, queue, median(ratios), median(last_ratios)


@dataclass
class ThroughputResult:
    messages_per_s: float
    deliveries_per_s: float
    publish_per_s: float
    dropped: int


def summarize_throughput(rounds: list[ThroughputRound]) -> ThroughputResult:
    return ThroughputResult(
        messages_per_s=median(r.messages / r.seconds for r in rounds),
        deliveries_per_s=median(r.deliveries / r.seconds for r in rounds),
        publish_per_s=median(r.messages / r.publish_seconds for r in rounds),
        dropped=sum(r.dropped for r in rounds),
    )


async def compare_throughput(
    subscribers: int, pattern: str, messages: int, rounds: int, baseline: bool = True
) -> tuple[ThroughputResult, ThroughputResult | None, float]:
    bus_rounds, queue_rounds, ratios = [], [], []
    for index in range(rounds):
        order = ("bus", "queue") if index % 2 == 0 else ("queue", "bus")
        got = {}
        for impl in order:
            if impl == "queue" and not baseline:
                continue
            got[impl] = await throughput_round(impl, subscribers, pattern, messages)
        bus_rounds.append(got["bus"])
        if baseline:
            queue_rounds.append(got["queue"])
            ratios.append(got["bus"].seconds / got["queue"].seconds)
    queue = summarize_throughput(queue_rounds) if baseline else None
    return summarize_throughput(bus_rounds), queue, median(ratios)


def scaled(count: int, subscribers: int, per_delivery_cap: int) -> int:
    """Messages for ``subscribers`` so that messages * subscribers stays under a cap."""
    return max(1, min(count, per_delivery_cap // subscribers))


async def main(args: argparse.Namespace) -> None:
    counts = [int(c) for c in args.subscribers.split(",")]
    print("bench_bus: in-process bus publish→deliver latency and throughput")
    print(machine_line())
    print(
        f"rounds={args.rounds} latency messages={args.messages} (capped at {args.delivery_cap:,} deliveries "
        f"per round) warmup={args.warmup} burst={args.burst} (same cap); figures are medians of rounds"
    )

    latency_rows, anchor_rows = [], []
    for n in counts:
        messages = scaled(args.messages, n, args.delivery_cap)
        bus, queue, ratio, last_ratio = await compare_latency(
            n, "bench.*", messages, args.warmup, args.rounds
        )
        assert queue is not None
        pair = (("bus bench.*", bus, ratio, last_ratio), ("asyncio.Queue", queue, 1.0, 1.0))
        for name, result, r, rl in pair:
            latency_rows.append(
                [n, name, messages, result.mean_us, result.p50_us, result.p99_us, result.last_mean_us, r, rl]
            )
        anchor = ROS2_INTRA_PROCESS_MEAN_US
        anchor_rows.append(
            [
                n,
                bus.mean_us,
                bus.p50_us,
                bus.last_mean_us,
                anchor,
                anchor / bus.mean_us,
                anchor / bus.last_mean_us,
            ]
        )
    print_table(
        [
            "subs",
            "impl",
            "msgs/round",
            "mean µs",
            "p50 µs",
            "p99 µs",
            "last mean µs",
            f"bus/base mean {TIMES}",
            f"bus/base last {TIMES}",
        ],
        latency_rows,
        title="Latency: publish one message, wait until every subscriber has it (all deliveries; "
        "'last' = fan-out complete)",
        formats=[None, None, ",", ".1f", ".1f", ".1f", ".1f", ".2f", ".2f"],
    )

    print_table(
        [
            "subs",
            "our mean µs",
            "our p50 µs",
            "our last mean µs",
            "ROS 2 mean µs",
            f"140/our mean {TIMES}",
            f"140/our last {TIMES}",
        ],
        anchor_rows,
        title="Anchor: ROS 2 intra-process delivery ~140 µs mean on a laptop (irobot-ros/ros2-performance; "
        "not measured here)",
        formats=[None, ".1f", ".1f", ".1f", ".0f", ".1f", ".1f"],
    )

    throughput_rows = []
    for n in counts:
        messages = scaled(args.burst, n, args.delivery_cap)
        bus, queue, ratio = await compare_throughput(n, "bench.*", messages, args.rounds)
        assert queue is not None
        for name, result, r in (("bus bench.*", bus, ratio), ("asyncio.Queue", queue, 1.0)):
            throughput_rows.append(
                [
                    n,
                    name,
                    messages,
                    result.messages_per_s,
                    result.deliveries_per_s,
                    result.publish_per_s,
                    result.dropped,
                    r,
                ]
            )
    print_table(
        [
            "subs",
            "impl",
            "burst",
            "msgs/s",
            "deliveries/s",
            "publish-only msgs/s",
            "dropped",
            f"bus/base time {TIMES}",
        ],
        throughput_rows,
        title="Throughput: publish a burst back to back, then drain (msgs/s = burst / (publish + drain))",
        formats=[None, None, ",", ",.0f", ",.0f", ",.0f", None, ".2f"],
    )

    n = args.pattern_subscribers
    pattern_rows = []
    exact_mean = exact_time = None
    lat_messages = scaled(args.messages, n, args.delivery_cap)
    burst = scaled(args.burst, n, args.delivery_cap)
    for pattern in PATTERNS:
        lat, _, _, _ = await compare_latency(
            n, pattern, lat_messages, args.warmup, args.rounds, baseline=False
        )
        thr, _, _ = await compare_throughput(n, pattern, burst, args.rounds, baseline=False)
        costs = [await publish_cost_round(n, pattern, args.route_samples) for _ in range(args.rounds)]
        warm_us = median(median(w) for w, _ in costs) / 1000
        cold_us = median(median(c) for _, c in costs) / 1000
        if exact_mean is None:
            exact_mean, exact_time = lat.mean_us, 1 / thr.messages_per_s
        pattern_rows.append(
            [
                pattern,
                lat.mean_us,
                lat.p50_us,
                lat.p99_us,
                lat.last_mean_us,
                thr.messages_per_s,
                thr.deliveries_per_s,
                warm_us,
                cold_us,
                lat.mean_us / exact_mean,
                (1 / thr.messages_per_s) / exact_time,
            ]
        )
    print_table(
        [
            "pattern",
            "mean µs",
            "p50 µs",
            "p99 µs",
            "last mean µs",
            "msgs/s",
            "deliveries/s",
            "publish µs cached",
            "publish µs miss",
            f"latency/exact {TIMES}",
            f"burst time/exact {TIMES}",
        ],
        pattern_rows,
        title=f"Patterns: {n} subscribers all on the same pattern, topic {TOPIC!r} "
        f"({lat_messages:,} latency msgs, burst {burst:,}; publish-only µs = median of "
        f"{args.route_samples:,} publishes with the route cached / right after a cache clear)",
        formats=[None, ".1f", ".1f", ".1f", ".1f", ",.0f", ",.0f", ".1f", ".1f", ".2f", ".2f"],
    )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: few messages, 2 rounds")
    parser.add_argument("--rounds", type=int, default=5, help="rounds per measurement (median reported)")
    parser.add_argument("--messages", type=int, default=10_000, help="latency messages per round")
    parser.add_argument("--warmup", type=int, default=200, help="latency messages discarded per round")
    parser.add_argument("--burst", type=int, default=20_000, help="messages per throughput burst")
    parser.add_argument(
        "--delivery-cap",
        type=int,
        default=200_000,
        help="cap on messages * subscribers per round (fewer messages for many subscribers)",
    )
    parser.add_argument("--subscribers", default="1,10,100", help="comma-separated subscriber counts")
    parser.add_argument(
        "--pattern-subscribers", type=int, default=100, help="subscribers in the pattern table"
    )
    parser.add_argument(
        "--route-samples", type=int, default=2_000, help="publishes per round in the route-cache columns"
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds = min(args.rounds, 2)
        args.messages = min(args.messages, 500)
        args.warmup = min(args.warmup, 50)
        args.burst = min(args.burst, 2_000)
        args.delivery_cap = min(args.delivery_cap, 20_000)
        args.route_samples = min(args.route_samples, 200)
    return args


if __name__ == "__main__":
    started = time.perf_counter()
    asyncio.run(main(parse_args()))
    print(f"\ntotal wall time {time.perf_counter() - started:.1f} s")
