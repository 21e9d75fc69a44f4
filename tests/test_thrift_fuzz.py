"""A fuzz test of the Thrift ``RobotGateway`` port: random and adversarial calls, then raw byte frames.

The control plane and its robot port run in a thread of their own (their own event loop); hypothesis
drives a synchronous thriftpy2 client over loopback. The inputs are the IDL's calls with adversarial
values (NaN, ±Infinity, huge numbers, invalid UTF-8 such as CESU-8 lone surrogates, deep and broken
JSON, wrong robot ids, unknown runs), first on a connection registered as ``fz-1``, then on one that
never registered; then raw byte frames on fresh sockets. Passing means: no crash (no ``InternalError``,
no dropped connection, no exception logged by the server), every refused call changed nothing (the
resources, leases, transactions and the bus events before and after), and the server still answers a
normal call at the end. ``TXROBOT_FUZZ_EXAMPLES`` scales the number of inputs (default 10,000 in all).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import socket
import threading
from collections.abc import Coroutine, Iterator
from typing import Any

import pytest
import thriftpy2.rpc
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_robot_trust import ExternalNode, call_frame, state_of

from txrobot.idl import txrobot_thrift as _t
from txrobot.services.resource import ResourceConfig
from txrobot.system import ControlPlane, ControlPlaneConfig

EXAMPLES = int(os.environ.get("TXROBOT_FUZZ_EXAMPLES", "10000"))
CALLS, UNBOUND, FRAMES = EXAMPLES * 6 // 10, EXAMPLES * 1 // 10, EXAMPLES * 3 // 10
ROBOT = "fz-1"
#: Calls between two runs: a run the node never reports would fail on the task timeout meanwhile.
RENEW_EVERY = 400
FUZZ = settings(deadline=None, database=None, derandomize=True, suppress_health_check=list(HealthCheck))


class Server:
    """The control plane and its robot port in a thread; ``run(coro)`` runs a coroutine there."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self.ready = threading.Event()
        self.stopping: asyncio.Event | None = None
        self.thread = threading.Thread(target=self.loop.run_until_complete, args=(self._main(),), daemon=True)

    async def _main(self) -> None:
        self.stopping = asyncio.Event()
        config = ControlPlaneConfig(resource=ResourceConfig(heartbeat_timeout=3600.0), twin=False)
        async with ControlPlane(config=config) as plane:
            self.plane = plane
            self.port = (await plane.serve_robots("127.0.0.1", 0)).port
            self.node = ExternalNode(ROBOT, self.port)
            self.secret = plane.credentials.issue(ROBOT)
            self.node_port = await self.node.server.start()
            self.events = plane.bus.subscribe("**", maxsize=1 << 20)
            self.ready.set()
            await self.stopping.wait()
            await self.node.close()

    def run(self, coro: Coroutine[Any, Any, Any]) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout=30)

    def stop(self) -> None:
        assert self.stopping is not None
        self.loop.call_soon_threadsafe(self.stopping.set)
        self.thread.join(10)


@pytest.fixture(scope="module")
def server() -> Iterator[Server]:
    running = Server()
    running.thread.start()
    assert running.ready.wait(20)
    yield running
    running.stop()


def connect(server: Server, *, register: bool) -> Any:
    client = thriftpy2.rpc.make_client(_t.RobotGateway, "127.0.0.1", server.port, timeout=10_000)
    if register:
        resources = server.node.resources()
        client.registerRobot(ROBOT, resources, "127.0.0.1", server.node_port, server.secret)
    return client


async def _start_run(server: Server) -> str:
    """A transaction on fz-1 whose task the node accepted and never reports: its run id."""
    plane = server.plane
    body = {"task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "hi"}}]}]}
    server.node.calls.clear()
    await plane.transactions.register(body)
    for _ in range(300):
        if starts := [call[1] for call in server.node.calls if call[0] == "startTask"]:
            return starts[-1]
        await asyncio.sleep(0.01)
    raise AssertionError("no task started on fz-1")


# -- strategies over the IDL ---------------------------------------------------------------------------

BAD_TEXT = [b"\xed\xa0\x80", b"fz-\xed\xbf\xbf", b"\xff\xfe", b"\xc0\x80", "", "a" * 70_000, "fz-1\x00"]
robots = (
    st.sampled_from([ROBOT, "loomo-1", "fz-2", "", "a.b", "x" * 65])
    | st.text(max_size=20)
    | st.binary(max_size=8)
)
texts = st.text(max_size=40) | st.binary(max_size=16) | st.sampled_from(BAD_TEXT)
doubles = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([1e308, -1e308, 5e-324, -0.0])
i32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)
json_leaf = (
    st.none() | st.booleans() | st.integers(min_value=-(10**30), max_value=10**30) | st.text(max_size=10)
)
json_value = st.recursive(
    json_leaf,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
)
documents = (
    st.builds(json.dumps, st.dictionaries(st.text(max_size=5), json_value, max_size=4))
    | st.sampled_from(
        [
            '{"x": NaN}',
            '{"x": -Infinity}',
            '{"x": 1e999}',
            '{"x": "\\ud800"}',
            '{"\\udfff": 1}',
            "[]",
            "{",
            "null",
            '{"x": ' + "[" * 40 + "]" * 40 + "}",
            "[" * 5_000 + "]" * 5_000,
            '{"x": ' + "1" * 5_000 + "}",
        ]
    )
    | texts
)


def struct_of(cls: type, **fields: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    """Instances of a thriftpy2 struct with each field drawn from its strategy, or left out."""
    return st.fixed_dictionaries({}, optional=fields).map(lambda values: cls(**values))


resources = struct_of(
    _t.Resource, id=texts, robot=robots, kind=st.sampled_from(["LoomoBase", "LoomoVoice", "Nope"]) | texts,
    sharing=i32, state=i32, holders=st.lists(texts, max_size=3), epoch=st.integers(-(2**63), 2**63 - 1),
    last_heartbeat=doubles,
)  # fmt: skip
poses = struct_of(
    _t.RobotPose, robot=robots, x_cm=doubles, y_cm=doubles, theta_deg=doubles, timestamp=doubles
)
events = struct_of(
    _t.Event, type=st.sampled_from(["PersonDetected", "Topic", "transaction.finished", "robot.pose"]) | texts,
    payload_json=documents, source=texts, seq=st.integers(-(2**63), 2**63 - 1), timestamp=doubles,
    reply_to=texts,
)  # fmt: skip
runs = st.sampled_from(["RUN", "tx-1/0/0", "tx-999/0/0", ""]) | texts
results = struct_of(
    _t.TaskResult, run_id=runs, status=i32 | st.sampled_from([1, 2, 3]), reason=texts, output_json=documents
)

calls = st.one_of(
    st.tuples(st.just("heartbeat"), robots),
    st.tuples(st.just("unregisterRobot"), st.sampled_from(["loomo-1", "fz-2", ""]) | texts),
    st.tuples(st.just("authenticate"), robots, texts),
    st.tuples(st.just("registerRobot"), robots, st.lists(resources, max_size=4), texts, i32, texts),
    st.tuples(st.just("reportProgress"), robots, runs, doubles, texts),
    st.tuples(st.just("reportResult"), robots, results),
    st.tuples(st.just("publishEvent"), robots, events),
    st.tuples(st.just("publishPose"), poses),
)


# -- the properties ---------------------------------------------------------------------------------------


class Harness:
    """One fuzzed connection: calls, checks, and the counts the test reports."""

    def __init__(self, server: Server, *, owner: Harness | None = None) -> None:
        self.server = server
        self.owner = owner or self
        """The harness whose connection speaks for fz-1 (this one, unless given)."""
        self.client = connect(server, register=owner is None)
        self.run_id = server.run(_start_run(server)) if owner is None else owner.run_id
        self.counts = {"accepted": 0, "refused": 0}
        self.calls = 0

    def renew(self) -> None:
        """End fz-1's run and start the next (before the task timeout ends it in the middle of a call)."""
        with contextlib.suppress(_t.ProtocolError):
            self.client.reportResult(ROBOT, _t.TaskResult(run_id=self.run_id, status=_t.TaskStatus.SUCCEEDED))
        self.server.run(self._restore(ended=True))

    def call(self, method: str, *args: Any) -> None:
        self.calls += 1
        if self.calls % RENEW_EVERY == 0:
            self.owner.renew()
            self.run_id = self.owner.run_id
        args = tuple(self.run_id if a == "RUN" else a for a in args)
        if method == "reportResult" and args[1].run_id == "RUN":
            args[1].run_id = self.run_id
        before, _ = self.server.run(self._state())
        try:
            getattr(self.client, method)(*args)
        except _t.ProtocolError as exc:
            assert exc.kind != "InternalError", (method, args, exc.message)
            after = self.server.run(self._state())
            assert after == (before, []), (method, exc.kind, _difference(before, after[0]), after[1])
            self.counts["refused"] += 1
            return
        self.counts["accepted"] += 1
        ended = method == "reportResult" and args[1].run_id == self.run_id
        self.server.run(self._restore(ended=ended))

    async def _state(self) -> tuple[Any, list[str]]:
        """The plane's state, and the events published since the last look."""
        server = self.server
        events = []
        while server.events.qsize():
            events.append(server.events.get_nowait())
        return (await state_of(server.plane), [e.type for e in events if e.source != "transaction"])

    async def _restore(self, *, ended: bool = False) -> None:
        """After an accepted call that removed fz-1 or (``ended``) reported its run, put them back."""
        plane = self.server.plane
        if ended:  # the result reaches the transaction service through the bus: wait for its cleanup
            with contextlib.suppress(TimeoutError):
                await plane.transactions.wait(self.run_id.split("/")[0], timeout=5)
        if ROBOT not in await plane.resources.robots():
            await asyncio.to_thread(self.client.registerRobot, ROBOT, self.server.node.resources(),
                                    "127.0.0.1", self.server.node_port, self.server.secret)  # fmt: skip
        for tx in await plane.transactions.list():
            if tx.state.value not in ("queued", "running"):
                await plane.transactions.wait(tx.id, timeout=5)  # its cleanup is done
        if not any(tx.state.value in ("queued", "running") for tx in await plane.transactions.list()):
            self.run_id = await _start_run(self.server)
            await asyncio.sleep(0.02)  # the start's reply and events


def _difference(before: tuple[Any, ...], after: tuple[Any, ...]) -> list[tuple[Any, Any]]:
    return [(b, a) for b, a in zip(before, after, strict=True) if b != a]


@pytest.fixture(scope="module")
def bound(server: Server) -> Iterator[Harness]:
    harness = Harness(server)
    yield harness
    harness.client.close()


@pytest.fixture(scope="module")
def unbound(server: Server, bound: Harness) -> Iterator[Harness]:
    harness = Harness(server, owner=bound)
    yield harness
    harness.client.close()


@pytest.fixture
def no_server_errors(caplog) -> Iterator[None]:
    caplog.set_level(logging.WARNING)
    yield
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert not errors, [r.getMessage() for r in errors[:5]]


@pytest.mark.timeout(120)
@settings(FUZZ, max_examples=CALLS)
@given(call=calls)
def test_fuzzed_calls_on_a_registered_connection_never_crash_and_refusals_change_nothing(
    bound, no_server_errors, call
):
    bound.call(*call)


@pytest.mark.timeout(60)
@settings(FUZZ, max_examples=UNBOUND)
@given(call=calls)
def test_fuzzed_calls_on_an_unregistered_connection_never_crash_and_refusals_change_nothing(
    unbound, no_server_errors, call
):
    if call[0] == "registerRobot":  # a valid registration would bind it; registerRobot is fuzzed above
        call = (call[0], call[1], call[2], call[3], call[4], "not the secret of anyone")
    unbound.call(*call)


HEADER = b"\x80\x01\x00\x01"
frames = (
    st.binary(max_size=256)
    | st.builds(
        lambda method, body: call_frame(method, body),
        st.sampled_from(
            ["heartbeat", "registerRobot", "reportResult", "publishEvent", "publishPose", "nope"]
        ),
        st.binary(max_size=128),
    )
    | st.builds(lambda body: HEADER + body, st.binary(max_size=64))
)


@pytest.mark.timeout(120)
@settings(FUZZ, max_examples=FRAMES)
@given(frame=frames)
def test_raw_byte_frames_never_bring_the_server_down(server, no_server_errors, frame):
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as sock:
        sock.sendall(frame)
        sock.shutdown(socket.SHUT_WR)
        sock.settimeout(2)
        while sock.recv(65536):  # the server answers or closes; it never hangs on a closed stream
            pass


def test_the_server_still_answers_after_the_fuzzing(server, bound: Harness):
    client = connect(server, register=True)
    try:
        client.heartbeat(ROBOT)
        client.publishPose(_t.RobotPose(robot=ROBOT, x_cm=1.0, y_cm=2.0))
    finally:
        client.close()
    total = bound.counts["accepted"] + bound.counts["refused"]
    assert total >= CALLS * 0.9 and bound.counts["refused"] > 0, bound.counts
