"""Language model workers (``txrobot serve llm``): generation shared in the queue group ``llm``.

On a real nats-server on loopback: two :class:`BackendServer` workers (scripted backends, each
answering its own name) share a :class:`RemoteBackend`'s calls; with none running a call is a
:class:`BackendError` that says what to start; bad arguments are refused on both sides. A gateway
over a :class:`RemotePlane` answers /llm and /chat as the gateway over the plane itself (errors
and the 503 while a worker warms included). Then the processes: a scheduler, a gateway, two
workers on the embedded model and a robot node: a request gets choices, a chosen one runs on the
twin and registers, a chat session works, and after the scheduler is SIGKILLed the next one has
the request and an open chat session (the shared store's).
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import uuid
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass
from typing import Any

import httpx
import pytest
from _llm_fakes import BEDROOM, KITCHEN
from _processes import Process
from test_serve_processes import AUTH, SECRET, _free_port, _gateway, _online, _until, env, processes

from txrobot.llm import BackendError
from txrobot.llm.backends import Backend, GenerationRequest, Message, Readiness, warm_backend
from txrobot.services.gateway import create_app
from txrobot.services.remote import (
    GENERATION,
    BackendServer,
    PlaneServers,
    RemoteBackend,
    RemotePlane,
)
from txrobot.services.remote._wire import rpc_topic
from txrobot.shared.bus import Bus, NatsBus
from txrobot.system import ControlPlane

import _nats
import _postgres
from conftest import TOKEN, fast_config

nats_server = _nats.nats_server  # the fixtures, by their names
postgres_server = _postgres.postgres_server
postgres_url = _postgres.postgres_url
__all__ = ["env", "processes"]  # fixtures of the multi-process tests, used here by their names

HELLO = [Message("system", "You are a robot."), Message("user", "hello")]
HI = [{"role": "user", "content": "hi"}]


class NamedBackend(Backend):
    """Answers every call with its name (and how many calls it had)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.calls = 0

    async def complete(
        self,
        messages: list[Message],
        *,
        temperature: float = 0.0,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> str:
        self.calls += 1
        await asyncio.sleep(0.01)  # long enough for the calls to overlap
        return self.name


class SteadyBackend(Backend):
    """The kitchen greedily, the bedroom when sampled: the same choices for every request."""

    async def complete(self, messages, *, temperature=0.0, max_tokens=512, schema=None) -> str:
        return KITCHEN if temperature == 0 else BEDROOM


class BrokenBackend(Backend):
    async def complete(self, messages, *, temperature=0.0, max_tokens=512, schema=None) -> str:
        raise BackendError("the model ran out of memory", kind="load")


@pytest.fixture
async def connect(nats_server: str) -> AsyncIterator[Callable[[], Any]]:
    """``await connect()``: a new NATS connection under this test's prefix (as another process's)."""
    prefix = f"t{uuid.uuid4().hex[:12]}"
    opened: list[NatsBus] = []

    async def open_one() -> NatsBus:
        bus = await NatsBus.connect(nats_server, prefix=prefix)
        opened.append(bus)
        return bus

    try:
        yield open_one
    finally:
        for bus in reversed(opened):
            await bus.close()


async def _workers(connect: Callable[[], Any], backends: Sequence[Backend]) -> list[BackendServer]:
    servers = []
    for backend in backends:
        bus = await connect()
        server = BackendServer(bus, backend)
        await server.start()
        await bus.flush()
        servers.append(server)
    return servers


async def test_two_workers_share_the_calls_of_a_remote_backend(connect):
    one, two = NamedBackend("one"), NamedBackend("two")
    servers = await _workers(connect, [one, two])
    remote = RemoteBackend(await connect(), timeout=5)
    try:
        answers = await asyncio.gather(*(remote.complete(HELLO, max_tokens=8) for _ in range(24)))
        batch = await remote.complete_many(
            [GenerationRequest(tuple(HELLO), 0.0), GenerationRequest(tuple(HELLO), 0.7)], max_tokens=8
        )
    finally:
        for server in servers:
            await server.close()
    assert set(answers) == {"one", "two"}  # each worker answered some (24 calls: 2 ** -23 otherwise)
    assert one.calls + two.calls == 24 + 2
    assert len(batch) == 2 and set(batch) <= {"one", "two"}


async def test_a_remote_backend_describes_a_workers_backend(connect):
    servers = await _workers(connect, [NamedBackend("one")])
    try:
        status = await RemoteBackend(await connect(), timeout=5).describe()
    finally:
        await servers[0].close()
    assert (status.backend, status.state, status.loaded) == ("NamedBackend", Readiness.READY, None)


async def test_with_no_worker_a_call_is_a_backend_error_that_says_what_to_start(connect):
    remote = RemoteBackend(await connect(), timeout=5)
    with pytest.raises(
        BackendError, match=r"no language model worker answers: start one with `txrobot serve llm`"
    ):
        await remote.complete(HELLO)
    status = await remote.describe()
    assert status.state is Readiness.FAILED and "txrobot serve llm" in (status.warm_error or "")


async def test_a_workers_backend_error_crosses_as_a_backend_error(connect):
    servers = await _workers(connect, [BrokenBackend()])
    try:
        with pytest.raises(BackendError, match="ran out of memory") as caught:
            await RemoteBackend(await connect(), timeout=5).complete(HELLO)
    finally:
        await servers[0].close()
    assert caught.value.context.get("kind") == "load"


@pytest.mark.parametrize(
    ("call", "match"),
    [
        pytest.param(lambda r: r.complete([]), "at least one message", id="no-messages"),
        pytest.param(lambda r: r.complete(["hello"]), "each a Message", id="not-messages"),
        pytest.param(lambda r: r.complete(HELLO, temperature=5.0), "temperature", id="temperature"),
        pytest.param(lambda r: r.complete(HELLO, max_tokens=0), "max_tokens", id="max-tokens"),
        pytest.param(lambda r: r.complete_many([HELLO]), "GenerationRequest", id="not-requests"),
    ],
)
async def test_bad_arguments_are_refused_before_any_call(connect, call, match):
    one = NamedBackend("one")
    servers = await _workers(connect, [one])
    try:
        with pytest.raises(ValueError, match=match):
            await call(RemoteBackend(await connect(), timeout=5))
    finally:
        await servers[0].close()
    assert one.calls == 0


@pytest.mark.parametrize(
    ("args", "match"),
    [
        pytest.param({"messages": [], "max_tokens": 8}, "at least one message", id="no-messages"),
        pytest.param({"messages": [{"role": "user"}]}, "messages", id="malformed-message"),
        pytest.param(
            {"messages": [{"role": "user", "content": "hi"}], "temperature": 9},
            "temperature",
            id="temperature",
        ),
        pytest.param({"messages": HI, "prompt": "x"}, "prompt", id="unknown-argument"),
    ],
)
async def test_a_worker_refuses_bad_arguments_from_any_caller(connect, args, match):
    one = NamedBackend("one")
    servers = await _workers(connect, [one])
    caller: Bus = await connect()
    try:
        reply = await caller.request(rpc_topic(GENERATION, "complete"), {"args": args}, timeout=5)
    finally:
        await servers[0].close()
    error = reply.payload["error"]
    assert "InvalidArgument" in " ".join(error["types"]) and match in error["message"]
    assert one.calls == 0


# -- the gateway over a remote plane ----------------------------------------------------------


@dataclass
class Planes:
    plane: ControlPlane
    remote: RemotePlane


@contextlib.asynccontextmanager
async def _planes(connect: Callable[[], Any], backend: Backend) -> AsyncIterator[Planes]:
    """A plane whose language model is one worker serving ``backend``, its services on the bus."""
    config = fast_config()
    config.twin = False
    worker = (await _workers(connect, [backend]))[0]
    bus = await connect()
    plane = ControlPlane(config=config, bus=bus)
    plane.add_llm(RemoteBackend(plane.bus, timeout=5))  # before start, as `serve scheduler` does
    try:
        async with plane, PlaneServers(plane.bus, plane):
            await bus.flush()
            yield Planes(plane, RemotePlane(await connect(), timeout=5))
    finally:
        await worker.close()


@contextlib.asynccontextmanager
async def _client(plane: ControlPlane | RemotePlane) -> AsyncIterator[httpx.AsyncClient]:
    """An HTTP client of a gateway app over ``plane`` (in this process, no sockets)."""
    transport = httpx.ASGITransport(app=create_app(plane, TOKEN))
    headers = {"Authorization": f"Bearer {TOKEN}"}
    async with httpx.AsyncClient(transport=transport, base_url="http://gw", headers=headers) as client:
        yield client


async def _conversation(client: httpx.AsyncClient) -> list[tuple[int, Any]]:
    """Status and what matters of each answer of one /llm and /chat exchange, errors among them."""
    seen: list[tuple[int, Any]] = []
    status = await client.get("/llm")
    seen.append((status.status_code, {k: status.json()[k] for k in ("backend", "state", "settings")}))
    posted = await client.post("/llm/requests", json={"text": "drive to the kitchen", "n": 2})
    record = posted.json()
    seen.append((posted.status_code, (record["state"], [c["json"] for c in record["choices"]])))
    read = await client.get(f"/llm/requests/{record['id']}")
    seen.append((read.status_code, read.json()["choices"] == record["choices"]))
    listed = await client.get("/llm/requests", params={"limit": 1})
    seen.append((listed.status_code, [r["id"] for r in listed.json()] == [record["id"]]))
    chosen = await client.post(f"/llm/requests/{record['id']}/choose", json={"choice": 0})
    seen.append((chosen.status_code, chosen.json()["executed"]))
    for bad in (
        client.get("/llm/requests/request-404"),
        client.post("/llm/requests", json={"text": "x", "prompt": "no-such-prompt"}),
        client.post(f"/llm/requests/{record['id']}/choose", json={"choice": 7}),
        client.get("/chat/sessions/nobody"),
    ):
        answer = await bad
        seen.append((answer.status_code, answer.json()["error"]["type"]))
    session = (await client.post("/chat/sessions")).json()
    said = await client.post(f"/chat/sessions/{session['id']}/messages", json={"text": "to the kitchen"})
    seen.append((said.status_code, said.json()["state"]))
    picked = await client.post(f"/chat/sessions/{session['id']}/pick", json={"choice": 1})
    seen.append((picked.status_code, picked.json()["state"], picked.json()["messages"][-1]["kind"]))
    read_back = await client.get(f"/chat/sessions/{session['id']}")
    seen.append((read_back.status_code, len(read_back.json()["messages"])))
    closed = await client.delete(f"/chat/sessions/{session['id']}")
    gone = await client.get(f"/chat/sessions/{session['id']}")
    seen.append((closed.status_code, gone.status_code))
    health = await client.get("/health")
    seen.append((health.status_code, health.json()["llm"]))
    return seen


async def test_the_gateway_over_a_remote_plane_answers_llm_and_chat_as_over_the_plane(connect):
    answers = []
    async with _planes(connect, SteadyBackend()) as planes:
        for plane in (planes.plane, planes.remote):
            async with _client(plane) as client:
                answers.append(await _conversation(client))
    assert answers[0] == answers[1]
    local = answers[0]
    assert local[0][1]["backend"] == "SteadyBackend" and local[0][1]["state"] == "ready"
    assert local[1][1][0] == "ready" and local[4] == (200, True)
    errors = ["UnknownRequest", "InvalidArgument", "InvalidTransition", "UnknownSession"]
    assert [answer[1] for answer in local[5:9]] == errors
    assert local[9] == (200, "choosing") and local[-1] == (200, "ready")


class LoadingBackend(SteadyBackend):
    """A local model that loads until ``gate`` is set."""

    def __init__(self) -> None:
        self.gate = asyncio.Event()
        self.loaded = False

    async def load(self) -> None:
        await self.gate.wait()
        self.loaded = True


async def test_while_a_worker_warms_a_request_through_either_gateway_is_asked_to_retry(connect):
    backend = LoadingBackend()
    warming = asyncio.create_task(warm_backend(backend, HELLO, None))
    answers = []
    async with _planes(connect, backend) as planes:
        for plane in (planes.plane, planes.remote):
            async with _client(plane) as client:
                posted = await client.post("/llm/requests", json={"text": "drive to the kitchen"})
                status = (await client.get("/llm")).json()
                health = (await client.get("/health")).json()
            answers.append(
                (posted.status_code, posted.headers.get("Retry-After"), status["state"], health["llm"])
            )
        backend.gate.set()
        await warming
        ready = (await planes.remote.llm.status()).state
    assert answers == [(503, "2", "warming", "warming")] * 2
    assert ready is Readiness.READY


# -- the processes -------------------------------------------------------------------------------


def _worker(start: Callable[..., Process], env: dict[str, str], name: str) -> Process:
    """A ``txrobot serve llm`` worker on the embedded model (llama.cpp), started (not yet warm)."""
    return start(name, "serve", "llm", "--llm", "local", "--llm-engine", "llamacpp", env=env)


@pytest.mark.timeout(240)
def test_requests_and_a_chat_through_a_gateway_generate_on_two_worker_processes(processes, env):
    pytest.importorskip("llama_cpp")
    robot_port = _free_port()
    scheduler = processes("scheduler", "serve", "scheduler", "--lease-period", "1", env=env)
    workers = [_worker(processes, env, f"llm-{n}") for n in (1, 2)]
    scheduler.expect(r"scheduler serving")
    _, url = _gateway(processes, env, "gateway", robot_port)
    node = processes(
        "node",
        *("node", "--robot", "loomo-1", "--gateway", f"127.0.0.1:{robot_port}", "--x", "250", "--y", "250"),
        *("--time-scale", "0.01", "--heartbeat", "0.1", "--connect-timeout", "30", "--secret", SECRET),
        env=env,
    )
    node.expect(r"loomo-1 registered")
    for worker in workers:
        worker.expect(r"language model ready")
    with httpx.Client(base_url=url, headers=AUTH, timeout=60) as client:
        _until(lambda: _online(client), 30, "loomo-1 online")
        status = client.get("/llm").json()
        assert (status["backend"], status["loaded"], status["state"]) == ("LlamaCppBackend", True, "ready")

        posted = client.post("/llm/requests", json={"text": "drive to the kitchen"})
        assert posted.status_code == 201, posted.text
        record = posted.json()
        assert record["state"] == "ready" and record["choices"], record
        executions = []
        for n in range(len(record["choices"])):  # until one passes on the twin (the model may err)
            executions.append(client.post(f"/llm/requests/{record['id']}/choose", json={"choice": n}).json())
            if executions[-1].get("executed"):
                break
        assert all(e.get("verdict") is not None for e in executions), executions  # each ran on the twin
        assert executions[-1]["executed"], executions
        registered = client.get(f"/transactions/{executions[-1]['transaction']}")
        assert registered.status_code == 200 and registered.json()["task_lists"], registered.text

        session = client.post("/chat/sessions").json()
        said = client.post(f"/chat/sessions/{session['id']}/messages", json={"text": "drive to the bedroom"})
        assert said.status_code == 200 and said.json()["state"] == "choosing", said.text
        picked = client.post(f"/chat/sessions/{session['id']}/pick", json={"choice": 1})
        assert picked.status_code == 200 and picked.json()["messages"][-1]["kind"] == "verdict", picked.text
        assert client.delete(f"/chat/sessions/{session['id']}").status_code == 204
        kept = client.post("/chat/sessions").json()
        said = client.post(f"/chat/sessions/{kept['id']}/messages", json={"text": "say hello"})
        assert said.json()["state"] == "choosing", said.text

        # fail-over: the records are the shared store's, so the next leader has them
        scheduler.proc.send_signal(signal.SIGKILL)
        scheduler.proc.wait(timeout=10)
        successor = processes("scheduler-2", "serve", "scheduler", "--lease-period", "1", env=env)
        successor.expect(r"scheduler serving")
        again = client.get(f"/llm/requests/{record['id']}").json()
        assert (again["state"], len(again["executions"])) == ("executed", len(executions)), again
        assert client.get(f"/chat/sessions/{kept['id']}").json()["state"] == "choosing"
    node.kill()
    for process in (*workers, successor):
        assert process.terminate() == 0, process.lines[-20:]
