"""Websocket fan-out latency of the gateway to 1, 100 and 1000 subscribers, against a bare app.

Run from the repository root::

    .venv/bin/python benchmarks/bench_gateway_ws.py            # full run (about 25 s)
    .venv/bin/python benchmarks/bench_gateway_ws.py --quick    # smoke run (a few seconds)

The txrobot gateway and the bare baseline run in fresh spawned processes
(see ``_gateway.py``); this process is only the load generator.

A light websocket client (``_wsclient.py``: an ``asyncio.Protocol`` per
connection, no task per connection, no compression offered) connects to
``/ws?token=...&topics=Topic``; each message is ``POST /events`` of
``{"type": "Topic", "payload": {"t": time.time_ns(), "i": i}}``, and the next
one is sent once every subscriber has it. Latency = receive ``time_ns`` -
``t`` (one clock on one machine); "all" is over every delivery, "last" is
when the last subscriber had it (fan-out complete). The bare server fans out
through one ``asyncio.Queue`` and one sender task per connection, like the
gateway.

Server CPU is the server process's ``time.process_time()`` (every thread),
asked over the pipe before and after each round. Figures are medians over
``--rounds`` rounds, txrobot and bare rounds alternating; ratios are
txrobot/bare, the median of the per-round ratios. The machine is shared and
noisy (the load average is printed): read ratios, not absolute numbers. All
traffic is on 127.0.0.1 with bounded counts. This script never asserts a
timing.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import itertools
import json
import time
from dataclasses import dataclass, field

import _gateway
from _gateway import ServerProcess
from _http import Endpoint, RawHttp
from _stats import TIMES, Cell, nanmedian, percentile, print_table, quiet_gc
from _wsclient import EVENT_TYPE, Collector, WsClient, connect_subscribers


@dataclass
class FanoutRound:
    all_ns: list[int] = field(default_factory=list)
    last_ns: list[int] = field(default_factory=list)
    missing: int = 0
    messages: int = 0
    server_cpu: float = 0.0
    client_cpu: float = 0.0

    def p_all(self, q: float) -> float:
        return percentile(self.all_ns, q) / 1e6

    def p_last(self, q: float) -> float:
        return percentile(self.last_ns, q) / 1e6


async def fanout_round(
    server: ServerProcess, clients: list[WsClient], collector: Collector, messages: int, warmup: int
) -> FanoutRound:
    connection = await RawHttp.open(server.http_port)
    port = server.http_port
    result = FanoutRound(messages=messages)
    counter = itertools.count()

    async def publish_one(record: bool) -> None:
        index = next(counter)
        done = collector.expect(index, len(clients))
        body = json.dumps({"type": EVENT_TYPE, "payload": {"t": time.time_ns(), "i": index}})
        status, reply = await connection.request(Endpoint("", "POST", "/events", body, auth=True).raw(port))
        if status != 202:
            raise RuntimeError(f"POST /events answered {status}: {reply[:300]!r}")
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(done, 10)
        if record:
            result.all_ns.extend(collector.latencies)
            if len(collector.latencies) == len(clients):
                result.last_ns.append(max(collector.latencies))
            result.missing += len(clients) - len(collector.latencies)

    try:
        for _ in range(warmup):
            await publish_one(False)
        with quiet_gc():
            cpu_server, cpu_client = server.cpu_seconds(), time.process_time()
            for _ in range(messages):
                await publish_one(True)
            result.server_cpu = server.cpu_seconds() - cpu_server
            result.client_cpu = time.process_time() - cpu_client
    finally:
        connection.close()
    return result


@dataclass
class _Fanout:
    """Both servers' rounds at one subscriber count."""

    subscribers: int
    messages: int
    rounds: dict[str, list[FanoutRound]] = field(default_factory=lambda: {"txrobot": [], "bare": []})
    connect_s: dict[str, float] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)


async def _measure(args: argparse.Namespace, servers: dict[str, ServerProcess], fanout: _Fanout) -> None:
    """Connect the subscribers to both servers, run the rounds alternating, close the clients."""
    collectors = {"txrobot": Collector(), "bare": Collector()}
    clients: dict[str, list[WsClient]] = {}
    try:
        for name, server in servers.items():
            started = time.perf_counter()
            clients[name] = await connect_subscribers(server.http_port, fanout.subscribers, collectors[name])
            fanout.connect_s[name] = time.perf_counter() - started
        for _ in range(args.rounds):
            for name, server in servers.items():
                fanout.rounds[name].append(
                    await fanout_round(
                        server, clients[name], collectors[name], fanout.messages, args.ws_warmup
                    )
                )
    finally:
        for group in clients.values():
            for client in group:
                client.close()
        await asyncio.sleep(0.5)
    fanout.dropped = {name: sum(c.closed_by_server for c in group) for name, group in clients.items()}


def _rows(fanout: _Fanout) -> list[list[Cell]]:
    """The table's txrobot and bare rows at one subscriber count."""
    tx_rounds, bare_rounds = fanout.rounds["txrobot"], fanout.rounds["bare"]
    pairs = list(zip(tx_rounds, bare_rounds, strict=True))
    ratio_p50 = nanmedian([t.p_all(50) / b.p_all(50) for t, b in pairs])
    ratio_last = nanmedian([t.p_last(50) / b.p_last(50) for t, b in pairs])
    deliveries = fanout.messages * fanout.subscribers
    rows: list[list[Cell]] = []
    for name, rounds, ratios in (
        ("txrobot", tx_rounds, (ratio_p50, ratio_last)),
        ("bare", bare_rounds, (1.0, 1.0)),
    ):
        rows.append(
            [
                fanout.subscribers,
                name,
                fanout.messages,
                fanout.connect_s[name],
                nanmedian([r.p_all(50) for r in rounds]),
                nanmedian([r.p_all(99) for r in rounds]),
                nanmedian([r.p_last(50) for r in rounds]),
                nanmedian([r.p_last(99) for r in rounds]),
                nanmedian([1e6 * r.server_cpu / deliveries for r in rounds]),
                nanmedian([1e6 * r.client_cpu / deliveries for r in rounds]),
                sum(r.missing for r in rounds) + fanout.dropped[name],
                *ratios,
            ]
        )
    return rows


async def bench_ws(args: argparse.Namespace, tx: ServerProcess, bare: ServerProcess) -> None:
    rows: list[list[Cell]] = []
    for subscribers in args.subscribers:
        messages = max(args.ws_min_messages, min(args.ws_messages, args.ws_deliveries // subscribers))
        fanout = _Fanout(subscribers, messages)
        await _measure(args, {"txrobot": tx, "bare": bare}, fanout)
        rows += _rows(fanout)
    print_table(
        [
            "subs",
            "server",
            "msgs/round",
            "connect s",
            "all p50 ms",
            "all p99 ms",
            "last p50 ms",
            "last p99 ms",
            "srv µs/deliv",
            "cli µs/deliv",
            "missing",
            f"p50 vs bare {TIMES}",
            f"last p50 vs bare {TIMES}",
        ],
        rows,
        title="Websocket fan-out: POST /events -> every subscriber, one message at a time "
        f"({args.rounds} rounds, medians; 'last' = fan-out complete; µs/deliv = CPU time / deliveries)",
        formats=[",", None, None, ".1f", ".2f", ".2f", ".2f", ".2f", ".1f", ".1f", None, ".2f", ".2f"],
    )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = _gateway.make_parser(__doc__, "smoke run: 1 and 20 subscribers, few messages, 2 rounds")
    _gateway.add_rounds(parser, "websocket")
    parser.add_argument(
        "--subscribers", default="1,100,1000", help="comma-separated websocket subscriber counts"
    )
    parser.add_argument("--ws-messages", type=int, default=200, help="most messages per fan-out round")
    parser.add_argument(
        "--ws-deliveries", type=int, default=30_000, help="cap on messages * subscribers per fan-out round"
    )
    parser.add_argument("--ws-min-messages", type=int, default=20, help="fewest messages per fan-out round")
    parser.add_argument("--ws-warmup", type=int, default=3, help="unmeasured messages per fan-out round")
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds = min(args.rounds, 2)
        args.subscribers = "1,20"
        args.ws_messages = min(args.ws_messages, 20)
        args.ws_min_messages = min(args.ws_min_messages, 5)
    args.subscribers = [int(n) for n in str(args.subscribers).split(",") if n.strip()]
    return args


if __name__ == "__main__":
    arguments = parse_args()
    _gateway.run(
        "bench_gateway_ws: websocket fan-out of the gateway over loopback",
        f"rounds={arguments.rounds} subscribers={arguments.subscribers}",
        "ws",
        bench_ws,
        arguments,
    )
