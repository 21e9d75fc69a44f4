"""REST throughput, websocket fan-out and robot-heartbeat capacity of the gateway, over loopback.

Run from the repository root::

    .venv/bin/python benchmarks/bench_gateway.py            # full run (about 3.5 minutes)
    .venv/bin/python benchmarks/bench_gateway.py --quick    # smoke run (about 20 s)

Each part (REST, websocket, heartbeats) starts two fresh server processes
with ``multiprocessing`` (spawn); this process is only the load generator, so
servers and client never share an event loop or the GIL:

* **txrobot**: ``ControlPlane()`` on its defaults and ``Gateway`` (uvicorn +
  the Thrift ``RobotBridge``) on free ports of 127.0.0.1. The only addition is
  a wrapper around ``plane.resources.heartbeat`` (an instance attribute; the
  project code is unchanged) that records ``time.time_ns()`` once the
  resource service has processed a beat.
* **bare**: a minimal FastAPI app served by uvicorn with the gateway's exact
  ``uvicorn.Config`` settings (asyncio loop, h11, ``lifespan="off"``, same
  websocket limits and ping interval), and a thriftpy2 ``RobotGateway``
  server (the project's ``ThriftServer`` helper) whose ``heartbeat`` only
  records the time. It is the baseline every table compares with, measured
  in the same run.

What is measured:

1. **REST**: ``--requests`` requests per round over ``--concurrency``
   keep-alive connections (each connection sends its next request when the
   previous answer is in), after ``--warmup`` unmeasured ones. Read:
   ``GET /transactions/{id}`` (a finished ``Wait`` transaction) against the
   bare ``GET /item/{id}``; write: ``POST /transactions`` of one task list
   with ``{"kind": "Wait", "parameters": {"seconds": 0}}`` and the bearer
   token against the bare ``POST /echo`` of the same body. The client is a
   minimal HTTP/1.1 client on asyncio streams (pre-built request bytes,
   ``Content-Length`` framing) that costs far less CPU than the servers;
   ``--client httpx`` uses ``httpx.AsyncClient`` instead, and the "client
   check" table compares both on the bare GET. Every POST round adds
   transactions to the service's history, so a table lists the POST rounds
   in order with the number of transactions kept.
2. **Websocket fan-out** to 1, 100 and 1000 subscribers: a light websocket
   client (an ``asyncio.Protocol`` per connection, no task per connection,
   no compression offered) connects to ``/ws?token=...&topics=Topic``;
   each message is ``POST /events`` of ``{"type": "Topic", "payload":
   {"t": time.time_ns(), "i": i}}``, and the next one is sent once every
   subscriber has it. Latency = receive ``time_ns`` - ``t`` (one clock on one
   machine); "all" is over every delivery, "last" is when the last
   subscriber had it (fan-out complete). The bare server fans out through
   one ``asyncio.Queue`` and one sender task per connection, like the gateway.
3. **Heartbeats**: R robots, each registered over Thrift with the five Loomo
   resources (``--register-concurrency`` calls at a time), beat at H Hz, each
   over its own TCP connection with at most one call in flight, like
   ``ThriftLink`` (pre-encoded ``heartbeat(robot)`` calls of the binary
   protocol, buffered transport). The offered load R*H rises step by step
   (``--beat-steps``, then ``--bisect`` bisection steps at the failing R)
   until a step fails. A step passes while the p99 lag stays within 10 % of
   the heartbeat timeout (3 s -> 300 ms), at least 99 % of the offered beats
   are processed and no call fails. Lag = (time the server processed the
   beat) - (time it was due on the robot's schedule) - (client stall: how
   late this process itself sent it, beyond waiting for the previous
   answer), so it covers the server and the robot's wait for a slow answer
   but not the load generator's own delays; "send→proc" is processed - sent.
   Each step is ``--beat-warmup`` s unmeasured then ``--beat-seconds`` s
   measured, cut into 1-s windows; lag percentiles are medians over windows.

Server CPU is the server process's ``time.process_time()`` (every thread; 100 %
= one core), asked over the pipe before and after each measurement. With
``--profile`` (the default) the txrobot server runs under cProfile (CPU-time
clock) for one more POST round and one more heartbeat step at the first
failing R x H, and the hot spots are printed. REST and websocket figures are
medians over ``--rounds`` rounds, txrobot and bare rounds alternating;
ratios are txrobot/bare, the median of the per-round ratios. The machine is
shared and noisy (the load average is printed): read ratios, not absolute
numbers. All traffic is on 127.0.0.1 with bounded counts and durations. This
script never asserts a timing.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import contextlib
import cProfile
import itertools
import json
import math
import multiprocessing
import os
import pstats
import random
import re
import socket
import struct
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import httpx
from _stats import TIMES, machine_line, median, percentile, print_table, quiet_gc
from fastapi import FastAPI, WebSocket, WebSocketDisconnect

from txrobot.idl import txrobot_thrift as _t
from txrobot.shared._thrift import ThriftClient
from txrobot.shared.models import model_to_thrift

TOKEN = "bench-gateway-token"
HISTORY = 10_000
"""Ended transactions the transaction service keeps (``TransactionConfig.history``)."""
HOST = "127.0.0.1"
WAIT_BODY = json.dumps({"task_lists": [{"tasks": [{"kind": "Wait", "parameters": {"seconds": 0}}]}]})
EVENT_TYPE = "Topic"
UVICORN_OPTIONS: dict[str, Any] = {
    "log_level": "warning",
    "lifespan": "off",
    "ws_max_size": 64 << 10,
    "ws_ping_interval": 20.0,
}
"""The gateway's own uvicorn settings (services/gateway/server.py), reused by the bare server."""


# --------------------------------------------------------------------------------------------------
# Server processes (run in a spawned child; nothing here runs in the load generator)
# --------------------------------------------------------------------------------------------------


def _server_process(kind: str, conn: Connection) -> None:
    asyncio.run(_serve_txrobot(conn) if kind == "txrobot" else _serve_bare(conn))


async def _serve_txrobot(conn: Connection) -> None:
    from txrobot.services.gateway.config import GatewayConfig
    from txrobot.services.gateway.server import Gateway
    from txrobot.system import ControlPlane

    beats: list[tuple[str, int]] = []
    async with ControlPlane() as plane:
        original = plane.resources.heartbeat
        record = beats.append
        now_ns = time.time_ns

        async def heartbeat(robot: str) -> None:
            await original(robot)
            record((robot, now_ns()))

        plane.resources.heartbeat = heartbeat  # type: ignore[method-assign]
        with tempfile.TemporaryDirectory() as state_dir:
            config = GatewayConfig(host=HOST, port=0, robot_port=0, token=TOKEN, state_dir=Path(state_dir))
            gateway = Gateway(plane, config)
            await gateway.start()
            try:
                info = {
                    "http_port": gateway.port,
                    "thrift_port": gateway.bridge.port,
                    "heartbeat_timeout": plane.resources.config.heartbeat_timeout,
                }
                await _control(conn, info, beats)
            finally:
                await gateway.stop()


class _BareRobotGateway:
    """RobotGateway handler that only records heartbeats."""

    def __init__(self, beats: list[tuple[str, int]]) -> None:
        self._record = beats.append

    async def registerRobot(self, robot: str, resources: list[Any], host: str, port: int) -> list[Any]:
        return resources

    async def heartbeat(self, robot: str) -> None:
        self._record((robot, time.time_ns()))

    async def unregisterRobot(self, robot: str) -> None:
        return None


def _bare_app() -> FastAPI:
    app = FastAPI(title="bare")
    queues: set[asyncio.Queue[dict[str, Any]]] = set()
    seq = itertools.count(1)

    @app.get("/item/{item_id}")
    async def get_item(item_id: str) -> dict[str, Any]:
        return {"id": item_id, "state": "finished", "priority": 0}

    @app.post("/echo", status_code=201)
    async def echo(body: dict[str, Any]) -> dict[str, Any]:
        return body

    @app.post("/events", status_code=202)
    async def publish(body: dict[str, Any]) -> dict[str, Any]:
        event = {
            "type": body.get("type"),
            "payload": body.get("payload", {}),
            "source": "api",
            "seq": next(seq),
            "timestamp": time.monotonic(),
        }
        for queue in list(queues):
            with contextlib.suppress(asyncio.QueueFull):
                queue.put_nowait(event)
        return event

    @app.websocket("/ws")
    async def events(websocket: WebSocket) -> None:
        await websocket.accept()
        queue: asyncio.Queue[dict[str, Any]] = asyncio.Queue(maxsize=1000)
        queues.add(queue)
        topics = [t for t in websocket.query_params.get("topics", "").split(",") if t]

        async def send() -> None:
            while True:
                event = await queue.get()
                await websocket.send_text(json.dumps({"op": "event", "event": event}))

        async def receive() -> None:
            while True:
                await websocket.receive_text()

        try:
            await websocket.send_json({"op": "subscribed", "topics": topics})
            tasks = {asyncio.create_task(send()), asyncio.create_task(receive())}
            _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in pending:
                task.cancel()
            for task in tasks:
                with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, Exception):
                    await task
        finally:
            queues.discard(queue)

    return app


async def _serve_bare(conn: Connection) -> None:
    import uvicorn

    from txrobot.shared._thrift import ThriftServer

    beats: list[tuple[str, int]] = []
    thrift = ThriftServer(_t.RobotGateway, _BareRobotGateway(beats), HOST, 0)
    thrift_port = await thrift.start()
    server = uvicorn.Server(uvicorn.Config(_bare_app(), host=HOST, port=0, **UVICORN_OPTIONS))
    server.install_signal_handlers = lambda: None  # type: ignore[method-assign]
    serving = asyncio.create_task(server.serve())
    while not server.started:
        if serving.done():
            serving.result()
            raise RuntimeError("bare server stopped before it started")
        await asyncio.sleep(0.01)
    try:
        info = {
            "http_port": server.servers[0].sockets[0].getsockname()[1],
            "thrift_port": thrift_port,
            "heartbeat_timeout": 3.0,
        }
        await _control(conn, info, beats)
    finally:
        server.should_exit = True
        with contextlib.suppress(Exception):
            await asyncio.wait_for(serving, 5)
        await thrift.stop()


async def _control(conn: Connection, info: dict[str, Any], beats: list[tuple[str, int]]) -> None:
    """Answer the load generator's commands over the pipe until told to stop."""
    loop = asyncio.get_running_loop()
    inbox: asyncio.Queue[Any] = asyncio.Queue()
    fd = conn.fileno()

    def readable() -> None:
        try:
            inbox.put_nowait(conn.recv())
        except (EOFError, OSError):
            loop.remove_reader(fd)
            inbox.put_nowait("stop")

    loop.add_reader(fd, readable)
    profiler: cProfile.Profile | None = None
    conn.send(("ready", info))
    try:
        while (command := await inbox.get()) != "stop":
            if command == "beats":
                taken = beats[:]
                beats.clear()
                conn.send(taken)
            elif command == "cpu":
                conn.send(time.process_time())
            elif command == "profile":
                profiler = cProfile.Profile(time.process_time)
                profiler.enable()
                conn.send("ok")
            elif command == "profile_stop" and profiler is not None:
                profiler.disable()
                conn.send(_hot_spots(profiler, 12))
                profiler = None
            else:
                conn.send(("error", f"unknown command {command!r}"))
    finally:
        loop.remove_reader(fd)


_PROJECT_DIRS = ("services/", "shared/", "txrobot/", "twin/")


def _hot_spots(profiler: cProfile.Profile, count: int) -> dict[str, list[list[Any]]]:
    """Rows [function, calls, own s, own %, cumulative s]: the ``count`` with the most own time
    ("own"), and the project's own functions with the most cumulative time ("project")."""
    stats = pstats.Stats(profiler)
    table = stats.stats  # type: ignore[attr-defined]
    total = sum(entry[2] for entry in table.values()) or 1.0
    rows, project = [], []
    for (path, line, name), (_, calls, own, cumulative, _) in table.items():
        short = _short(path)
        row = [f"{short}:{line} {name}" if line else f"~ {name}", calls, own, 100 * own / total, cumulative]
        rows.append(row)
        if short.startswith(_PROJECT_DIRS) and not name.startswith("<"):
            project.append(row)
    rows.sort(key=lambda row: row[2], reverse=True)
    project.sort(key=lambda row: row[4], reverse=True)
    return {"own": rows[:count], "project": project[: count // 2]}


def _short(path: str) -> str:
    path = re.sub(r"^.*/site-packages/", "", path)
    path = re.sub(r"^.*/lib/python3\.\d+/", "", path)
    with contextlib.suppress(ValueError):
        return str(Path(path).resolve().relative_to(Path.cwd()))
    return path


def print_hot_spots(spots: dict[str, list[list[Any]]], title: str) -> None:
    headers = ["function", "calls", "own CPU s", "own %", "cum CPU s"]
    formats = [None, ",", ".3f", ".1f", ".3f"]
    print_table(
        headers, spots["own"], title=f"{title}; cProfile, CPU-time clock, by own time", formats=formats
    )
    print_table(
        headers,
        spots["project"],
        title="  same profile: project functions by cumulative time (coroutines: summed over resumptions)",
        formats=formats,
    )


class ServerProcess:
    """A server in a spawned child process, driven over a pipe."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self.process = context.Process(
            target=_server_process, args=(kind, child), name=f"bench-{kind}", daemon=True
        )
        self.process.start()
        child.close()
        if not self._conn.poll(60):
            self.stop()
            raise RuntimeError(f"the {kind} server did not start within 60 s")
        tag, info = self._conn.recv()
        assert tag == "ready", (tag, info)
        self.http_port: int = info["http_port"]
        self.thrift_port: int = info["thrift_port"]
        self.heartbeat_timeout: float = info["heartbeat_timeout"]

    def take_beats(self) -> list[tuple[str, int]]:
        """Every beat recorded since the last call: (robot, processed time_ns)."""
        self._conn.send("beats")
        return self._conn.recv()

    def profile(self, on: bool) -> Any:
        """Start cProfile in the server, or stop it and return its hot spots."""
        self._conn.send("profile" if on else "profile_stop")
        return self._conn.recv()

    def cpu_seconds(self) -> float:
        """CPU time (user + system, every thread) of the server process so far."""
        self._conn.send("cpu")
        return self._conn.recv()

    def stop(self) -> None:
        with contextlib.suppress(OSError, BrokenPipeError):
            self._conn.send("stop")
        self.process.join(10)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5)
        self._conn.close()


# --------------------------------------------------------------------------------------------------
# Load generator: HTTP
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Endpoint:
    """One request, sent again and again."""

    label: str
    method: str
    path: str
    body: str | None = None
    auth: bool = False

    def headers(self) -> dict[str, str]:
        headers = {"accept": "application/json"}
        if self.body is not None:
            headers["content-type"] = "application/json"
        if self.auth:
            headers["authorization"] = f"Bearer {TOKEN}"
        return headers

    def raw(self, port: int) -> bytes:
        body = (self.body or "").encode()
        lines = [f"{self.method} {self.path} HTTP/1.1", f"host: {HOST}:{port}"]
        lines += [f"{name}: {value}" for name, value in self.headers().items()]
        if self.body is not None:
            lines.append(f"content-length: {len(body)}")
        return ("\r\n".join(lines) + "\r\n\r\n").encode() + body


class RawHttp:
    """One keep-alive HTTP/1.1 connection; responses framed by Content-Length."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    @classmethod
    async def open(cls, port: int) -> RawHttp:
        reader, writer = await asyncio.open_connection(HOST, port)
        return cls(reader, writer)

    async def request(self, raw: bytes) -> tuple[int, bytes]:
        self.writer.write(raw)
        head = await self.reader.readuntil(b"\r\n\r\n")
        status = int(head[9:12])
        lower = head.lower()
        at = lower.find(b"\r\ncontent-length:")
        if at < 0:
            raise RuntimeError(f"response without content-length: {head[:200]!r}")
        end = lower.index(b"\r\n", at + 2)
        length = int(lower[at + 17 : end])
        return status, await self.reader.readexactly(length)

    def close(self) -> None:
        self.writer.close()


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


async def http_round(
    server: ServerProcess, endpoint: Endpoint, requests: int, concurrency: int, warmup: int, client: str
) -> LoadRound:
    """``requests`` requests of ``endpoint`` over ``concurrency`` connections, after a warm-up."""
    port = server.http_port
    if client == "httpx":
        limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
        http = httpx.AsyncClient(base_url=f"http://{HOST}:{port}", limits=limits, timeout=30)
        headers = endpoint.headers()

        async def send(_: Any) -> tuple[int, bytes]:
            reply = await http.request(endpoint.method, endpoint.path, content=endpoint.body, headers=headers)
            return reply.status_code, reply.content

        workers: list[Any] = [None] * concurrency
        close = http.aclose
    else:
        raw = endpoint.raw(port)
        workers = [await RawHttp.open(port) for _ in range(concurrency)]

        async def send(connection: Any) -> tuple[int, bytes]:
            return await connection.request(raw)

        async def close() -> None:
            for connection in workers:
                connection.close()

    async def drive(count: int) -> tuple[list[int], int, int]:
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

    try:
        await drive(warmup)
        with quiet_gc():
            cpu_server, cpu_client = server.cpu_seconds(), time.process_time()
            started = time.perf_counter()
            latencies, errors, size = await drive(requests)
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


def _med(values: Sequence[float]) -> float:
    return median(v for v in values if not math.isnan(v))


async def bench_rest(args: argparse.Namespace, tx: ServerProcess, bare: ServerProcess) -> None:
    tx_id = await first_transaction(tx)
    pairs = [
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
    rows = []
    post_rounds: list[LoadRound] = []
    for kind, tx_endpoint, bare_endpoint in pairs:
        results: dict[str, list[LoadRound]] = {"txrobot": [], "bare": []}
        for _ in range(args.rounds):
            for name, server, endpoint in (("txrobot", tx, tx_endpoint), ("bare", bare, bare_endpoint)):
                results[name].append(
                    await http_round(
                        server, endpoint, args.requests, args.concurrency, args.warmup, args.client
                    )
                )
        tx_rounds, bare_rounds = results["txrobot"], results["bare"]
        if kind == "write":
            post_rounds = tx_rounds
        ratio_rate = _med([t.rate / b.rate for t, b in zip(tx_rounds, bare_rounds, strict=True)])
        ratio_p50 = _med([t.p(50) / b.p(50) for t, b in zip(tx_rounds, bare_rounds, strict=True)])
        ratio_p99 = _med([t.p(99) / b.p(99) for t, b in zip(tx_rounds, bare_rounds, strict=True)])
        for name, endpoint, rounds, ratios in (
            ("txrobot", tx_endpoint, tx_rounds, (ratio_rate, ratio_p50, ratio_p99)),
            ("bare", bare_endpoint, bare_rounds, (1.0, 1.0, 1.0)),
        ):
            rows.append(
                [
                    kind,
                    name,
                    endpoint.label,
                    _med([r.rate for r in rounds]),
                    _med([r.p(50) for r in rounds]),
                    _med([r.p(99) for r in rounds]),
                    _med([100 * r.server_cpu / r.seconds for r in rounds]),
                    _med([1e6 * r.server_cpu / r.requests for r in rounds]),
                    _med([100 * r.client_cpu / r.seconds for r in rounds]),
                    rounds[-1].response_bytes,
                    sum(r.errors for r in rounds),
                    *ratios,
                ]
            )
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
    posted = 1  # the transaction the GET reads
    by_round = []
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
    if args.profile:
        endpoint = pairs[1][1]
        tx.profile(True)
        await http_round(tx, endpoint, args.requests, args.concurrency, 0, args.client)
        print_hot_spots(
            tx.profile(False),
            f"Hot spots: txrobot server during one more round of {endpoint.label} "
            f"({args.requests:,} requests, {min(posted, HISTORY):,} transactions kept)",
        )
    if args.client_check and args.client == "raw":
        endpoint = pairs[0][2]
        check_rows = []
        for client in ("raw", "httpx"):
            rounds = [
                await http_round(bare, endpoint, args.requests, args.concurrency, args.warmup, client)
                for _ in range(max(2, args.rounds // 2))
            ]
            check_rows.append(
                [
                    client,
                    _med([r.rate for r in rounds]),
                    _med([r.p(50) for r in rounds]),
                    _med([100 * r.server_cpu / r.seconds for r in rounds]),
                    _med([100 * r.client_cpu / r.seconds for r in rounds]),
                    _med([1e6 * r.client_cpu / r.requests for r in rounds]),
                ]
            )
        print_table(
            ["client", "req/s", "p50 ms", "srv CPU %", "cli CPU %", "cli µs/req"],
            check_rows,
            title=f"Client check: bare {endpoint.label}, raw asyncio-streams client vs httpx.AsyncClient "
            f"({max(2, args.rounds // 2)} rounds each)",
            formats=[None, ",.0f", ".2f", ".0f", ".0f", ".0f"],
        )


# --------------------------------------------------------------------------------------------------
# Load generator: websocket fan-out
# --------------------------------------------------------------------------------------------------


class Collector:
    """Receive times of the message in flight, over every subscriber."""

    def __init__(self) -> None:
        self.current = -1
        self.expected = 0
        self.latencies: list[int] = []
        self.done: asyncio.Future[None] | None = None
        self.stray = 0

    def expect(self, index: int, subscribers: int) -> asyncio.Future[None]:
        self.current, self.expected, self.latencies = index, subscribers, []
        self.done = asyncio.get_running_loop().create_future()
        return self.done

    def received(self, index: int, latency_ns: int) -> None:
        if index != self.current:
            self.stray += 1
            return
        self.latencies.append(latency_ns)
        if len(self.latencies) == self.expected and self.done is not None and not self.done.done():
            self.done.set_result(None)


class WsClient(asyncio.Protocol):
    """A minimal websocket client: handshake, unmasked server frames, pong, close."""

    def __init__(self, request: bytes, collector: Collector) -> None:
        self.request = request
        self.collector = collector
        self.buffer = bytearray()
        self.upgraded = False
        self.subscribed: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self.transport: asyncio.Transport | None = None
        self.closed_by_server = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        transport.write(self.request)

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.subscribed.done():
            self.subscribed.set_exception(ConnectionError(f"connection lost before subscribing: {exc!r}"))

    def data_received(self, data: bytes) -> None:
        now = time.time_ns()
        buffer = self.buffer
        buffer += data
        if not self.upgraded:
            end = buffer.find(b"\r\n\r\n")
            if end < 0:
                return
            head = bytes(buffer[:end])
            del buffer[: end + 4]
            if not head.startswith(b"HTTP/1.1 101"):
                self.subscribed.set_exception(ConnectionError(f"handshake refused: {head[:200]!r}"))
                return
            self.upgraded = True
        while len(buffer) >= 2:
            opcode, length, start = buffer[0] & 0x0F, buffer[1] & 0x7F, 2
            if length == 126:
                if len(buffer) < 4:
                    return
                length, start = int.from_bytes(buffer[2:4], "big"), 4
            elif length == 127:
                if len(buffer) < 10:
                    return
                length, start = int.from_bytes(buffer[2:10], "big"), 10
            if len(buffer) < start + length:
                return
            payload = bytes(buffer[start : start + length])
            del buffer[: start + length]
            if opcode == 0x1:
                self._text(payload, now)
            elif opcode == 0x9:
                self._send(0xA, payload)
            elif opcode == 0x8:
                self.closed_by_server = True
                if self.transport is not None:
                    self.transport.close()

    def _text(self, payload: bytes, now: int) -> None:
        message = json.loads(payload)
        if message.get("op") == "event":
            body = message["event"]["payload"]
            self.collector.received(body["i"], now - body["t"])
        elif message.get("op") == "subscribed" and not self.subscribed.done():
            self.subscribed.set_result(None)

    def _send(self, opcode: int, payload: bytes) -> None:
        if self.transport is None or self.transport.is_closing():
            return
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.transport.write(bytes([0x80 | opcode, 0x80 | len(payload)]) + mask + masked)

    def close(self) -> None:
        self._send(0x8, struct.pack("!H", 1000))
        if self.transport is not None:
            self.transport.close()


async def connect_subscribers(port: int, count: int, collector: Collector) -> list[WsClient]:
    loop = asyncio.get_running_loop()
    gate = asyncio.Semaphore(50)

    async def one() -> WsClient:
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET /ws?token={TOKEN}&topics={EVENT_TYPE} HTTP/1.1\r\nhost: {HOST}:{port}\r\n"
            f"upgrade: websocket\r\nconnection: Upgrade\r\nsec-websocket-key: {key}\r\n"
            "sec-websocket-version: 13\r\n\r\n"
        ).encode()
        async with gate:
            _, client = await loop.create_connection(lambda: WsClient(request, collector), HOST, port)
            await asyncio.wait_for(client.subscribed, 30)
        return client

    return list(await asyncio.gather(*(one() for _ in range(count))))


@dataclass
class FanoutRound:
    all_ns: list[int] = field(default_factory=list)
    last_ns: list[int] = field(default_factory=list)
    missing: int = 0
    messages: int = 0
    server_cpu: float = 0.0
    client_cpu: float = 0.0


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


async def bench_ws(args: argparse.Namespace, tx: ServerProcess, bare: ServerProcess) -> None:
    rows = []
    for subscribers in args.subscribers:
        messages = max(args.ws_min_messages, min(args.ws_messages, args.ws_deliveries // subscribers))
        results: dict[str, list[FanoutRound]] = {"txrobot": [], "bare": []}
        collectors = {"txrobot": Collector(), "bare": Collector()}
        clients: dict[str, list[WsClient]] = {}
        connect_s: dict[str, float] = {}
        try:
            for name, server in (("txrobot", tx), ("bare", bare)):
                started = time.perf_counter()
                clients[name] = await connect_subscribers(server.http_port, subscribers, collectors[name])
                connect_s[name] = time.perf_counter() - started
            for _ in range(args.rounds):
                for name, server in (("txrobot", tx), ("bare", bare)):
                    results[name].append(
                        await fanout_round(server, clients[name], collectors[name], messages, args.ws_warmup)
                    )
        finally:
            for group in clients.values():
                for client in group:
                    client.close()
            await asyncio.sleep(0.5)
        dropped = {name: sum(c.closed_by_server for c in group) for name, group in clients.items()}

        def p_all(r: FanoutRound, q: float) -> float:
            return percentile(r.all_ns, q) / 1e6

        def p_last(r: FanoutRound, q: float) -> float:
            return percentile(r.last_ns, q) / 1e6

        tx_rounds, bare_rounds = results["txrobot"], results["bare"]
        pairs = list(zip(tx_rounds, bare_rounds, strict=True))
        ratio_p50 = _med([p_all(t, 50) / p_all(b, 50) for t, b in pairs])
        ratio_last = _med([p_last(t, 50) / p_last(b, 50) for t, b in pairs])
        for name, rounds, ratios in (
            ("txrobot", tx_rounds, (ratio_p50, ratio_last)),
            ("bare", bare_rounds, (1.0, 1.0)),
        ):
            deliveries = messages * subscribers
            rows.append(
                [
                    subscribers,
                    name,
                    messages,
                    connect_s[name],
                    _med([p_all(r, 50) for r in rounds]),
                    _med([p_all(r, 99) for r in rounds]),
                    _med([p_last(r, 50) for r in rounds]),
                    _med([p_last(r, 99) for r in rounds]),
                    _med([1e6 * r.server_cpu / deliveries for r in rounds]),
                    _med([1e6 * r.client_cpu / deliveries for r in rounds]),
                    sum(r.missing for r in rounds) + dropped[name],
                    *ratios,
                ]
            )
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


# --------------------------------------------------------------------------------------------------
# Load generator: heartbeats
# --------------------------------------------------------------------------------------------------

_HEARTBEAT = b"heartbeat"
_REPLY = struct.pack("!II", 0x80010002, len(_HEARTBEAT)) + _HEARTBEAT + struct.pack("!i", 0) + b"\x00"
"""The binary-protocol reply of a successful void ``heartbeat`` call with seqid 0 (22 bytes)."""


def heartbeat_call(robot: str) -> bytes:
    """``RobotGateway.heartbeat(robot)`` as a strict binary-protocol CALL with seqid 0."""
    name = robot.encode()
    header = struct.pack("!II", 0x80010001, len(_HEARTBEAT)) + _HEARTBEAT + struct.pack("!i", 0)
    return header + struct.pack("!bhI", 11, 1, len(name)) + name + b"\x00"


@dataclass
class Robot:
    name: str
    reader: asyncio.StreamReader
    writer: asyncio.StreamWriter
    call: bytes
    due: list[float] = field(default_factory=list)
    """When each beat was due (``loop.time()``)."""
    stall: list[float] = field(default_factory=list)
    """How late the client itself sent it: send time - max(due, previous answer)."""
    sent: list[int] = field(default_factory=list)
    """When it was written (``time.time_ns()``)."""


@dataclass
class StepResult:
    server: str
    robots: int
    hz: float
    seconds: float
    processed: int
    lag: list[list[float]]
    send_lag: list[list[float]]
    stall: list[float]
    failed: int
    server_cpu: float
    client_cpu: float
    limit_ms: float

    @property
    def offered(self) -> float:
        return self.robots * self.hz

    @property
    def achieved(self) -> float:
        return self.processed / self.seconds

    def window_median(self, groups: list[list[float]], q: float) -> float:
        return _med([percentile(g, q) for g in groups if g])

    @property
    def lag_p99(self) -> float:
        return self.window_median(self.lag, 99)

    @property
    def worst_p99(self) -> float:
        return max((percentile(g, 99) for g in self.lag if g), default=math.nan)

    @property
    def passed(self) -> bool:
        return (
            self.failed == 0
            and self.achieved >= 0.99 * self.offered
            and not math.isnan(self.lag_p99)
            and self.lag_p99 <= self.limit_ms
        )


class Fleet:
    """Simulated robots of one server: registered over Thrift, one raw connection each."""

    def __init__(self, server: ServerProcess, register_concurrency: int = 32) -> None:
        self.server = server
        self.register_concurrency = register_concurrency
        self.robots: list[Robot] = []
        # Registration needs a callback address; nothing calls it (no transaction runs on these robots).
        self._callback = socket.socket()
        self._callback.bind((HOST, 0))
        self._callback.listen()

    async def grow(self, count: int) -> float:
        """Register and connect robots up to ``count``; returns the seconds the registration took."""
        from txrobot.twin.fake_loomo import FakeLoomo

        if count <= len(self.robots):
            return 0.0
        started = time.perf_counter()
        names = [f"bench-{i}" for i in range(len(self.robots), count)]
        callback_port = self._callback.getsockname()[1]
        queue = list(reversed(names))

        async def register() -> None:
            client = ThriftClient(_t.RobotGateway, HOST, self.server.thrift_port, timeout=60)
            try:
                while queue:
                    name = queue.pop()
                    resources = [model_to_thrift(r) for r in FakeLoomo(name).resources()]
                    await client.call("registerRobot", name, resources, HOST, callback_port)
            finally:
                client.close()

        await asyncio.gather(*(register() for _ in range(self.register_concurrency)))
        registered = time.perf_counter() - started
        gate = asyncio.Semaphore(16)

        async def open_one(name: str) -> Robot:
            async with gate:
                reader, writer = await asyncio.open_connection(HOST, self.server.thrift_port)
            return Robot(name, reader, writer, heartbeat_call(name))

        self.robots += await asyncio.gather(*(open_one(n) for n in names))
        return registered

    async def close(self) -> None:
        for robot in self.robots:
            robot.writer.close()
        for robot in self.robots:
            with contextlib.suppress(OSError):
                await robot.writer.wait_closed()
        self._callback.close()
        await asyncio.sleep(0.2)  # let the server see every EOF before anything else runs


async def beat_step(
    fleet: Fleet, robots: int, hz: float, warmup: float, seconds: float, rng: random.Random
) -> StepResult:
    """Beat ``robots`` robots at ``hz`` for ``warmup + seconds`` and match the server's records."""
    active = fleet.robots[:robots]
    fleet.server.take_beats()
    loop = asyncio.get_running_loop()
    period = 1 / hz
    begin = loop.time() + 0.2
    measure_from, end = begin + warmup, begin + warmup + seconds
    give_up = end + 2.0
    failed = [0]

    async def beat(robot: Robot) -> None:
        robot.due, robot.stall, robot.sent = [], [], []
        due = begin + rng.random() * period
        answered = 0.0
        call, write, read = robot.call, robot.writer.write, robot.reader.readexactly
        try:
            while due < end:
                now = loop.time()
                if now > give_up:
                    break
                if due > now:
                    await asyncio.sleep(due - now)
                    now = loop.time()
                robot.due.append(due)
                robot.stall.append(now - max(due, answered))
                robot.sent.append(time.time_ns())
                write(call)
                if await read(len(_REPLY)) != _REPLY:
                    failed[0] += 1
                    return
                answered = loop.time()
                due += period
        except (OSError, asyncio.IncompleteReadError):
            failed[0] += 1
            return
        while due < end:  # abandoned at give_up: the rest of the offer was never sent
            failed[0] += due >= measure_from
            due += period

    with quiet_gc():
        cpu_server, cpu_client = fleet.server.cpu_seconds(), time.process_time()
        # loop.time() and time.time_ns() differ by a constant: due times are converted with it.
        offset_ns = time.time_ns() - int(loop.time() * 1e9)
        await asyncio.gather(*(beat(r) for r in active))
        elapsed = max(loop.time(), end) - begin
        cpu_server = fleet.server.cpu_seconds() - cpu_server
        cpu_client = time.process_time() - cpu_client
    processed: dict[str, list[int]] = defaultdict(list)
    for robot_name, ns in fleet.server.take_beats():
        processed[robot_name].append(ns)

    windows = max(1, round(seconds))
    width = seconds / windows
    lag: list[list[float]] = [[] for _ in range(windows)]
    send_lag: list[list[float]] = [[] for _ in range(windows)]
    stall: list[float] = []
    matched = 0
    for robot in active:
        done = processed.get(robot.name, [])
        failed[0] += max(0, len(robot.sent) - len(done))  # sent, never processed
        for due, late, sent, ns in zip(robot.due, robot.stall, robot.sent, done, strict=False):
            if due < measure_from:
                continue
            slot = min(windows - 1, int((due - measure_from) / width))
            due_ns = int(due * 1e9) + offset_ns
            lag[slot].append((ns - due_ns) / 1e6 - late * 1e3)
            send_lag[slot].append((ns - sent) / 1e6)
            stall.append(late * 1e3)
            matched += 1
    return StepResult(
        server=fleet.server.kind,
        robots=robots,
        hz=hz,
        seconds=seconds,
        processed=matched,
        lag=lag,
        send_lag=send_lag,
        stall=stall,
        failed=failed[0],
        server_cpu=100 * cpu_server / elapsed,
        client_cpu=100 * cpu_client / elapsed,
        limit_ms=100 * fleet.server.heartbeat_timeout,
    )


def parse_steps(text: str) -> list[tuple[int, float]]:
    steps = []
    for item in text.split(","):
        robots, _, hz = item.strip().partition("x")
        steps.append((int(robots), float(hz)))
    return steps


async def beat_ramp(
    args: argparse.Namespace,
    server: ServerProcess,
    registrations: list[tuple[str, int, int, float]],
    hot_spots: list[tuple[str, dict[str, list[list[Any]]]]],
) -> list[StepResult]:
    """Raise R x H until a step fails, then bisect the offered rate at the failing robot count.

    With ``--profile``, the txrobot server is profiled during one more step at the first failing
    (or else the last) R x H.
    """
    rng = random.Random(args.seed)
    fleet = Fleet(server, args.register_concurrency)
    results: list[StepResult] = []
    spent = 0.0
    step_s = args.beat_warmup + args.beat_seconds

    async def run(robots: int, hz: float, label: str) -> StepResult:
        nonlocal spent
        before = len(fleet.robots)
        grown = await fleet.grow(robots)
        if robots > before:
            registrations.append((server.kind, before, robots, grown))
        result = await beat_step(fleet, robots, hz, args.beat_warmup, args.beat_seconds, rng)
        spent += step_s
        results.append(result)
        print(
            f"  {server.kind}: {label}{robots} robots x {hz:.3g} Hz "
            f"(registered new ones in {grown:.1f} s) -> "
            f"{result.achieved:,.0f}/s, lag p99 {result.lag_p99:.1f} ms, "
            f"{'pass' if result.passed else 'FAIL'}",
            flush=True,
        )
        return result

    try:
        passed: StepResult | None = None
        failed: StepResult | None = None
        for robots, hz in args.beat_steps:
            if spent + step_s > args.beat_budget or robots > args.max_robots:
                break
            result = await run(robots, hz, "")
            if not result.passed:
                failed = result
                break
            passed = result
        for _ in range(args.bisect):
            if failed is None or passed is None or spent + step_s > args.beat_budget:
                break
            rate = (passed.offered + failed.offered) / 2
            result = await run(failed.robots, rate / failed.robots, "bisect: ")
            if result.passed:
                passed = result
            else:
                failed = result
        target = failed or passed
        if args.profile and server.kind == "txrobot" and target is not None:
            server.profile(True)
            await beat_step(fleet, target.robots, target.hz, args.beat_warmup, args.beat_seconds, rng)
            hot_spots.append(
                (
                    f"Hot spots: txrobot server during one more heartbeat step at {target.robots} robots x "
                    f"{target.hz:.3g} Hz ({args.beat_warmup + args.beat_seconds:g} s)",
                    server.profile(False),
                )
            )
    finally:
        await fleet.close()
    return results


async def bench_beats(args: argparse.Namespace, tx: ServerProcess, bare: ServerProcess) -> None:
    # The bare server goes first: once its ramp ends, the gateway would take the idle robots offline
    # after the timeout (a burst of events) while the other server is being measured.
    registrations: list[tuple[str, int, int, float]] = []
    hot_spots: list[tuple[str, dict[str, list[list[Any]]]]] = []
    ramps = {"bare": await beat_ramp(args, bare, registrations, hot_spots)}
    ramps["txrobot"] = await beat_ramp(args, tx, registrations, hot_spots)
    rows = []
    for name in ("txrobot", "bare"):
        for r in sorted(ramps[name], key=lambda r: r.offered):
            rows.append(
                [
                    name,
                    r.robots,
                    r.hz,
                    r.offered,
                    r.achieved,
                    100 * r.achieved / r.offered,
                    r.window_median(r.lag, 50),
                    r.lag_p99,
                    r.worst_p99,
                    r.window_median(r.send_lag, 99),
                    percentile(r.stall, 99),
                    r.server_cpu,
                    r.client_cpu,
                    r.failed,
                    "pass" if r.passed else "FAIL",
                ]
            )
    limit = 100 * tx.heartbeat_timeout
    print_table(
        [
            "server",
            "robots",
            "Hz",
            "offered/s",
            "processed/s",
            "% of offer",
            "lag p50 ms",
            "lag p99 ms",
            "worst 1-s p99",
            "send→proc p99",
            "client stall p99",
            "srv CPU %",
            "cli CPU %",
            "failed",
            "verdict",
        ],
        rows,
        title=f"Heartbeats: R robots x H Hz over Thrift, {args.beat_warmup:g} s warm-up + "
        f"{args.beat_seconds:g} s measured per step; lag = processed - due - client stall, "
        "median of the 1-s windows' percentiles; "
        f"pass = lag p99 <= {limit:.0f} ms (10 % of the {tx.heartbeat_timeout:g} s timeout), >= 99 % "
        "processed, no failed call",
        formats=[
            None,
            ",",
            ".3g",
            ",.0f",
            ",.0f",
            ".1f",
            ".2f",
            ".2f",
            ".2f",
            ".2f",
            ".2f",
            ".0f",
            ".0f",
            ",",
            None,
        ],
    )
    summary = []
    best: dict[str, StepResult | None] = {}
    for name in ("txrobot", "bare"):
        results = ramps[name]
        ok = best[name] = max((r for r in results if r.passed), key=lambda r: r.offered, default=None)
        bad = min((r for r in results if not r.passed), key=lambda r: r.offered, default=None)
        summary.append(
            [
                name,
                f"{ok.robots} x {ok.hz:.3g} Hz" if ok else "-",
                ok.achieved if ok else math.nan,
                ok.server_cpu if ok else math.nan,
                f"{bad.robots} x {bad.hz:.3g} Hz" if bad else "none failed",
                bad.achieved if bad else math.nan,
                bad.lag_p99 if bad else math.nan,
                bad.server_cpu if bad else math.nan,
            ]
        )
    print_table(
        ["server", "robots before", "robots after", "seconds", "ms/robot"],
        [[k, a, b, sec, 1e3 * sec / (b - a)] for k, a, b, sec in sorted(registrations)],
        title=f"Registration over Thrift between steps ({args.register_concurrency} concurrent "
        "registerRobot calls, 5 Loomo resources each)",
        formats=[None, ",", ",", ".1f", ".1f"],
    )
    tx_best, bare_best = best["txrobot"], best["bare"]
    ratio = tx_best.achieved / bare_best.achieved if tx_best and bare_best else math.nan
    print_table(
        [
            "server",
            "sustained R x H",
            "beats/s",
            "srv CPU %",
            "first failing R x H",
            "beats/s",
            "lag p99 ms",
            "srv CPU %",
        ],
        summary,
        title=f"Heartbeat capacity: txrobot/bare sustained beats/s = {ratio:.2f}{TIMES} "
        "('none failed': the ramp or its budget ended first, so the sustained figure is a lower bound)",
        formats=[None, None, ",.0f", ".0f", None, ",.0f", ".1f", ".0f"],
    )
    for title, rows in hot_spots:
        print_hot_spots(rows, title)


# --------------------------------------------------------------------------------------------------


async def main(args: argparse.Namespace) -> None:
    print("bench_gateway: REST, websocket fan-out and heartbeats of the gateway over loopback")
    print(machine_line())
    print("load average (1, 5, 15 min) at start: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(
        f"rounds={args.rounds} requests={args.requests:,} concurrency={args.concurrency} "
        f"client={args.client} "
        f"subscribers={args.subscribers} beat steps={len(args.beat_steps)} (max {args.max_robots} robots, "
        f"{args.beat_budget:g} s of beating per server); servers in spawned processes"
    )
    for part, bench in (("rest", bench_rest), ("ws", bench_ws), ("beats", bench_beats)):
        if part not in args.only:
            continue
        started = time.perf_counter()
        tx, bare = ServerProcess("txrobot"), ServerProcess("bare")
        print(f"\n[{part}] fresh servers up in {time.perf_counter() - started:.1f} s", flush=True)
        try:
            await bench(args, tx, bare)
        finally:
            tx.stop()
            bare.stop()
        print(f"[{part}] done in {time.perf_counter() - started:.1f} s", flush=True)
    print("load average (1, 5, 15 min) at end: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: few requests, 2 rounds, short steps")
    parser.add_argument("--only", default="rest,ws,beats", help="comma-separated parts: rest, ws, beats")
    parser.add_argument("--rounds", type=int, default=5, help="rounds per REST / websocket measurement")
    parser.add_argument("--requests", type=int, default=2_000, help="measured requests per REST round")
    parser.add_argument("--warmup", type=int, default=200, help="unmeasured requests before each REST round")
    parser.add_argument(
        "--concurrency", type=int, default=16, help="keep-alive connections of the REST client"
    )
    parser.add_argument("--client", choices=("raw", "httpx"), default="raw", help="REST client")
    parser.add_argument(
        "--no-client-check", dest="client_check", action="store_false", help="skip the raw-vs-httpx table"
    )
    parser.add_argument(
        "--subscribers", default="1,100,1000", help="comma-separated websocket subscriber counts"
    )
    parser.add_argument("--ws-messages", type=int, default=200, help="most messages per fan-out round")
    parser.add_argument(
        "--ws-deliveries", type=int, default=30_000, help="cap on messages * subscribers per fan-out round"
    )
    parser.add_argument("--ws-min-messages", type=int, default=20, help="fewest messages per fan-out round")
    parser.add_argument("--ws-warmup", type=int, default=3, help="unmeasured messages per fan-out round")
    parser.add_argument(
        "--beat-steps",
        default="100x2,250x2,500x2,1000x2,1500x2,2000x2,2000x4,2000x6,2000x8,2000x12,2000x16",
        help="heartbeat ramp as ROBOTSxHZ, comma-separated, in rising order",
    )
    parser.add_argument("--beat-seconds", type=float, default=4.0, help="measured seconds per heartbeat step")
    parser.add_argument(
        "--beat-warmup", type=float, default=1.5, help="unmeasured seconds per heartbeat step"
    )
    parser.add_argument("--bisect", type=int, default=2, help="bisection steps after the first failing step")
    parser.add_argument("--beat-budget", type=float, default=60.0, help="most seconds of beating per server")
    parser.add_argument("--max-robots", type=int, default=2_000, help="most simulated robots")
    parser.add_argument("--seed", type=int, default=1, help="seed of the heartbeat phases")
    parser.add_argument(
        "--register-concurrency", type=int, default=32, help="concurrent registerRobot calls while growing"
    )
    parser.add_argument(
        "--no-profile", dest="profile", action="store_false", help="skip the cProfile hot-spot tables"
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds = min(args.rounds, 2)
        args.requests = min(args.requests, 300)
        args.warmup = min(args.warmup, 50)
        args.subscribers = "1,20"
        args.ws_messages = min(args.ws_messages, 20)
        args.ws_min_messages = min(args.ws_min_messages, 5)
        args.beat_steps = "20x2,100x4"
        args.beat_seconds = min(args.beat_seconds, 1.0)
        args.beat_warmup = min(args.beat_warmup, 0.5)
        args.bisect = 0
        args.beat_budget = min(args.beat_budget, 10.0)
    args.only = {part.strip() for part in args.only.split(",") if part.strip()}
    args.subscribers = [int(n) for n in str(args.subscribers).split(",") if n.strip()]
    args.beat_steps = parse_steps(args.beat_steps)
    return args


if __name__ == "__main__":
    began = time.perf_counter()
    asyncio.run(main(parse_args()))
    print(f"\ntotal wall time {time.perf_counter() - began:.1f} s")
