"""A fleet of simulated robots that register over Thrift and send heartbeats, like ``ThriftLink``.

Each robot has its own RobotNode server (it answers the gateway's ``ping``
with the robot id, as a node must) and its own TCP connection to the
gateway, on which it registers with the five Loomo resources and its secret
(``registerRobot`` through thriftpy2's asyncio client: the connection is
then authenticated as that robot, like ``ThriftLink``'s), then beats with
at most one call in flight: pre-encoded ``heartbeat(robot)`` calls of the
strict binary protocol (buffered transport), each answer checked against
the one expected byte string. :func:`beat_step` runs R robots at H Hz and
matches the beats the server recorded with the ones sent. The secrets are
:func:`secret_of` each robot; :func:`write_secrets` writes them for the
server (``TXROBOT_ROBOT_SECRETS``).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import random
import struct
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from _gateway import HOST, Beats, ServerProcess
from _stats import nanmedian, percentile, quiet_gc
from thriftpy2.contrib.aio.client import TAsyncClient
from thriftpy2.contrib.aio.protocol.binary import TAsyncBinaryProtocolFactory
from thriftpy2.contrib.aio.socket import TAsyncSocket
from thriftpy2.contrib.aio.transport.buffered import TAsyncBufferedTransportFactory

from txrobot.idl import txrobot_thrift as _t
from txrobot.shared._thrift import ThriftServer
from txrobot.shared.models import model_to_thrift
from txrobot.twin.fake_loomo import FakeLoomo

_HEARTBEAT = b"heartbeat"
_REPLY = struct.pack("!II", 0x80010002, len(_HEARTBEAT)) + _HEARTBEAT + struct.pack("!i", 0) + b"\x00"
"""The binary-protocol reply of a successful void ``heartbeat`` call with seqid 0 (22 bytes)."""


def robot_name(index: int) -> str:
    return f"bench-{index}"


def secret_of(robot: str) -> str:
    """The benchmark's secret of ``robot`` (known to both sides; never a real deployment's)."""
    return f"{robot}-bench-secret-0123456789"


def write_secrets(path: Path, count: int) -> None:
    """The ``{robot: secret}`` file of the first ``count`` robots, for ``TXROBOT_ROBOT_SECRETS``."""
    path.write_text(json.dumps({robot_name(i): secret_of(robot_name(i)) for i in range(count)}))


class _Node:
    """A robot's RobotNode server: answers ``ping`` (registration checks it); nothing else is called."""

    def __init__(self, robot: str) -> None:
        self.robot = robot

    async def ping(self) -> str:
        return self.robot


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
        return nanmedian([percentile(g, q) for g in groups if g])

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


class _Port(Protocol):
    """Where the robots register: a server's Thrift robot port."""

    @property
    def thrift_port(self) -> int: ...


class Fleet:
    """Simulated robots of one server: registered over Thrift, one raw connection each."""

    def __init__(
        self, server: ServerProcess | _Port, register_concurrency: int = 32, *, first: int = 0
    ) -> None:
        """``first``: the number of the first robot's name (fleets of one control plane must not share
        names: a robot registering with a second gateway moves there)."""
        self.server = server
        self.first = first
        self.register_concurrency = register_concurrency
        self.robots: list[Robot] = []
        self._nodes: list[ThriftServer] = []

    async def grow(self, count: int) -> float:
        """Register and connect robots up to ``count``; returns the seconds the registration took."""
        if count <= len(self.robots):
            return 0.0
        started = time.perf_counter()
        names = [robot_name(self.first + i) for i in range(len(self.robots), count)]
        gate = asyncio.Semaphore(self.register_concurrency)

        async def register(name: str) -> Robot:
            async with gate:
                return await self._register(name)

        self.robots += await asyncio.gather(*(register(n) for n in names))
        return time.perf_counter() - started

    async def _register(self, name: str) -> Robot:
        """Serve the robot's RobotNode, connect, ``registerRobot`` on that connection; the beat connection."""
        node = ThriftServer(_t.RobotNode, _Node(name), HOST, 0)
        self._nodes.append(node)
        callback_port = await node.start()
        sock = TAsyncSocket(HOST, self.server.thrift_port, socket_timeout=None, connect_timeout=60_000)
        transport = TAsyncBufferedTransportFactory().get_transport(sock)
        await transport.open()
        client = TAsyncClient(_t.RobotGateway, TAsyncBinaryProtocolFactory().get_protocol(transport))
        resources = [model_to_thrift(r) for r in FakeLoomo(name).resources()]
        await client.registerRobot(name, resources, HOST, callback_port, secret_of(name))
        return Robot(name, sock.reader, sock.writer, heartbeat_call(name))

    async def close(self) -> None:
        for robot in self.robots:
            robot.writer.close()
        for robot in self.robots:
            with contextlib.suppress(OSError):
                await robot.writer.wait_closed()
        for node in self._nodes:
            await node.stop()
        await asyncio.sleep(0.2)  # let the server see every EOF before anything else runs


@dataclass(frozen=True)
class _Schedule:
    """One step's times (``loop.time()``): beats are due from ``begin`` until ``end``."""

    begin: float
    period: float
    measure_from: float
    end: float
    give_up: float


async def _beat(robot: Robot, plan: _Schedule, due: float, failed: list[int]) -> None:
    """Beat on ``robot``'s schedule from ``due``, one call in flight; count failures in ``failed[0]``."""
    loop = asyncio.get_running_loop()
    robot.due, robot.stall, robot.sent = [], [], []
    answered = 0.0
    call, write, read = robot.call, robot.writer.write, robot.reader.readexactly
    end, give_up, period = plan.end, plan.give_up, plan.period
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
        failed[0] += due >= plan.measure_from
        due += period


@dataclass
class _Lags:
    """Sent beats matched with the processed ones, cut into 1-s windows of due time."""

    lag: list[list[float]]
    send_lag: list[list[float]]
    stall: list[float] = field(default_factory=list)
    matched: int = 0
    unprocessed: int = 0


def _match(active: list[Robot], beats: Beats, measure_from: float, seconds: float, offset_ns: int) -> _Lags:
    processed: dict[str, list[int]] = defaultdict(list)
    for robot_name, ns in beats:
        processed[robot_name].append(ns)
    windows = max(1, round(seconds))
    width = seconds / windows
    lags = _Lags([[] for _ in range(windows)], [[] for _ in range(windows)])
    for robot in active:
        done = processed.get(robot.name, [])
        lags.unprocessed += max(0, len(robot.sent) - len(done))  # sent, never processed
        for due, late, sent, ns in zip(robot.due, robot.stall, robot.sent, done, strict=False):
            if due < measure_from:
                continue
            slot = min(windows - 1, int((due - measure_from) / width))
            due_ns = int(due * 1e9) + offset_ns
            lags.lag[slot].append((ns - due_ns) / 1e6 - late * 1e3)
            lags.send_lag[slot].append((ns - sent) / 1e6)
            lags.stall.append(late * 1e3)
            lags.matched += 1
    return lags


async def beat_step(
    fleet: Fleet, robots: int, hz: float, warmup: float, seconds: float, rng: random.Random
) -> StepResult:
    """Beat ``robots`` robots at ``hz`` for ``warmup + seconds`` and match the server's records."""
    active = fleet.robots[:robots]
    fleet.server.take_beats()
    loop = asyncio.get_running_loop()
    period = 1 / hz
    begin = loop.time() + 0.2
    end = begin + warmup + seconds
    plan = _Schedule(begin, period, begin + warmup, end, end + 2.0)
    failed = [0]
    with quiet_gc():
        cpu_server, cpu_client = fleet.server.cpu_seconds(), time.process_time()
        # loop.time() and time.time_ns() differ by a constant: due times are converted with it.
        offset_ns = time.time_ns() - int(loop.time() * 1e9)
        await asyncio.gather(*(_beat(r, plan, begin + rng.random() * period, failed) for r in active))
        elapsed = max(loop.time(), end) - begin
        cpu_server = fleet.server.cpu_seconds() - cpu_server
        cpu_client = time.process_time() - cpu_client
    lags = _match(active, fleet.server.take_beats(), plan.measure_from, seconds, offset_ns)
    return StepResult(
        server=fleet.server.kind,
        robots=robots,
        hz=hz,
        seconds=seconds,
        processed=lags.matched,
        lag=lags.lag,
        send_lag=lags.send_lag,
        stall=lags.stall,
        failed=failed[0] + lags.unprocessed,
        server_cpu=100 * cpu_server / elapsed,
        client_cpu=100 * cpu_client / elapsed,
        limit_ms=100 * fleet.server.heartbeat_timeout,
    )
