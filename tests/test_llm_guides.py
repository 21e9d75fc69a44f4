"""The grammar guided generation gets: every evaluation answer must be writable under it."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from txrobot.llm.backends._guides import compact_regex, inline_refs
from txrobot.llm.evalset import load_evaluation_set
from txrobot.llm.runner import RunConfig, schema_for
from txrobot.llm.vocabulary import response_schema

ITEMS = load_evaluation_set()


@pytest.fixture(
    scope="module",
    params=[
        pytest.param(lambda: response_schema(bounded=True), id="bounded"),
        pytest.param(lambda: schema_for(RunConfig(output=Path("r.json"))), id="evaluation-runner"),
    ],
)
def guide(request) -> re.Pattern[str]:
    return re.compile(compact_regex(request.param()))


@pytest.mark.parametrize(
    "separators", [pytest.param((", ", ": "), id="spaced"), pytest.param((",", ":"), id="tight")]
)
def test_every_evaluation_label_matches_the_compact_guide(guide, separators):
    """Regression: outlines_core's regex made ``LocalCoordinateInCm`` and
    ``GlobalCoordinateInCm`` (definitions that refer to ``Coordinate``) empty
    objects, so guided runs could not write any of the 24 labels with a
    coordinate; and ``maxItems`` 8 ruled out the 12-step hexagon."""
    rejected = [
        item.id
        for item in ITEMS
        if not guide.fullmatch(json.dumps(item.to_json()["label"], ensure_ascii=False, separators=separators))
    ]
    assert rejected == []


def test_the_guide_still_refuses_what_the_vocabulary_refuses(guide):
    assert not guide.fullmatch('[{"Direct": {"instructions": [{"LoomoDrivesTo": {}}]}}]')
    assert not guide.fullmatch('[{"Direct": {"instructions": [{"LoomoFlies": 3}]}}]')
    assert not guide.fullmatch('[{"Direct": {"instructions": []}}]')


def test_the_evaluation_runner_guides_named_locations_to_the_map():
    named = schema_for(RunConfig(output=Path("r.json")))["$defs"]["NamedLocation"]["properties"][
        "NamedLocation"
    ]
    assert "kitchen" in named["enum"] and "T1" in named["enum"]


def test_inline_refs_replaces_nested_references():
    schema = {
        "$defs": {
            "A": {"type": "object", "properties": {"b": {"$ref": "#/$defs/B"}}},
            "B": {"type": "integer"},
        },
        "$ref": "#/$defs/A",
    }
    assert inline_refs(schema) == {"type": "object", "properties": {"b": {"type": "integer"}}}


@pytest.mark.parametrize(
    "schema",
    [
        pytest.param({"$ref": "#/$defs/Missing"}, id="missing"),
        pytest.param({"$defs": {"A": {"items": {"$ref": "#/$defs/A"}}}, "$ref": "#/$defs/A"}, id="recursive"),
    ],
)
def test_inline_refs_refuses_missing_and_recursive_references(schema):
    with pytest.raises(ValueError, match="cannot inline"):
        inline_refs(schema)
