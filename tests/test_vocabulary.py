"""The LLM vocabulary: every form parses, round-trips, and bad shapes are refused."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from txrobot.llm.vocabulary import Response, response_schema

EVERYTHING = [
    {
        "Direct": {
            "instructions": [
                "StartingEmergencyStop",
                {"LoomoDrivesTo": {"LocalCoordinateInCm": {"x": 100, "y": -20}}},
                {"LoomoDrivesTo": {"GlobalCoordinateInCm": {"x": 700, "y": 300}}},
                {"LoomoDrivesTo": {"NamedLocation": "kitchen"}},
                {"LoomoRotates": -90},
                {"LoomoSetsHeadRotationPitchYaw": {"pitch": 10, "yaw": -30}},
                {"LoomoSpeaks": "Hello"},
                {"LoomoWaitsForUserResponse": "no"},
            ]
        }
    },
    {"EventBased": {"event": "PersonDetected", "instructions": [{"LoomoSpeaks": "Hi"}]}},
    {"EventBased": {"event": "DangerousStateDetected", "instructions": ["StartingEmergencyStop"]}},
    {"EventBased": {"event": "LoomoBadUserResponseReceived", "instructions": [{"LoomoSpeaks": "Help"}]}},
    {"EventBased": {"event": {"Topic": "doorbell"}, "instructions": [{"LoomoRotates": 180}]}},
]


def test_every_instruction_and_event_round_trips():
    response = Response.model_validate(EVERYTHING)
    assert json.loads(response.model_dump_json()) == EVERYTHING
    assert len(response.entries) == 5


def direct(*instructions):
    return [{"Direct": {"instructions": list(instructions)}}]


@pytest.mark.parametrize(
    "bad",
    [
        pytest.param([], id="empty-response"),
        pytest.param(direct(), id="empty-instructions"),
        pytest.param(direct("Dance"), id="unknown-instruction"),
        pytest.param(
            [{"EventBased": {"event": "Earthquake", "instructions": ["StartingEmergencyStop"]}}], id="event"
        ),
        pytest.param(direct({"LoomoRotates": "left"}), id="wrong-type"),
        pytest.param(direct({"LoomoWaitsForUserResponse": "maybe"}), id="bad-answer"),
        pytest.param(direct({"LoomoSpeaks": "hi", "LoomoRotates": 1}), id="two-keys"),
        pytest.param(direct({"LoomoDrivesTo": {"NamedLocation": ""}}), id="empty-name"),
        pytest.param({"Direct": {"instructions": ["StartingEmergencyStop"]}}, id="not-a-list"),
    ],
)
def test_bad_shapes_are_refused(bad):
    with pytest.raises(ValidationError):
        Response.model_validate(bad)


def test_the_schema_demands_non_empty_lists_and_validates_the_example():
    schema = response_schema()
    assert schema["minItems"] == 1
    assert schema["$defs"]["DirectBody"]["properties"]["instructions"]["minItems"] == 1
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.validate(EVERYTHING, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate([], schema)


def _wait(expected: str) -> list:
    return [{"Direct": {"instructions": [{"LoomoWaitsForUserResponse": expected}]}}]


@pytest.mark.parametrize(
    ("written", "read"),
    [
        pytest.param("Yes", "yes", id="thesis-capitalised"),
        pytest.param("NO", "no", id="upper-case"),
        pytest.param(" yes ", "yes", id="blanks"),
        pytest.param("no", "no", id="canonical"),
    ],
)
def test_a_yes_or_no_in_any_case_is_read_as_yes_or_no(written, read):
    """Regression: {"LoomoWaitsForUserResponse": "Yes"} was refused though the thesis' labels write it."""
    response = Response.model_validate(_wait(written))
    assert response.model_dump(mode="json") == _wait(read)


@pytest.mark.parametrize("written", [pytest.param(v, id=v) for v in ("maybe", "y", "yes!", "oui", "")])
def test_an_answer_other_than_yes_or_no_is_still_refused(written):
    with pytest.raises(ValidationError, match="'yes' or 'no'"):
        Response.model_validate(_wait(written))


def test_the_guide_still_writes_only_the_canonical_yes_and_no():
    schema = json.dumps(response_schema())
    assert '"yes"' in schema and '"Yes"' not in schema
