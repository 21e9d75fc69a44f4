"""The phrase banks, the training data generator and the committed data file (thesis §5.2.2)."""

from __future__ import annotations

import hashlib
import json
import random
import re
from importlib.resources import files
from pathlib import Path

import pytest

from txrobot.llm.evalset import load_evaluation_set, named_locations
from txrobot.llm.sentences import describe
from txrobot.llm.training.dataset import (
    NEAR_DUPLICATE,
    TRAIN_FILE,
    check_no_eval_prompts,
    generate_dataset,
    near_duplicates,
    read_dataset,
    write_dataset,
)
from txrobot.llm.training.exceptions import DatasetError, NearDuplicate, PhraseBankError
from txrobot.llm.training.generator import GeneratorSettings, _fill
from txrobot.llm.training.phrasebank import load_phrase_bank
from txrobot.services.parameters import DEFAULT_LOCATIONS


def _instructions(label) -> list:
    return [i for entry in label.model_dump(mode="json") for i in next(iter(entry.values()))["instructions"]]


def _instruction_types(label) -> set[str]:
    types = set()
    for entry in label.model_dump(mode="json"):
        body = entry.get("Direct") or entry["EventBased"]
        types |= {i if isinstance(i, str) else next(iter(i)) for i in body["instructions"]}
        if "EventBased" in entry:
            event = entry["EventBased"]["event"]
            types.add(event if isinstance(event, str) else "Topic")
    return types


def test_no_training_prompt_is_near_an_evaluation_prompt():
    prompts = [s.prompt for s in read_dataset()]
    eval_prompts = [item.prompt for item in load_evaluation_set()]
    matches = near_duplicates(prompts, eval_prompts, threshold=NEAR_DUPLICATE)
    closest = near_duplicates(prompts, eval_prompts, threshold=70.0)[:5]
    print("closest pairs:", *(f"{m.similarity}: {m.prompt!r} ~ {m.eval_prompt!r}" for m in closest), sep="\n")
    assert not matches, f"near-duplicates of evaluation prompts: {matches[:5]}"


def test_committed_data_is_what_its_seed_generates():
    meta = json.loads(TRAIN_FILE.with_name("train.meta.json").read_text())
    regenerated = generate_dataset(meta["count"], meta["seed"], edition=meta["edition"])
    assert [s.to_json() for s in regenerated] == [s.to_json() for s in read_dataset()]


#: (seed, edition) of the data of epochs 3-5 of the default adapter (1 and 2: the committed file).
EPOCH_DATA = ((2027, 1), (2028, 1), (2029, 2))
HELD_OUT_FILE = files("txrobot.llm.evalset") / "heldout_basic.jsonl"


@pytest.mark.parametrize(
    "seed, edition, sha256",
    [
        pytest.param(
            2027, 1, "7e4680fe93085969448b60d4e4cd0fba7778c8d67285f11b3d9a7ababa5a2ffd", id="epoch-3"
        ),
        pytest.param(
            2028, 1, "2d0d792091511c269670d0f4559317e24c4f9cc0004d074ac98133c3ececb299", id="epoch-4"
        ),
        pytest.param(
            2029, 2, "aed2cdb27ea0c47e0261e4f5bee9e3fcb2187f9b63d6563e6820b65596264fce", id="epoch-5"
        ),
    ],
)
def test_the_data_of_each_later_epoch_regenerates_from_its_seed_and_edition(
    tmp_path: Path, seed: int, edition: int, sha256: str
):
    # the adapter READMEs give these commands; a change to a bank edition must not change their data
    path = tmp_path / "train.jsonl"
    write_dataset(generate_dataset(700, seed, edition=edition), path, {"seed": seed})
    assert hashlib.sha256(path.read_bytes()).hexdigest() == sha256


def test_committed_data_has_700_distinct_prompts_whose_human_text_matches_the_label():
    samples = read_dataset()
    assert len(samples) == 700
    assert len({s.prompt for s in samples}) == 700
    assert all(list(s.human) == describe(s.label) for s in samples)


def test_data_covers_every_instruction_and_event():
    seen = set().union(*(_instruction_types(s.label) for s in read_dataset()))
    assert seen >= {
        "StartingEmergencyStop", "LoomoDrivesTo", "LoomoRotates", "LoomoSetsHeadRotationPitchYaw",
        "LoomoSpeaks", "LoomoWaitsForUserResponse",
        "PersonDetected", "DangerousStateDetected", "LoomoBadUserResponseReceived", "Topic",
    }  # fmt: skip


def test_phrase_bank_has_many_phrases_per_kind():
    bank = load_phrase_bank()
    assert len(bank.instructions) >= 20 and len(bank.events) == 4
    assert all(len(kind.phrases) >= 6 for kind in [*bank.instructions.values(), *bank.events.values()])


def test_same_seed_same_samples_other_seed_other_samples():
    first, again, other = generate_dataset(20, 7), generate_dataset(20, 7), generate_dataset(20, 8)
    assert [s.prompt for s in first] == [s.prompt for s in again]
    assert [s.prompt for s in first] != [s.prompt for s in other]


def test_an_evaluation_prompt_in_the_data_is_reported():
    item = load_evaluation_set()[0]
    samples = generate_dataset(3, 1)
    bad = [samples[0].__class__(item.prompt + " ", item.label, tuple(describe(item.label))), *samples]
    with pytest.raises(NearDuplicate, match="near evaluation prompts") as caught:
        check_no_eval_prompts(bad)
    assert caught.value.context["matches"][0].eval_prompt == item.prompt


@pytest.mark.parametrize(
    "content, message",
    [
        pytest.param("not json\n", "invalid sample", id="not-json"),
        pytest.param('{"prompt": "x", "label": []}\n', "invalid sample", id="empty-label"),
        pytest.param(
            '{"label": [{"Direct": {"instructions": ["StartingEmergencyStop"]}}]}\n',
            "invalid",
            id="no-prompt",
        ),
        pytest.param("\n", "holds no samples", id="empty"),
    ],
)
def test_bad_data_file_is_refused_with_its_line(tmp_path: Path, content: str, message: str):
    path = tmp_path / "train.jsonl"
    path.write_text(content)
    with pytest.raises(DatasetError, match=message):
        read_dataset(path)


def test_zero_samples_are_refused():
    with pytest.raises(DatasetError, match="count must be at least 1"):
        generate_dataset(0, 1)


def test_unknown_edition_is_refused():
    with pytest.raises(PhraseBankError, match="unknown phrase bank edition 7"):
        load_phrase_bank(7)
    with pytest.raises(DatasetError, match="unknown phrase bank edition"):
        generate_dataset(3, 1, edition=7)


def test_edition_2_adds_kinds_phrases_and_a_german_bank_to_edition_1():
    first, second = load_phrase_bank(1), load_phrase_bank(2)
    assert first.german is None and second.german is not None
    assert set(first.instructions) < set(second.instructions)
    assert {"ask_whether_yes", "turn_around_left", "drive_two_named"} <= set(second.instructions)
    assert set(first.events["topic"].phrases) < set(second.events["topic"].phrases)
    assert second.german.values["language"] == "de"
    assert second.german.values["distances_cm"] == first.values["distances_cm"]  # numbers inherited


def test_edition_2_samples_are_german_for_a_share_and_name_locations_in_english():
    samples = generate_dataset(300, 11, edition=2)
    german = [s for s in samples if re.search(r"\b(fahr|dreh|sag|frag|schau|wenn|und)\b", s.prompt)]
    assert 0.05 < len(german) / len(samples) < 0.25
    named = {
        i["LoomoDrivesTo"]["NamedLocation"]
        for s in german
        for i in _instructions(s.label)
        if isinstance(i, dict) and "NamedLocation" in i.get("LoomoDrivesTo", {})
    }
    assert named and named <= set(DEFAULT_LOCATIONS)
    check_no_eval_prompts(samples)


def test_an_indirect_question_is_spoken_as_a_direct_one():
    samples = [
        s
        for s in generate_dataset(400, 5, edition=2)
        if re.search(r"\bask\w* (me |them |the user )?(whether|if)\b", s.prompt)
    ]
    assert samples
    for sample in samples:
        spoken = [i["LoomoSpeaks"] for i in _instructions(sample.label) if "LoomoSpeaks" in i]
        assert any(text.endswith("?") and text[0].isupper() for text in spoken), sample.prompt


def test_two_named_locations_in_one_phrase_are_different_places():
    kind = load_phrase_bank(2).instructions["drive_two_named"]
    bank, rng = load_phrase_bank(2), random.Random(3)
    for _ in range(50):
        text, label = _fill(kind, bank, rng)
        first, second = (i["LoomoDrivesTo"]["NamedLocation"] for i in label)
        assert first != second and first in text and second in text
        assert "the T" not in text


def test_held_out_basic_prompts_are_near_no_training_or_evaluation_prompt():
    # the held-out set measures generalisation blind: written apart from the banks, after epoch 5
    held_out = load_evaluation_set(HELD_OUT_FILE)
    assert len(held_out) == 25 and {i.subcategory for i in held_out} == {"Basic Evaluation"}
    assert {n for i in held_out for n in named_locations(i.label)} <= set(DEFAULT_LOCATIONS)
    trained = [s.prompt for s in read_dataset()] + [
        s.prompt for seed, edition in EPOCH_DATA for s in generate_dataset(700, seed, edition=edition)
    ]
    prompts = [i.prompt for i in held_out]
    assert not near_duplicates(trained, prompts), near_duplicates(trained, prompts)[:3]
    assert not near_duplicates(prompts, [i.prompt for i in load_evaluation_set()])


@pytest.mark.parametrize(
    "field, value",
    [
        pytest.param("length_decay", 0.0, id="zero-decay"),
        pytest.param("german_share", 1.5, id="share-above-one"),
        pytest.param("max_event_actions", 0, id="no-actions"),
    ],
)
def test_out_of_range_generator_settings_are_refused(field: str, value: float):
    with pytest.raises(ValueError, match=f"GeneratorSettings.{field} is out of range"):
        GeneratorSettings(**{field: value})
