"""The LLM service: request → choices → the user's pick → twin verdict → execution."""

from __future__ import annotations

import asyncio

import pytest
from _llm_fakes import BEDROOM, GARAGE, GREET_ON_PERSON, KITCHEN, ScriptedBackend

from txrobot.llm import BackendError
from txrobot.llm.backends import Backend
from txrobot.services.exceptions import InvalidArgument
from txrobot.services.llm import (
    Busy,
    InvalidTransition,
    LLMService,
    LLMServiceConfig,
    NoSuchChoice,
    RequestState,
    UnknownRequest,
)
from txrobot.shared.models import TransactionState

from conftest import eventually

WALL = '[{"Direct":{"instructions":[{"LoomoDrivesTo":{"GlobalCoordinateInCm":{"x":-5000,"y":-5000}}}]}}]'
STOP = '[{"Direct":{"instructions":["StartingEmergencyStop"]}}]'


def service_for(plane, backend: Backend, **config) -> LLMService:
    return plane.add_llm(backend, LLMServiceConfig(**config))


async def test_request_offers_distinct_valid_choices(plane):
    service = service_for(plane, ScriptedBackend([KITCHEN, KITCHEN, GARAGE]))
    record = await service.request("drive to the kitchen")
    assert record.state is RequestState.READY
    assert [c.sentences for c in record.choices] == [["Loomo reaches the kitchen"]]
    assert record.choices[0].temperatures == [0.0, 0.7]
    assert [r.kind for r in record.rejected] == ["UnknownLocation"]


async def test_chosen_plan_passes_the_twin_and_runs(plane, add_loomo):
    await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0)
    await eventually(lambda: "loomo-1" in plane.world.poses)
    service = service_for(plane, ScriptedBackend([KITCHEN], cycle=True))
    record = await service.request("drive to the kitchen")
    execution = await service.choose(record.id, 0)
    assert execution.executed and execution.verdict.passed is True
    assert record.state is RequestState.EXECUTED
    tx = await plane.transactions.get(execution.transaction)
    assert tx.label == record.id and tx.attributes == {"distance": ""}
    ended = await plane.transactions.wait(execution.transaction, timeout=10)
    assert ended.state is TransactionState.FINISHED


async def test_plan_the_twin_rejects_does_not_run_and_the_user_may_pick_again(plane, add_loomo):
    await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0)
    await eventually(lambda: "loomo-1" in plane.world.poses)
    service = service_for(plane, ScriptedBackend([WALL, BEDROOM, BEDROOM]))
    record = await service.request("drive far away")
    rejected = await service.choose(record.id, 0)
    assert not rejected.executed and rejected.verdict.passed is False
    assert rejected.transaction is None and await plane.transactions.list() == []
    assert record.state is RequestState.READY
    accepted = await service.choose(record.id, 1)
    assert accepted.executed and [e.choice for e in record.executions] == [0, 1]


async def test_event_based_entries_become_triggers(plane, add_loomo):
    await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0)
    await eventually(lambda: "loomo-1" in plane.world.poses)
    service = service_for(plane, ScriptedBackend([GREET_ON_PERSON], cycle=True), trigger_mode="repeat")
    record = await service.request("go to the kitchen and greet people")
    execution = await service.choose(record.id, 0)
    assert execution.executed and len(execution.triggers) == 1
    trigger = await plane.triggers.get(execution.triggers[0])
    assert trigger.event_type == "PersonDetected" and trigger.mode.value == "repeat"


async def test_emergency_stop_alone_needs_no_twin(plane):
    service = service_for(plane, ScriptedBackend([STOP], cycle=True))
    record = await service.request("stop!")
    execution = await service.choose(record.id, 0)
    assert execution.executed and execution.emergency_stop and execution.verdict is None


async def test_each_step_is_an_event_on_the_bus(plane, add_loomo):
    await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0)
    await eventually(lambda: "loomo-1" in plane.world.poses)
    events = plane.bus.subscribe("llm.**")
    service = service_for(plane, ScriptedBackend([KITCHEN], cycle=True))
    record = await service.request("drive to the kitchen")
    await service.choose(record.id, 0)
    topics = []
    while len(topics) < 5:
        topics.append((await asyncio.wait_for(events.get(), 2)).type)
    assert topics == [
        "llm.request.received",
        "llm.choices.ready",
        "llm.choice.selected",
        "llm.verdict",
        "llm.executed",
    ]


async def test_no_valid_answer_leaves_nothing_to_choose(plane):
    service = service_for(plane, ScriptedBackend(["nonsense"], cycle=True))
    record = await service.request("do something")
    assert record.state is RequestState.NO_CHOICES and "no usable answer" in record.message
    with pytest.raises(InvalidTransition, match=r"choose: request .* is no_choices"):
        await service.choose(record.id, 0)


async def test_choosing_twice_is_refused(plane):
    service = service_for(plane, ScriptedBackend([STOP], cycle=True))
    record = await service.request("stop")
    await service.choose(record.id, 0)
    with pytest.raises(InvalidTransition, match="is executed"):
        await service.choose(record.id, 0)


async def test_unknown_choice_and_request_are_refused(plane):
    service = service_for(plane, ScriptedBackend([KITCHEN], cycle=True))
    record = await service.request("kitchen")
    with pytest.raises(NoSuchChoice, match="no choice 5"):
        await service.choose(record.id, 5)
    with pytest.raises(UnknownRequest, match="no request 'request-99'"):
        await service.choose("request-99", 0)
    assert record.state is RequestState.READY


@pytest.mark.parametrize(
    "text",
    [pytest.param("", id="empty"), pytest.param("   ", id="blank"), pytest.param("x" * 2001, id="too-long")],
)
async def test_bad_request_text_is_refused_and_nothing_is_kept(plane, text):
    service = service_for(plane, ScriptedBackend([]))
    with pytest.raises(InvalidArgument, match="request text"):
        await service.submit(text)
    assert service.list() == []


async def test_too_many_pending_requests_are_refused(plane):
    service = service_for(plane, ScriptedBackend([KITCHEN], cycle=True, delay=0.2), max_pending=1)
    await service.submit("first")
    with pytest.raises(Busy, match="generating"):
        await service.submit("second")
    await service.stop()


class FailingBackend(Backend):
    async def complete(self, messages, *, temperature=0.0, max_tokens=512, schema=None):
        raise BackendError("connection refused", kind="connection")


async def test_backend_failure_is_reported_and_registers_nothing(plane):
    service = service_for(plane, FailingBackend())
    record = await service.request("kitchen")
    assert record.state is RequestState.FAILED and "connection refused" in record.message
    assert await plane.transactions.list() == []


async def test_failed_registration_rolls_back_what_was_registered(plane, add_loomo, monkeypatch):
    await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0)
    await eventually(lambda: "loomo-1" in plane.world.poses)
    service = service_for(plane, ScriptedBackend([GREET_ON_PERSON], cycle=True))
    record = await service.request("greet")

    async def refuse(data, action=None):
        raise InvalidArgument("trigger store is full", field="trigger")

    monkeypatch.setattr(plane.triggers, "register", refuse)
    with pytest.raises(InvalidArgument, match="full"):
        await service.choose(record.id, 0)
    remaining = [tx for tx in await plane.transactions.list() if tx.state is TransactionState.QUEUED]
    assert remaining == [] and record.state is RequestState.READY


async def test_oldest_requests_are_forgotten_beyond_the_history(plane):
    service = service_for(plane, ScriptedBackend([STOP], cycle=True), history=2)
    first = await service.request("a")
    await service.request("b")
    await service.request("c")
    with pytest.raises(UnknownRequest):
        service.get(first.id)
    assert [r.text for r in service.list()] == ["c", "b"]
