"""LLM answers: parsing, environment checks, translation to tasks and triggers, sentences."""

from __future__ import annotations

import json

import pytest

from txrobot.llm import (
    Environment,
    NotJSON,
    OutOfRange,
    SchemaViolation,
    UnknownLocation,
    check_response,
    describe,
    parse_response,
    translate,
)
from txrobot.services.parameters import DEFAULT_LOCATIONS
from txrobot.shared.models import TransactionState

from conftest import eventually

ENV = Environment.of(DEFAULT_LOCATIONS)


def direct(*instructions):
    return {"Direct": {"instructions": list(instructions)}}


def on(event, *instructions):
    return {"EventBased": {"event": event, "instructions": list(instructions)}}


def answer(*entries) -> str:
    return json.dumps(list(entries))


@pytest.mark.parametrize(
    ("text", "error", "match"),
    [
        pytest.param("Sure! Here you go: []", NotJSON, "not JSON", id="prose"),
        pytest.param(
            '```json\n[{"Direct": {"instructions": ["StartingEmergencyStop"]}}]\n```',
            NotJSON,
            "fence",
            id="markdown-fence",
        ),
        pytest.param(
            '[{"Direct": {"instructions": ["StartingEmergencyStop"', NotJSON, "not JSON", id="truncated"
        ),
        pytest.param(
            answer(direct("StartingEmergencyStop")) + " Done.", NotJSON, "Extra data", id="extra-text"
        ),
        pytest.param("[]", SchemaViolation, "at least 1", id="empty"),
        pytest.param(
            answer(direct({"LoomoDances": 3})), SchemaViolation, "vocabulary", id="unknown-instruction"
        ),
        pytest.param(
            answer(on("Earthquake", "StartingEmergencyStop")), SchemaViolation, "event", id="unknown-event"
        ),
    ],
)
def test_invalid_answers_are_rejected_with_a_reason(text, error, match):
    with pytest.raises(error, match=match):
        parse_response(text)


@pytest.mark.parametrize(
    ("instruction", "error", "match"),
    [
        pytest.param(
            {"LoomoDrivesTo": {"NamedLocation": "garage"}}, UnknownLocation, "garage", id="unknown-location"
        ),
        pytest.param(
            {"LoomoSetsHeadRotationPitchYaw": {"pitch": 200, "yaw": 0}}, OutOfRange, "pitch", id="pitch"
        ),
        pytest.param(
            {"LoomoSetsHeadRotationPitchYaw": {"pitch": 0, "yaw": -170}}, OutOfRange, "yaw", id="yaw"
        ),
        pytest.param({"LoomoRotates": 100_000}, OutOfRange, "rotation", id="rotation"),
        pytest.param(
            {"LoomoDrivesTo": {"GlobalCoordinateInCm": {"x": 10**7, "y": 0}}}, OutOfRange, "x", id="far"
        ),
        pytest.param({"LoomoSpeaks": "la " * 300}, OutOfRange, "speech", id="long-speech"),
    ],
)
def test_answers_that_cannot_run_here_are_rejected(instruction, error, match):
    response = parse_response(answer(direct(instruction)))
    with pytest.raises(error, match=match):
        check_response(response, ENV)


@pytest.mark.parametrize(
    ("instruction", "kind", "parameters"),
    [
        pytest.param(
            {"LoomoDrivesTo": {"NamedLocation": "kitchen"}}, "LoomoDrive", {"location": "kitchen"}, id="named"
        ),
        pytest.param(
            {"LoomoDrivesTo": {"LocalCoordinateInCm": {"x": 100, "y": 0}}},
            "LoomoDrive",
            {"x_cm": 100, "y_cm": 0, "frame": "local"},
            id="local",
        ),
        pytest.param(
            {"LoomoDrivesTo": {"GlobalCoordinateInCm": {"x": 5, "y": 6}}},
            "LoomoDrive",
            {"x_cm": 5, "y_cm": 6, "frame": "global"},
            id="global",
        ),
        pytest.param({"LoomoRotates": -90}, "LoomoRotate", {"degrees": -90}, id="rotate"),
        pytest.param(
            {"LoomoSetsHeadRotationPitchYaw": {"pitch": 10, "yaw": 20}},
            "LoomoRotateHead",
            {"pitch": 10, "yaw": 20},
            id="head",
        ),
        pytest.param({"LoomoSpeaks": "Hello"}, "LoomoTalk", {"text": "Hello"}, id="speak"),
        pytest.param(
            {"LoomoWaitsForUserResponse": "no"},
            "LoomoWaitForUserResponse",
            {"expected": "no", "timeout": 10.0},
            id="wait",
        ),
    ],
)
def test_each_instruction_maps_to_its_task_and_resource(plane, instruction, kind, parameters):
    translation = translate(parse_response(answer(direct(instruction))))
    tx = plane.transactions.validate(translation.transaction)
    task = tx.task_lists[0].tasks[0]
    assert (task.kind, task.parameters) == (kind, parameters)
    expected = {
        "LoomoDrive": "LoomoBase",
        "LoomoRotate": "LoomoBase",
        "LoomoRotateHead": "LoomoHead",
        "LoomoTalk": "LoomoVoice",
        "LoomoWaitForUserResponse": "LoomoDisplay",
    }[kind]
    assert task.resources == [expected]


async def test_direct_lists_become_parallel_task_lists_and_events_become_triggers(plane):
    response = parse_response(
        answer(
            direct({"LoomoDrivesTo": {"NamedLocation": "kitchen"}}, {"LoomoSpeaks": "Here"}),
            direct({"LoomoSetsHeadRotationPitchYaw": {"pitch": 10, "yaw": 0}}),
            on("PersonDetected", {"LoomoSpeaks": "Hi"}),
            on({"Topic": "doorbell"}, {"LoomoDrivesTo": {"NamedLocation": "hallway"}}),
            on("DangerousStateDetected", "StartingEmergencyStop", {"LoomoSpeaks": "Stopping"}),
        )
    )
    translation = translate(response, priority=7)
    assert not translation.emergency_stop
    assert [len(tl.tasks) for tl in translation.transaction.task_lists] == [2, 1]
    registered = [await plane.triggers.register(t) for t in translation.triggers]
    assert [(t.event_type, t.filter) for t in registered] == [
        ("PersonDetected", {}),
        ("Topic", {"topic": "doorbell"}),
        ("DangerousStateDetected", {}),
    ]
    assert registered[2].transaction.task_lists[0].tasks[0].kind == "EmergencyStop"
    tx = await plane.transactions.register(translation.transaction)
    assert tx.priority == 7 and len(tx.task_lists) == 2


def test_an_emergency_stop_instruction_asks_for_an_emergency_stop():
    translation = translate(parse_response(answer(direct("StartingEmergencyStop"))))
    assert translation.emergency_stop and translation.transaction is None


async def test_a_translated_answer_runs_on_a_robot(plane, add_loomo):
    """Figure 4.3: drive a metre forward, and greet a person when one is seen."""
    link = await add_loomo("loomo-1")
    response = parse_response(
        answer(
            direct({"LoomoDrivesTo": {"LocalCoordinateInCm": {"x": 100, "y": 0}}}),
            on("PersonDetected", {"LoomoSpeaks": "Hello there"}),
        )
    )
    check_response(response, ENV)
    translation = translate(response)
    for trigger in translation.triggers:
        await plane.triggers.register(trigger)
    tx = await plane.transactions.register(translation.transaction)
    assert (await plane.transactions.wait(tx.id, timeout=3)).state is TransactionState.FINISHED
    assert round(link.node.x_cm) == 100
    await link.publish("PersonDetected", {})
    await eventually(lambda: "Hello there" in link.node.said)


@pytest.mark.parametrize(
    ("entries", "sentences"),
    [
        pytest.param(
            [on("PersonDetected", {"LoomoDrivesTo": {"NamedLocation": "kitchen"}})],
            ["If a person was detected: Loomo reaches the kitchen"],
            id="thesis-event",
        ),
        pytest.param(
            [
                direct(
                    {"LoomoDrivesTo": {"NamedLocation": "bedroom"}},
                    {"LoomoDrivesTo": {"NamedLocation": "kitchen"}},
                    {"LoomoWaitsForUserResponse": "yes"},
                )
            ],
            ["Loomo reaches the bedroom → Loomo reaches the kitchen → Loomo awaits a yes from the user"],
            id="thesis-chain",
        ),
        pytest.param(
            [
                direct({"LoomoRotates": -45}, {"LoomoSpeaks": "Hi"}),
                on({"Topic": "door"}, "StartingEmergencyStop"),
            ],
            [
                "Loomo turns 45° to the right → Loomo says “Hi”",
                "If the event “door” occurred: Loomo starts an emergency stop",
            ],
            id="rotate-speak-topic",
        ),
    ],
)
def test_sentences_read_like_the_thesis(entries, sentences):
    assert describe(parse_response(json.dumps(entries))) == sentences
