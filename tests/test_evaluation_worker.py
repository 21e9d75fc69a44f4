"""Twin evaluations served by workers in a queue group, over a real NATS server on loopback.

The workers and the caller each have a NATS connection of their own (as
separate processes would); ``benchmarks/bench_scaleout.py`` runs them as
processes. The evaluation service behind the workers is the control plane's.
"""

from __future__ import annotations

import asyncio
import contextlib
import uuid
from collections.abc import AsyncIterator, Sequence

import pytest
from _llm_fakes import KITCHEN, ScriptedBackend

from txrobot.examples import figure_3_6_triggers, patrol_transaction
from txrobot.services.evaluation import (
    EVALUATION_TOPIC,
    RemoteEvaluator,
    Verdict,
    WorkerConfig,
    serve_evaluations,
)
from txrobot.services.exceptions import InvalidArgument, UnknownRobot
from txrobot.services.transaction import TransactionInput
from txrobot.services.trigger import TriggerInput
from txrobot.shared.bus import Bus, InProcessBus, NatsBus, RequestTimeout
from txrobot.shared.exceptions import TxrobotError

import _nats
from conftest import eventually

nats_server = _nats.nats_server

TALK = {"priority": 3, "task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "hi"}}]}]}


class OddError(LookupError):
    """Not a txrobot error: the caller raises its nearest built-in base."""


class Counted:
    """An evaluation service that counts the evaluations it served."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.served = 0

    async def evaluate(
        self, transaction: TransactionInput | None = None, triggers: Sequence[TriggerInput] = ()
    ) -> Verdict:
        self.served += 1
        return await self.inner.evaluate(transaction, triggers)


class Failing:
    """An evaluation service that raises ``error`` every time."""

    def __init__(self, error: Exception) -> None:
        self.error = error

    async def evaluate(
        self, transaction: TransactionInput | None = None, triggers: Sequence[TriggerInput] = ()
    ) -> Verdict:
        raise self.error


@contextlib.asynccontextmanager
async def workers(buses: Sequence[Bus], services: Sequence[object]) -> AsyncIterator[None]:
    """``serve_evaluations`` on each bus with its service, subscribed when it yields."""
    tasks = []
    for bus, service in zip(buses, services, strict=True):
        started = asyncio.Event()
        tasks.append(asyncio.create_task(serve_evaluations(bus, service, started=started)))  # type: ignore[arg-type]
        await asyncio.wait_for(started.wait(), 5)
    try:
        yield
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


@pytest.fixture
async def connect(nats_server) -> AsyncIterator:
    """``await connect()``: a NatsBus on this test's own prefix (closed at the end)."""
    prefix, opened = f"t{uuid.uuid4().hex[:12]}", []

    async def make() -> NatsBus:
        opened.append(await NatsBus.connect(nats_server, prefix=prefix))
        return opened[-1]

    yield make
    for bus in opened:
        await bus.close()


@pytest.fixture
async def two_loomos(plane, add_loomo):
    await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0)
    await add_loomo("loomo-2", x_cm=750.0, y_cm=750.0)
    await eventually(lambda: len(plane.world.poses) == 2)


async def test_two_workers_share_the_requests(plane, two_loomos, connect):
    services = [Counted(plane.evaluation), Counted(plane.evaluation)]
    caller = RemoteEvaluator(await connect(), timeout=30)
    async with workers([await connect(), await connect()], services):
        verdicts = await asyncio.gather(*(caller.evaluate(TALK) for _ in range(24)))
    assert all(verdict.passed for verdict in verdicts)
    assert sum(s.served for s in services) == 24
    assert all(s.served for s in services)  # NATS picks one at random per request: both took some


async def test_the_llm_service_checks_a_chosen_plan_on_a_worker(plane, two_loomos, connect):
    served = Counted(plane.evaluation)
    evaluator = RemoteEvaluator(await connect(), timeout=30)
    service = plane.add_llm(ScriptedBackend([KITCHEN], cycle=True), evaluator=evaluator)
    async with workers([await connect()], [served]):
        record = await service.request("drive to the kitchen")
        execution = await service.choose(record.id, 0)
    assert execution.executed and execution.verdict is not None and execution.verdict.passed
    assert served.served == 1  # on the worker, not in the plane


async def test_a_remote_verdict_is_the_local_one(plane, two_loomos, connect):
    transaction = plane.transactions.check(patrol_transaction())  # checked, as the LLM service sends it
    triggers = [plane.triggers.check(t) for t in figure_3_6_triggers()]
    caller = RemoteEvaluator(await connect(), timeout=30)
    async with workers([await connect()], [plane.evaluation]):
        remote = await caller.evaluate(transaction, triggers)
    local = await plane.evaluation.evaluate(transaction, triggers)
    assert remote.passed and remote == local


async def test_a_failing_plan_fails_the_same_remotely(plane, two_loomos, connect):
    plan = {**TALK, "task_lists": [{"tasks": [{"kind": "LoomoDrive", "parameters": {"location": "garage"}}]}]}
    caller = RemoteEvaluator(await connect(), timeout=30)
    async with workers([await connect()], [plane.evaluation]):
        remote = await caller.evaluate(plan)
    assert not remote.passed and remote == await plane.evaluation.evaluate(plan)


@pytest.mark.parametrize(
    ("error", "kind", "context"),
    [
        pytest.param(InvalidArgument("bad plan", field="x"), InvalidArgument, {"field": "x"}, id="service"),
        pytest.param(UnknownRobot("no robot", robot="loomo-9"), UnknownRobot, {"robot": "loomo-9"}, id="sub"),
        pytest.param(RuntimeError("the twin broke"), RuntimeError, None, id="builtin"),
        pytest.param(OddError("odd state"), LookupError, None, id="nearest-builtin-base"),
    ],
)
async def test_a_workers_error_reaches_the_caller_as_the_same_error(connect, error, kind, context):
    caller = RemoteEvaluator(await connect(), timeout=10)
    async with workers([await connect()], [Failing(error)]):
        with pytest.raises(kind, match=str(error)) as raised:
            await caller.evaluate(TALK)
    assert type(raised.value) is kind
    if context is not None:
        assert isinstance(raised.value, TxrobotError) and raised.value.context == context


async def test_the_services_own_refusal_comes_back(plane, connect):
    caller = RemoteEvaluator(await connect(), timeout=10)
    async with workers([await connect()], [plane.evaluation]):
        with pytest.raises(InvalidArgument, match="nothing to evaluate"):
            await caller.evaluate()


async def test_a_malformed_request_is_refused_and_the_worker_goes_on(plane, two_loomos, connect):
    caller_bus = await connect()
    async with workers([await connect()], [plane.evaluation]):
        answer = await caller_bus.request(EVALUATION_TOPIC, {"transaction": [1, 2]}, timeout=10)
        assert answer.payload["error"]["message"] == "an evaluation request's transaction must be an object"
        assert (await RemoteEvaluator(caller_bus, timeout=30).evaluate(TALK)).passed


async def test_no_worker_is_a_clear_timeout_over_nats(connect):
    with pytest.raises(RequestTimeout, match=r"no evaluation worker answered .*nobody subscribes"):
        await RemoteEvaluator(await connect(), timeout=10).evaluate(TALK)


async def test_no_worker_is_a_clear_timeout_in_process():
    bus = InProcessBus()
    with pytest.raises(RequestTimeout, match=r"no evaluation worker answered .* within 0\.05 s"):
        await RemoteEvaluator(bus, timeout=0.05).evaluate(TALK)


async def test_the_in_process_bus_serves_workers_too(plane, two_loomos):
    services = [Counted(plane.evaluation), Counted(plane.evaluation)]
    async with workers([plane.bus, plane.bus], services):
        verdicts = await asyncio.gather(*(RemoteEvaluator(plane.bus).evaluate(TALK) for _ in range(4)))
    assert all(v.passed for v in verdicts) and [s.served for s in services] == [2, 2]  # round-robin


@pytest.mark.parametrize(
    "kwargs",
    [
        pytest.param({"concurrency": 0}, id="no-concurrency"),
        pytest.param({"concurrency": 65}, id="too-much-concurrency"),
        pytest.param({"queue_size": 0}, id="no-queue"),
    ],
)
def test_worker_config_checks_its_ranges(kwargs):
    with pytest.raises(ValueError, match="must be within"):
        WorkerConfig(**kwargs)


@pytest.mark.parametrize("timeout", [0, -1, 4000])
def test_remote_evaluator_checks_its_timeout(timeout):
    with pytest.raises(ValueError, match="timeout must be within"):
        RemoteEvaluator(InProcessBus(), timeout=timeout)


async def test_what_cannot_be_sent_is_refused_before_sending():
    with pytest.raises(TypeError, match="cannot send a list"):
        await RemoteEvaluator(InProcessBus(), timeout=1).evaluate([1, 2])  # type: ignore[arg-type]
