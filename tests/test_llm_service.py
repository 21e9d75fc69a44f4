"""The LLM service: request → choices → the user's pick → twin verdict → execution."""

from __future__ import annotations

import asyncio

import pytest
from _llm_fakes import BEDROOM, GARAGE, GREET_ON_PERSON, KITCHEN, GatedBackend, ScriptedBackend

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
    # a simulated drive: 10 s ran out on two busy cores
    ended = await plane.transactions.wait(execution.transaction, timeout=30)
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
    execution = await service.choose(record.id, 0)
    assert execution.verdict is not None and execution.verdict.passed, execution.verdict
    topics = []
    while len(topics) < 6:
        topics.append((await asyncio.wait_for(events.get(), 2)).type)
    assert topics == [
        "llm.request.received",
        "llm.choice.ready",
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


# -- greedy first (issue 17) ----------------------------------------------------------------------


async def _offered(service: LLMService, text: str):
    """A request whose greedy choice is on offer while its sampled answers are held back."""
    record = await service.submit(text)
    return await service.wait(record.id, timeout=5, first=True)


async def test_the_greedy_answer_is_generated_alone_then_the_sampled_ones_in_one_call(plane):
    backend = GatedBackend([KITCHEN, BEDROOM, KITCHEN])
    backend.gate.set()
    service = service_for(plane, backend)
    record = await service.request("drive to the kitchen")
    assert backend.rounds == [[0.0], [0.7, 0.7]]
    assert [c.temperatures for c in record.choices] == [[0.0, 0.7], [0.7]]


async def test_the_greedy_choice_is_offered_while_the_sampled_ones_are_generated(plane):
    events = plane.bus.subscribe(["llm.choice.ready", "llm.choices.ready"])
    backend = GatedBackend([KITCHEN, BEDROOM, KITCHEN])
    service = service_for(plane, backend)
    record = await _offered(service, "drive to the kitchen")
    assert record.state is RequestState.GENERATING and record.offering
    assert [c.sentences for c in record.choices] == [["Loomo reaches the kitchen"]]
    assert "more are being generated" in record.message
    first = await asyncio.wait_for(events.get(), 2)
    assert first.type == "llm.choice.ready" and first.payload["index"] == 0
    assert (
        first.payload["choice"]["json"]
        == service.get(record.id).choices[0].model_dump(mode="json", by_alias=True)["json"]
    )
    assert first.payload["state"] == "generating" and first.payload["attempt"] == 1
    backend.gate.set()
    done = await service.wait(record.id, timeout=5)
    assert done.state is RequestState.READY and len(done.choices) == 2
    joined = await asyncio.wait_for(events.get(), 2)
    assert (joined.type, joined.payload["index"]) == ("llm.choice.ready", 1)
    ready = await asyncio.wait_for(events.get(), 2)
    assert ready.type == "llm.choices.ready" and len(ready.payload["choices"]) == 2


async def test_a_sampled_answer_offers_the_first_choice_when_the_greedy_one_fails(plane):
    backend = GatedBackend([GARAGE, BEDROOM, BEDROOM])
    service = service_for(plane, backend)
    record = await _offered(service, "drive somewhere")
    assert record.state is RequestState.GENERATING and not record.choices  # nothing passed yet
    backend.gate.set()
    record = await service.wait(record.id, timeout=5)
    assert record.state is RequestState.READY
    assert [(c.index, c.temperatures) for c in record.choices] == [(0, [0.7, 0.7])]


async def test_picking_the_greedy_choice_early_runs_it_and_drops_the_rest(plane):
    backend = GatedBackend([STOP, KITCHEN, BEDROOM])
    service = service_for(plane, backend)
    record = await _offered(service, "stop")
    execution = await service.choose(record.id, 0)
    assert execution.executed and execution.emergency_stop
    backend.gate.set()
    await eventually(lambda: service.get(record.id).attempts[0].seconds is not None)
    record = service.get(record.id)
    assert record.state is RequestState.EXECUTED
    assert len(record.choices) == 1 and len(record.attempts[0].choices) == 1
    assert "picked before the rest were generated" in record.message


async def test_an_early_pick_of_a_choice_not_yet_offered_is_refused(plane):
    backend = GatedBackend([STOP, KITCHEN, BEDROOM])
    service = service_for(plane, backend)
    record = await _offered(service, "stop")
    with pytest.raises(NoSuchChoice, match="no choice 1"):
        await service.choose(record.id, 1)
    assert record.state is RequestState.GENERATING
    backend.gate.set()
    assert (await service.wait(record.id, timeout=5)).state is RequestState.READY


async def test_nothing_can_be_picked_before_a_choice_is_on_offer(plane):
    backend = GatedBackend(["nonsense", KITCHEN, KITCHEN])
    service = service_for(plane, backend)
    record = await _offered(service, "kitchen")
    with pytest.raises(InvalidTransition, match="is generating, cannot become evaluating"):
        await service.choose(record.id, 0)
    backend.gate.set()


async def test_a_failure_after_the_greedy_choice_keeps_what_was_offered(plane):
    class FailsSampling(ScriptedBackend):
        async def complete_many(self, requests, *, max_tokens=512, schema=None):
            if requests[0].temperature > 0:
                raise BackendError("the server went away", kind="connection")
            return await super().complete_many(requests, max_tokens=max_tokens, schema=schema)

    service = service_for(plane, FailsSampling([KITCHEN]))
    record = await service.request("kitchen")
    assert record.state is RequestState.READY and len(record.choices) == 1
    assert "the server went away" in (record.attempts[0].error or "")


async def test_all_answers_in_one_call_when_greedy_first_is_off(plane):
    from txrobot.llm.choices import ChoiceSettings

    backend = GatedBackend([KITCHEN, BEDROOM, KITCHEN])
    backend.gate.set()
    service = service_for(plane, backend, choices=ChoiceSettings(greedy_first=False))
    record = await service.request("kitchen")
    assert backend.rounds == [[0.0, 0.7, 0.7]] and len(record.choices) == 2


async def test_an_early_pick_and_what_was_offered_survive_a_restart(tmp_path):
    from txrobot.shared.store import SqliteStore
    from txrobot.system import ControlPlane

    from conftest import fast_config

    def plane_on(backend: Backend) -> ControlPlane:
        config = fast_config()
        config.twin = False
        plane = ControlPlane(config=config, store=SqliteStore(tmp_path / "txrobot.db"))
        plane.add_llm(backend)
        return plane

    async with plane_on(GatedBackend([STOP, KITCHEN, BEDROOM])) as plane:
        record = await _offered(plane.llm, "stop")
        execution = await plane.llm.choose(record.id, 0)  # committed before it answers
        assert execution.executed
    async with plane_on(ScriptedBackend([])) as plane:
        again = plane.llm.get(record.id)
        assert again.state is RequestState.EXECUTED and len(again.choices) == 1
        assert again.executions[0].emergency_stop == execution.emergency_stop
