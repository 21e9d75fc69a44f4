"""System prompts: every variant names the whole vocabulary and the map; the thesis' two carry the
generated schema, the compact one does not; an adapter's prompt comes from its training log."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from txrobot.llm import PROMPTS, FewShotExample, response_schema, system_prompt
from txrobot.llm.backends import adapter_prompt, default_adapter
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
def test_a_prompt_names_the_vocabulary_and_the_map(name):
    prompt = system_prompt(name, locations=DEFAULT_LOCATIONS)
    for word in WORDS:
        assert word in prompt, word
    assert '"kitchen"' in prompt and '"T3"' in prompt and "{locations}" not in prompt


@pytest.mark.parametrize("name", ["default", "markdown"])
def test_the_thesis_prompts_carry_the_schema_and_the_closing_instruction(name):
    prompt = system_prompt(name, locations=DEFAULT_LOCATIONS)
    schema_line = prompt.split("JSON schema of the response:\n")[1].splitlines()[0]
    assert json.loads(schema_line) == response_schema()
    assert prompt.rstrip().endswith("around the response.")


def test_an_unknown_prompt_is_refused():
    with pytest.raises(ValueError, match="unknown prompt"):
        system_prompt("poetry")


def test_few_shot_examples_go_at_the_end_of_the_system_prompt():
    example = FewShotExample(
        "Go to the kitchen", '[{"Direct":{"instructions":[{"LoomoDrivesTo":{"NamedLocation":"kitchen"}}]}}]'
    )
    plain = system_prompt("default", locations=["kitchen"])
    shot = system_prompt("default", locations=["kitchen"], examples=[example])
    assert shot.startswith(plain)
    assert shot[len(plain) :] == f"\nExamples:\n\nRequest: {example.request}\nResponse: {example.response}\n"


def test_the_compact_prompt_leaves_the_schema_out_and_is_a_fraction_of_the_default():
    compact = system_prompt("compact", locations=DEFAULT_LOCATIONS)
    assert "JSON schema" not in compact and "$defs" not in compact
    assert len(compact) * 4 < len(system_prompt("default", locations=DEFAULT_LOCATIONS))


def test_compact_examples_go_at_the_end_too():
    example = FewShotExample("Stop", '[{"Direct":{"instructions":["StartingEmergencyStop"]}}]')
    plain = system_prompt("compact", locations=["kitchen"])
    assert system_prompt("compact", locations=["kitchen"], examples=[example]).startswith(plain)


def _adapter(tmp_path, log) -> Path:
    folder = tmp_path / "adapter"
    folder.mkdir()
    if log is not None:
        (folder / "training_log.json").write_text(log, encoding="utf-8")
    return folder


@pytest.mark.parametrize(
    ("log", "expected"),
    [
        pytest.param('{"config": {"prompt": "compact"}}', "compact", id="trained-compact"),
        pytest.param('{"config": {"prompt": "markdown"}}', "markdown", id="trained-markdown"),
        pytest.param('{"config": {}}', "default", id="log-without-prompt"),
        pytest.param(None, "default", id="no-log"),
    ],
)
def test_an_adapter_names_the_prompt_it_was_trained_with(tmp_path, log, expected):
    assert adapter_prompt(_adapter(tmp_path, log)) == expected


def test_no_adapter_means_the_default_prompt():
    assert adapter_prompt(None) == "default"


@pytest.mark.parametrize(
    ("log", "message"),
    [
        pytest.param('{"config": {"prompt": "poetry"}}', "unknown prompt 'poetry'", id="unknown-prompt"),
        pytest.param("{not json", "cannot read the training log", id="broken-log"),
    ],
)
def test_a_bad_training_log_is_a_clear_error(tmp_path, log, message):
    with pytest.raises(ValueError, match=message):
        adapter_prompt(_adapter(tmp_path, log))


def test_the_committed_adapter_names_a_known_prompt():
    assert adapter_prompt(default_adapter()) in PROMPTS
