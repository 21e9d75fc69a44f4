"""The two servers the gateway benchmarks load, each in its own spawned process, and their harness.

Each ``bench_gateway_*.py`` script starts two fresh server processes with
``multiprocessing`` (spawn); the script's own process is only the load
generator, so servers and client never share an event loop or the GIL:

* **txrobot**: ``ControlPlane()`` on its defaults, its Thrift robot port
  (``plane.serve_robots``: the ``RobotBridge``) and ``Gateway`` (uvicorn) on
  free ports of 127.0.0.1, as ``txrobot up`` runs them. The only addition is
  a wrapper around ``plane.resources.heartbeat`` (an instance attribute; the
  project code is unchanged) that records ``time.time_ns()`` once the
  resource service has processed a beat.
* **bare**: a minimal FastAPI app served by uvicorn with the gateway's exact
  ``uvicorn.Config`` settings (asyncio loop, h11, ``lifespan="off"``, same
  websocket limits and ping interval), and a thriftpy2 ``RobotGateway``
  server (the project's ``ThriftServer`` helper) whose ``heartbeat`` only
  records the time. It is the baseline every table compares with, measured
  in the same run.

The load generator drives a server over a pipe (:class:`ServerProcess`):
recorded beats, the server process's CPU time (``time.process_time()``, every
thread; 100 % = one core) and a cProfile run (CPU-time clock) on demand.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import cProfile
import itertools
import json
import multiprocessing
import tempfile
import time
from collections.abc import Awaitable, Callable
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from _hotspots import hot_spots
from _stats import load_line, machine_line
from fastapi import FastAPI, WebSocket, WebSocketDisconnect

from txrobot.idl import txrobot_thrift as _t

TOKEN = "bench-gateway-token"
HOST = "127.0.0.1"
UVICORN_OPTIONS: dict[str, Any] = {
    "log_level": "warning",
    "lifespan": "off",
    "ws_max_size": 64 << 10,
    "ws_ping_interval": 20.0,
}
"""The gateway's own uvicorn settings (services/gateway/server.py), reused by the bare server."""

Beats = list[tuple[str, int]]
"""Recorded heartbeats: (robot, processed ``time.time_ns()``)."""


# --------------------------------------------------------------------------------------------------
# Server processes (run in a spawned child; nothing here runs in the load generator)
# --------------------------------------------------------------------------------------------------


def _server_process(kind: str, conn: Connection) -> None:
    # "bare": thriftpy2's own processor for every call; "bare-short": the project's short path too
    asyncio.run(_serve_txrobot(conn) if kind == "txrobot" else _serve_bare(conn, kind == "bare-short"))


async def _serve_txrobot(conn: Connection) -> None:
    from txrobot.services.gateway.config import GatewayConfig
    from txrobot.services.gateway.server import Gateway
    from txrobot.system import ControlPlane

    beats: Beats = []
    async with ControlPlane() as plane:
        original = plane.resources.heartbeat
        record = beats.append
        now_ns = time.time_ns

        async def heartbeat(robot: str) -> None:
            await original(robot)
            record((robot, now_ns()))

        plane.resources.heartbeat = heartbeat  # type: ignore[method-assign]
        bridge = await plane.serve_robots(HOST, 0)
        with tempfile.TemporaryDirectory() as state_dir:
            config = GatewayConfig(host=HOST, port=0, robot_port=0, token=TOKEN, state_dir=Path(state_dir))
            gateway = Gateway(plane, config)
            await gateway.start()
            try:
                info = {
                    "http_port": gateway.port,
                    "thrift_port": bridge.port,
                    "heartbeat_timeout": plane.resources.config.heartbeat_timeout,
                }
                await _control(conn, info, beats)
            finally:
                await gateway.stop()


class _BareRobotGateway:
    """RobotGateway handler that only records heartbeats."""

    def __init__(self, beats: Beats) -> None:
        self._record = beats.append

    async def registerRobot(
        self, robot: str, resources: list[Any], host: str, port: int, secret: str = ""
    ) -> list[Any]:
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
        await _bare_websocket(websocket, queues)

    return app


async def _bare_websocket(websocket: WebSocket, queues: set[asyncio.Queue[dict[str, Any]]]) -> None:
    """One queue and one sender task per connection, like the gateway."""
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


async def _serve_bare(conn: Connection, text_calls: bool = False) -> None:
    import uvicorn

    from txrobot.shared._thrift import ThriftServer

    beats: Beats = []
    thrift = ThriftServer(_t.RobotGateway, _BareRobotGateway(beats), HOST, 0, text_calls=text_calls)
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


class _Commands:
    """The answers a server process gives the load generator."""

    def __init__(self, beats: Beats) -> None:
        self.beats = beats
        self.profiler: cProfile.Profile | None = None

    def answer(self, command: Any) -> Any:
        if command == "beats":
            taken = self.beats[:]
            self.beats.clear()
            return taken
        if command == "cpu":
            return time.process_time()
        if command == "profile":
            self.profiler = cProfile.Profile(time.process_time)
            self.profiler.enable()
            return "ok"
        if command == "profile_stop" and self.profiler is not None:
            self.profiler.disable()
            spots, self.profiler = hot_spots(self.profiler, 12), None
            return spots
        return ("error", f"unknown command {command!r}")


async def _control(conn: Connection, info: dict[str, Any], beats: Beats) -> None:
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
    commands = _Commands(beats)
    conn.send(("ready", info))
    try:
        while (command := await inbox.get()) != "stop":
            conn.send(commands.answer(command))
    finally:
        loop.remove_reader(fd)


# --------------------------------------------------------------------------------------------------
# Load generator side
# --------------------------------------------------------------------------------------------------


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

    def take_beats(self) -> Beats:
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


Bench = Callable[[argparse.Namespace, ServerProcess, ServerProcess], Awaitable[None]]
"""One benchmark part: ``bench(args, txrobot_server, bare_server)``."""


def make_parser(doc: str, quick_help: str) -> argparse.ArgumentParser:
    """An argument parser described by ``doc``'s first paragraph, with ``--quick``."""
    result = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    result.add_argument("--quick", action="store_true", help=quick_help)
    return result


def add_rounds(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument("--rounds", type=int, default=5, help=f"rounds per {what} measurement")


def add_no_profile(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--no-profile", dest="profile", action="store_false", help="skip the cProfile hot-spot tables"
    )


async def _run(title: str, settings: str, part: str, bench: Bench, args: argparse.Namespace) -> None:
    print(title)
    print(machine_line())
    print(load_line("start"))
    print(f"{settings}; servers in spawned processes")
    started = time.perf_counter()
    tx, bare = ServerProcess("txrobot"), ServerProcess("bare")
    print(f"\n[{part}] fresh servers up in {time.perf_counter() - started:.1f} s", flush=True)
    try:
        await bench(args, tx, bare)
    finally:
        tx.stop()
        bare.stop()
    print(f"[{part}] done in {time.perf_counter() - started:.1f} s", flush=True)
    print(load_line("end"))


def run(title: str, settings: str, part: str, bench: Bench, args: argparse.Namespace) -> None:
    """Print the report's head, run ``bench`` against fresh txrobot and bare servers, print the time."""
    began = time.perf_counter()
    asyncio.run(_run(title, settings, part, bench, args))
    print(f"\ntotal wall time {time.perf_counter() - began:.1f} s")
