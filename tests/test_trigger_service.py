"""Trigger service: matching, filters, substitution, modes, bad input, Python actions."""

from __future__ import annotations

import asyncio

import pytest

from txrobot.services.exceptions import (
    DuplicateId,
    InvalidArgument,
    InvalidTemplate,
    UnknownEventType,
    UnknownTaskKind,
    UnknownTrigger,
)
from txrobot.shared.models import TransactionState, TriggerMode

from conftest import eventually


def wait_tx(seconds: float = 0.0, **extra):
    return {
        "priority": 1,
        "task_lists": [{"tasks": [{"kind": "Wait", "parameters": {"seconds": seconds}}]}],
        **extra,
    }


def trigger(event_type: str = "PersonDetected", **extra):
    return {"event_type": event_type, "transaction": wait_tx(), **extra}


async def fired(plane, count: int):
    async def enough():
        return len(await plane.transactions.list()) >= count

    await eventually(enough)
    await asyncio.sleep(0.02)
    return await plane.transactions.list()


@pytest.mark.parametrize(
    ("body", "error", "match"),
    [
        pytest.param(trigger("Earthquake"), UnknownEventType, "Earthquake", id="unknown-event"),
        pytest.param(trigger("resource.**.x"), UnknownEventType, "last segment", id="bad-pattern"),
        pytest.param(trigger(filter={"a..b": 1}), InvalidTemplate, "path", id="bad-filter-path"),
        pytest.param(trigger(filter={"x": {"nested": 1}}), InvalidTemplate, "scalar", id="bad-filter-value"),
        pytest.param(trigger(mode="repeat", remaining=0), InvalidArgument, "remaining", id="repeat-zero"),
        pytest.param(
            {"event_type": "PersonDetected"}, InvalidArgument, "needs a transaction", id="no-transaction"
        ),
        pytest.param(
            trigger(transaction={"task_lists": [{"tasks": [{"kind": "Fly"}]}]}),
            UnknownTaskKind,
            "Fly",
            id="bad-tx",
        ),
        pytest.param(trigger(mode="sometimes"), InvalidArgument, "mode", id="bad-mode"),
        pytest.param(trigger(id="no spaces"), InvalidArgument, "trigger id", id="bad-id"),
    ],
)
async def test_bad_triggers_are_refused_and_nothing_is_registered(plane, body, error, match):
    with pytest.raises(error, match=match):
        await plane.triggers.register(body)
    assert await plane.triggers.list() == []


async def test_a_once_trigger_fires_once_and_is_removed(plane):
    registered = await plane.triggers.register(trigger())
    await plane.bus.publish("PersonDetected", {"person": "a"})
    await plane.bus.publish("PersonDetected", {"person": "b"})
    assert len(await fired(plane, 1)) == 1
    with pytest.raises(UnknownTrigger):
        await plane.triggers.get(registered.id)


async def test_a_repeating_trigger_fires_n_times(plane):
    await plane.triggers.register(trigger(mode="repeat", remaining=3))
    for _ in range(5):
        await plane.bus.publish("PersonDetected", {})
    assert len(await fired(plane, 3)) == 3
    assert await plane.triggers.list() == []


async def test_a_permanent_trigger_stays(plane):
    registered = await plane.triggers.register(trigger(mode="permanent"))
    for _ in range(4):
        await plane.bus.publish("PersonDetected", {})
    assert len(await fired(plane, 4)) == 4
    assert (await plane.triggers.get(registered.id)).fired == 4
    assert (await plane.triggers.get(registered.id)).mode is TriggerMode.PERMANENT


async def test_filters_match_values_and_lists_of_values(plane):
    await plane.triggers.register(
        trigger("Topic", mode="permanent", filter={"topic": ["door", "window"], "n": 1})
    )
    await plane.bus.publish("Topic", {"topic": "door", "n": 1})
    await plane.bus.publish("Topic", {"topic": "roof", "n": 1})
    await plane.bus.publish("Topic", {"topic": "window", "n": 2})
    await plane.bus.publish("Topic", {"topic": "window"})
    await plane.bus.publish("Topic", {"topic": "window", "n": 1})
    assert len(await fired(plane, 2)) == 2


async def test_event_values_are_substituted_into_task_parameters(plane):
    template = {
        "priority": 7,
        "task_lists": [
            {"tasks": [{"kind": "LoomoDrive", "parameters": {"x_cm": "$event.where.x", "y_cm": 5}}]}
        ],
    }
    await plane.triggers.register({"event_type": "PersonFall", "transaction": template})
    await plane.bus.publish("PersonFall", {"where": {"x": 420.0}})
    (registered,) = await fired(plane, 1)
    assert registered.priority == 7
    assert registered.task_lists[0].tasks[0].parameters == {"x_cm": 420.0, "y_cm": 5}


async def test_a_missing_event_value_fails_the_firing_and_keeps_the_trigger(plane):
    failures = plane.bus.subscribe("trigger.failed")
    template = {"task_lists": [{"tasks": [{"kind": "LoomoDrive", "parameters": {"x_cm": "$event.x"}}]}]}
    registered = await plane.triggers.register({"event_type": "PersonFall", "transaction": template})
    await plane.bus.publish("PersonFall", {"y": 1})
    event = await asyncio.wait_for(failures.get(), 2)
    assert "'x'" in event.payload["reason"]
    assert (await plane.triggers.get(registered.id)).fired == 0
    assert await plane.transactions.list() == []


async def test_wildcard_triggers_react_to_system_events(plane):
    await plane.triggers.register(
        {
            "event_type": "transaction.*",
            "filter": {"transaction.label": "first", "transaction.state": "finished"},
            "transaction": wait_tx(label="second"),
        }
    )
    await plane.transactions.register(wait_tx(label="first"))
    labels = [tx.label for tx in await fired(plane, 2)]
    assert labels == ["first", "second"]


async def test_skip_while_active_does_not_pile_up_transactions(plane):
    await plane.triggers.register(trigger(mode="permanent", skip_while_active=True, transaction=wait_tx(0.3)))
    for _ in range(5):
        await plane.bus.publish("PersonDetected", {})
    await asyncio.sleep(0.05)
    assert len(await plane.transactions.list()) == 1


async def test_a_python_action_may_return_a_transaction_or_nothing(plane):
    seen = []

    async def action(event):
        seen.append(event.payload["n"])
        return wait_tx() if event.payload["n"] % 2 else None

    await plane.triggers.register({"event_type": "Topic", "mode": "permanent"}, action=action)
    for n in range(4):
        await plane.bus.publish("Topic", {"n": n})
    await eventually(lambda: len(seen) == 4)
    assert len(await fired(plane, 2)) == 2


async def test_duplicate_trigger_ids_and_unknown_removals_are_errors(plane):
    await plane.triggers.register(trigger(id="greet"))
    with pytest.raises(DuplicateId):
        await plane.triggers.register(trigger(id="greet"))
    await plane.triggers.remove("greet")
    with pytest.raises(UnknownTrigger):
        await plane.triggers.remove("greet")


async def test_cyclic_behaviour_from_a_trigger_on_its_own_transaction(plane):
    """Periodic: a Wait task, re-registered whenever it finishes, three times."""
    await plane.triggers.register(
        {
            "event_type": "transaction.finished",
            "filter": {"transaction.label": "tick"},
            "mode": "repeat",
            "remaining": 3,
            "transaction": wait_tx(0.01, label="tick"),
        }
    )
    await plane.transactions.register(wait_tx(0.01, label="tick"))
    transactions = await fired(plane, 4)
    await asyncio.sleep(0.1)
    assert all(tx.state is TransactionState.FINISHED for tx in await plane.transactions.list())
    assert len(transactions) == 4
