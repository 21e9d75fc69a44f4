"""REST throughput and latency of the gateway against a bare FastAPI app, over loopback.

Run from the repository root::

    .venv/bin/python benchmarks/bench_gateway_rest.py            # full run (about 1 minute)
    .venv/bin/python benchmarks/bench_gateway_rest.py --quick    # smoke run (a few seconds)

The txrobot gateway and the bare baseline run in fresh spawned processes
(see ``_gateway.py``); this process is only the load generator.

``--requests`` requests per round over ``--concurrency`` keep-alive
connections (each connection sends its next request when the previous answer
is in), after ``--warmup`` unmeasured ones. Read: ``GET /transactions/{id}``
(a finished ``Wait`` transaction) against the bare ``GET /item/{id}``; write:
``POST /transactions`` of one task list with ``{"kind": "Wait",
"parameters": {"seconds": 0}}`` and the bearer token against the bare ``POST
/echo`` of the same body. The client is a minimal HTTP/1.1 client on asyncio
streams (``_http.py``) that costs far less CPU than the servers; ``--client
httpx`` uses ``httpx.AsyncClient`` instead, and the "client check" table
compares both on the bare GET. Every POST round adds transactions to the
service's history, so a table lists the POST rounds in order with the number
of transactions kept.

Server CPU is the server process's ``time.process_time()`` (every thread; 100 %
= one core), asked over the pipe before and after each round. With
``--profile`` (the default) the txrobot server runs under cProfile (CPU-time
clock) for one more POST round, and the hot spots are printed. Figures are
medians over ``--rounds`` rounds, txrobot and bare rounds alternating; ratios
are txrobot/bare, the median of the per-round ratios. The machine is shared
and noisy (the load average is printed): read ratios, not absolute numbers.
All traffic is on 127.0.0.1 with bounded counts. This script never asserts a
timing.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import _gateway
import httpx
from _gateway import HOST, ServerProcess
from _hotspots import print_hot_spots
from _http import Endpoint, RawHttp
from _stats import TIMES, Cell, nanmedian, percentile, print_table, quiet_gc

HISTORY = 10_000
"""Ended transactions the transaction service keeps (``TransactionConfig.history``)."""
WAIT_BODY = json.dumps({"task_lists": [{"tasks": [{"kind": "Wait", "parameters": {"seconds": 0}}]}]})

Send = Callable[[Any], Awaitable[tuple[int, bytes]]]
"""Send the round's request on one connection; the answer's status and body."""


@dataclass
class LoadRound:
    requests: int
    seconds: float
    latencies_ns: list[int]
    errors: int
    server_cpu: float
    client_cpu: float
    response_bytes: int

    @property
    def rate(self) -> float:
        return self.requests / self.seconds

    def p(self, q: float) -> float:
        return percentile(self.latencies_ns, q) / 1e6


async def _connect(
    endpoint: Endpoint, port: int, concurrency: int, client: str
) -> tuple[Send, list[Any], Callable[[], Awaitable[None]]]:
    """The ``send`` function, one worker argument per connection, and how to close them."""
    if client == "httpx":
        limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
        http = httpx.AsyncClient(base_url=f"http://{HOST}:{port}", limits=limits, timeout=30)
        headers = endpoint.headers()

        async def send_httpx(_: Any) -> tuple[int, bytes]:
            reply = await http.request(endpoint.method, endpoint.path, content=endpoint.body, headers=headers)
            return reply.status_code, reply.content

        return send_httpx, [None] * concurrency, http.aclose
    raw = endpoint.raw(port)
    workers = [await RawHttp.open(port) for _ in range(concurrency)]

    async def send(connection: Any) -> tuple[int, bytes]:
        return await connection.request(raw)

    async def close() -> None:
        for connection in workers:
            connection.close()

    return send, workers, close


async def _drive(send: Send, workers: list[Any], count: int) -> tuple[list[int], int, int]:
    """Send ``count`` requests over the workers; latencies (ns), errors, last response size."""
    left = [count]
    latencies: list[int] = []
    errors = [0]
    size = [0]

    async def worker(connection: Any) -> None:
        while left[0] > 0:
            left[0] -= 1
            started = time.perf_counter_ns()
            status, body = await send(connection)
            latencies.append(time.perf_counter_ns() - started)
            size[0] = len(body)
            if status >= 300:
                errors[0] += 1

    await asyncio.gather(*(worker(c) for c in workers))
    return latencies, errors[0], size[0]


async def http_round(
    server: ServerProcess, endpoint: Endpoint, requests: int, concurrency: int, warmup: int, client: str
) -> LoadRound:
    """``requests`` requests of ``endpoint`` over ``concurrency`` connections, after a warm-up."""
    send, workers, close = await _connect(endpoint, server.http_port, concurrency, client)
    try:
        await _drive(send, workers, warmup)
        with quiet_gc():
            cpu_server, cpu_client = server.cpu_seconds(), time.process_time()
            started = time.perf_counter()
            latencies, errors, size = await _drive(send, workers, requests)
            seconds = time.perf_counter() - started
            cpu_server = server.cpu_seconds() - cpu_server
            cpu_client = time.process_time() - cpu_client
    finally:
        await close()
    return LoadRound(requests, seconds, latencies, errors, cpu_server, cpu_client, size)


async def first_transaction(server: ServerProcess) -> str:
    connection = await RawHttp.open(server.http_port)
    try:
        post = Endpoint("", "POST", "/transactions", WAIT_BODY, auth=True)
        status, body = await connection.request(post.raw(server.http_port))
        if status != 201:
            raise RuntimeError(f"POST /transactions answered {status}: {body[:300]!r}")
        return json.loads(body)["id"]
    finally:
        connection.close()


def _pairs(tx_id: str) -> list[tuple[str, Endpoint, Endpoint]]:
    """(kind, txrobot endpoint, bare endpoint) for the read and the write."""
    return [
        (
            "read",
            Endpoint("GET /transactions/{id}", "GET", f"/transactions/{tx_id}"),
            Endpoint("GET /item/{id}", "GET", "/item/tx-1"),
        ),
        (
            "write",
            Endpoint("POST /transactions (Wait 0 s)", "POST", "/transactions", WAIT_BODY, auth=True),
            Endpoint("POST /echo (same body)", "POST", "/echo", WAIT_BODY),
        ),
    ]


async def _rounds(
    args: argparse.Namespace,
    tx: ServerProcess,
    bare: ServerProcess,
    tx_endpoint: Endpoint,
    bare_endpoint: Endpoint,
) -> tuple[list[LoadRound], list[LoadRound]]:
    """``--rounds`` rounds of each server, alternating; (txrobot rounds, bare rounds)."""
    results: dict[str, list[LoadRound]] = {"txrobot": [], "bare": []}
    for _ in range(args.rounds):
        for name, server, endpoint in (("txrobot", tx, tx_endpoint), ("bare", bare, bare_endpoint)):
            results[name].append(
                await http_round(server, endpoint, args.requests, args.concurrency, args.warmup, args.client)
            )
    return results["txrobot"], results["bare"]


def _rows(
    kind: str, endpoints: tuple[Endpoint, Endpoint], tx_rounds: list[LoadRound], bare_rounds: list[LoadRound]
) -> list[list[Cell]]:
    """The REST table's txrobot and bare rows of one kind (read or write)."""
    pairs = list(zip(tx_rounds, bare_rounds, strict=True))
    ratio_rate = nanmedian([t.rate / b.rate for t, b in pairs])
    ratio_p50 = nanmedian([t.p(50) / b.p(50) for t, b in pairs])
    ratio_p99 = nanmedian([t.p(99) / b.p(99) for t, b in pairs])
    rows: list[list[Cell]] = []
    for name, endpoint, rounds, ratios in (
        ("txrobot", endpoints[0], tx_rounds, (ratio_rate, ratio_p50, ratio_p99)),
        ("bare", endpoints[1], bare_rounds, (1.0, 1.0, 1.0)),
    ):
        rows.append(
            [
                kind,
                name,
                endpoint.label,
                nanmedian([r.rate for r in rounds]),
                nanmedian([r.p(50) for r in rounds]),
                nanmedian([r.p(99) for r in rounds]),
                nanmedian([100 * r.server_cpu / r.seconds for r in rounds]),
                nanmedian([1e6 * r.server_cpu / r.requests for r in rounds]),
                nanmedian([100 * r.client_cpu / r.seconds for r in rounds]),
                rounds[-1].response_bytes,
                sum(r.errors for r in rounds),
                *ratios,
            ]
        )
    return rows


def _print_rest(args: argparse.Namespace, rows: list[list[Cell]]) -> None:
    print_table(
        [
            "kind",
            "server",
            "endpoint",
            "req/s",
            "p50 ms",
            "p99 ms",
            "srv CPU %",
            "srv µs/req",
            "cli CPU %",
            "resp B",
            "errors",
            f"req/s vs bare {TIMES}",
            f"p50 vs bare {TIMES}",
            f"p99 vs bare {TIMES}",
        ],
        rows,
        title=f"REST: {args.requests:,} requests/round over {args.concurrency} keep-alive connections "
        f"({args.client} client), {args.rounds} rounds, medians; ratios = txrobot/bare, "
        "median of per-round ratios",
        formats=[
            None,
            None,
            None,
            ",.0f",
            ".2f",
            ".2f",
            ".0f",
            ".0f",
            ".0f",
            None,
            None,
            ".2f",
            ".2f",
            ".2f",
        ],
    )


def _print_post_rounds(args: argparse.Namespace, post_rounds: list[LoadRound]) -> int:
    """The POST rounds in order with the history size; returns the transactions posted so far."""
    posted = 1  # the transaction the GET reads
    by_round: list[list[Cell]] = []
    for number, r in enumerate(post_rounds, 1):
        posted += args.warmup
        by_round.append([number, min(posted, HISTORY), r.rate, r.p(50), 1e6 * r.server_cpu / r.requests])
        posted += r.requests
    print_table(
        ["round", "transactions kept before", "req/s", "p50 ms", "srv µs/req"],
        by_round,
        title="txrobot POST /transactions by round: every tick walks every kept transaction "
        f"(history capped at {HISTORY:,})",
        formats=[None, ",", ",.0f", ".2f", ".0f"],
    )
    return posted


async def _profile_round(
    args: argparse.Namespace, tx: ServerProcess, endpoint: Endpoint, posted: int
) -> None:
    tx.profile(True)
    await http_round(tx, endpoint, args.requests, args.concurrency, 0, args.client)
    print_hot_spots(
        tx.profile(False),
        f"Hot spots: txrobot server during one more round of {endpoint.label} "
        f"({args.requests:,} requests, {min(posted, HISTORY):,} transactions kept)",
    )


async def _client_check(args: argparse.Namespace, bare: ServerProcess, endpoint: Endpoint) -> None:
    """The raw client against httpx on the bare server's GET."""
    check_rows: list[list[Cell]] = []
    for client in ("raw", "httpx"):
        rounds = [
            await http_round(bare, endpoint, args.requests, args.concurrency, args.warmup, client)
            for _ in range(max(2, args.rounds // 2))
        ]
        check_rows.append(
            [
                client,
                nanmedian([r.rate for r in rounds]),
                nanmedian([r.p(50) for r in rounds]),
                nanmedian([100 * r.server_cpu / r.seconds for r in rounds]),
                nanmedian([100 * r.client_cpu / r.seconds for r in rounds]),
                nanmedian([1e6 * r.client_cpu / r.requests for r in rounds]),
            ]
        )
    print_table(
        ["client", "req/s", "p50 ms", "srv CPU %", "cli CPU %", "cli µs/req"],
        check_rows,
        title=f"Client check: bare {endpoint.label}, raw asyncio-streams client vs httpx.AsyncClient "
        f"({max(2, args.rounds // 2)} rounds each)",
        formats=[None, ",.0f", ".2f", ".0f", ".0f", ".0f"],
    )


async def bench_rest(args: argparse.Namespace, tx: ServerProcess, bare: ServerProcess) -> None:
    pairs = _pairs(await first_transaction(tx))
    rows: list[list[Cell]] = []
    post_rounds: list[LoadRound] = []
    for kind, tx_endpoint, bare_endpoint in pairs:
        tx_rounds, bare_rounds = await _rounds(args, tx, bare, tx_endpoint, bare_endpoint)
        if kind == "write":
            post_rounds = tx_rounds
        rows += _rows(kind, (tx_endpoint, bare_endpoint), tx_rounds, bare_rounds)
    _print_rest(args, rows)
    posted = _print_post_rounds(args, post_rounds)
    if args.profile:
        await _profile_round(args, tx, pairs[1][1], posted)
    if args.client_check and args.client == "raw":
        await _client_check(args, bare, pairs[0][2])


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = _gateway.make_parser(__doc__, "smoke run: few requests, 2 rounds")
    _gateway.add_rounds(parser, "REST")
    parser.add_argument("--requests", type=int, default=2_000, help="measured requests per REST round")
    parser.add_argument("--warmup", type=int, default=200, help="unmeasured requests before each REST round")
    parser.add_argument(
        "--concurrency", type=int, default=16, help="keep-alive connections of the REST client"
    )
    parser.add_argument("--client", choices=("raw", "httpx"), default="raw", help="REST client")
    parser.add_argument(
        "--no-client-check", dest="client_check", action="store_false", help="skip the raw-vs-httpx table"
    )
    _gateway.add_no_profile(parser)
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds = min(args.rounds, 2)
        args.requests = min(args.requests, 300)
        args.warmup = min(args.warmup, 50)
    return args


if __name__ == "__main__":
    arguments = parse_args()
    _gateway.run(
        "bench_gateway_rest: REST requests/s and latency of the gateway over loopback",
        f"rounds={arguments.rounds} requests={arguments.requests:,} concurrency={arguments.concurrency} "
        f"client={arguments.client}",
        "rest",
        bench_rest,
        arguments,
    )
