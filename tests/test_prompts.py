"""System prompts: both variants name the whole vocabulary, the map and the generated schema."""

from __future__ import annotations

import json

import pytest

from txrobot.llm import PROMPTS, response_schema, system_prompt
from txrobot.services.parameters import DEFAULT_LOCATIONS

WORDS = [
    "DangerousStateDetected",
    "LoomoBadUserResponseReceived",
    "PersonDetected",
    "Topic",
    "StartingEmergencyStop",
    "LocalCoordinateInCm",
    "GlobalCoordinateInCm",
    "NamedLocation",
    "LoomoRotates",
    "LoomoSetsHeadRotationPitchYaw",
    "LoomoSpeaks",
    "LoomoWaitsForUserResponse",
    "Direct",
    "EventBased",
]


@pytest.mark.parametrize("name", PROMPTS)
def test_a_prompt_names_the_vocabulary_the_map_and_carries_the_schema(name):
    prompt = system_prompt(name, locations=DEFAULT_LOCATIONS)
    for word in WORDS:
        assert word in prompt, word
    assert '"kitchen"' in prompt and '"T3"' in prompt and "{locations}" not in prompt
    schema_line = prompt.split("JSON schema of the response:\n")[1].splitlines()[0]
    assert json.loads(schema_line) == response_schema()
    assert prompt.rstrip().endswith("around the response.")


def test_an_unknown_prompt_is_refused():
    with pytest.raises(ValueError, match="unknown prompt"):
        system_prompt("poetry")
