"""The phrase banks, the training data generator and the committed data file (thesis §5.2.2)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import random
import re
from importlib.resources import files
from pathlib import Path

import pytest

from txrobot.llm.evalset import load_evaluation_set, named_locations
from txrobot.llm.sentences import describe
from txrobot.llm.training import phrasebank
from txrobot.llm.training._patterns import COMPUTE
from txrobot.llm.training.dataset import (
    HELD_OUT_SETS,
    NEAR_DUPLICATE,
    TRAIN_FILE,
    check_no_eval_prompts,
    generate_dataset,
    near_duplicates,
    read_dataset,
    write_dataset,
)
from txrobot.llm.training.exceptions import DatasetError, NearDuplicate, PhraseBankError
from txrobot.llm.training.generator import (
    EDITION_SETTINGS,
    GeneratorSettings,
    _Draws,
    _fill,
    _values,
    draw_sample,
)
from txrobot.llm.training.phrasebank import LATEST_EDITION, load_phrase_bank
from txrobot.llm.vocabulary import Response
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
        pytest.param(  # the compact-prompt adapter's epochs (llm/training/adapters/smollm2-135m-r8-compact)
            2031, 2, "08ec1bc537211b1f8c8699c62d7d9f0c1466ce2b5ecd1713ca87aca43640fa16", id="compact-epoch"
        ),
        pytest.param(
            2033, 2, "b3f12d2e1d70f21e1eda6f0926bc2d7a2dee8dc3cf9ef024dffc32f7ff8f613f", id="compact-epoch-2"
        ),
        pytest.param(  # the data edition 3 was handed over with (issue 19)
            3001,
            3,
            "076adf7a5602ee73e57c8eac9c10d50c50e4b0cbe7f4847f8d01611fe0971aca",
            id="edition-3-seed-3001",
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


@pytest.mark.parametrize(
    "parts, sha256",
    [
        pytest.param(
            ((525, 2035, 2, 525), (175, 3003, 3, 175)),
            "770573ad8933356fb6775bc59366e92745e8c926c3d9f92b8ff321f889951d8c",
            id="gemma-epoch-3",
        ),
        pytest.param(
            ((350, 1041, 1, 350), (175, 2041, 2, 175), (175, 3041, 3, 175)),
            "3e6b561dff048d26daf96d6413dfe233e537c73856fa93562d1888ad076f6c0d",
            id="gemma-epoch-4",
        ),
        pytest.param(
            ((350, 1051, 1, 350), (350, 2051, 2, 175), (350, 3051, 3, 175)),
            "1c3a5dbdfd07b6869d0488719986d0ec38ad140d2ceaaac98b5a4a5d52226f1a",
            id="gemma-epoch-5",
        ),
    ],
)
def test_the_mixed_data_of_the_gemma_adapter_regenerates(tmp_path: Path, parts, sha256: str):
    # llm/training/adapters/gemma3-270m-r8-5ep/README.md: each part drawn with `txrobot train data`,
    # the first `kept` lines of each joined with cat/head in that order (the trainer shuffles)
    joined = b""
    for count, seed, edition, kept in parts:
        path = tmp_path / f"{seed}.jsonl"
        write_dataset(generate_dataset(count, seed, edition=edition), path, {"seed": seed})
        joined += b"".join(path.read_bytes().splitlines(keepends=True)[:kept])
    assert hashlib.sha256(joined).hexdigest() == sha256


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


# --- edition 3: the weak kinds of request (issue 19) -------------------------------------------------


class _NumberedDraws:
    """A fake of ``_patterns.Draws``: atoms are "say 'one'", "say 'two'", ... in the order they are drawn."""

    def __init__(self, seed: int) -> None:
        self.rng, self.bank, self.drawn = random.Random(seed), load_phrase_bank(3), 0

    def atom(self, names):
        self.drawn += 1
        word = ("one", "two", "three", "four", "five", "six")[self.drawn - 1]
        return f"say '{word}'", [{"LoomoSpeaks": word}]

    def values(self):
        return _values(self.bank, self.rng)

    def distance(self, cm):
        return f"{cm} cm"

    def event(self, actions):
        return f"when someone comes in, {actions}", "PersonDetected"


def _pattern(name: str, phrase: str, seed: int = 1, draws=None):
    """``phrase`` of pattern ``name`` filled by ``draws`` (default: the generator's own), and its label."""
    bank = load_phrase_bank(3)
    pattern = bank.patterns[name]
    assert phrase in pattern.phrases, phrase
    text, entries = COMPUTE[pattern.compute](pattern, draws or _Draws(random.Random(seed), bank), phrase)
    return text, Response.model_validate(entries)


def _spoken(label) -> list[str]:
    return [i["LoomoSpeaks"] for i in _instructions(label) if isinstance(i, dict) and "LoomoSpeaks" in i]


def test_edition_3_is_the_latest_and_adds_kinds_atoms_patterns_and_german_kinds():
    second, third = load_phrase_bank(2), load_phrase_bank(3)
    assert LATEST_EDITION == 3 and third.german is not None
    assert set(second.instructions) < set(third.instructions) and not second.patterns
    assert {"nod", "shake_head", "turn_around", "welcome", "there_and_back"} <= set(third.instructions)
    assert {"repeat", "sequence", "parallel", "two_responses", "sort_words_alpha"} <= set(third.patterns)
    # every edition-1 kind in German
    assert set(load_phrase_bank(1).instructions) <= set(third.german.instructions)
    assert set(second.german.instructions) < set(third.german.instructions)


@pytest.mark.parametrize("seed", [pytest.param(seed, id=f"seed-{seed}") for seed in range(5)])
def test_say_something_n_times_says_it_n_times(seed: int):
    bank = load_phrase_bank(3)
    bank = dataclasses.replace(bank, atoms={"speak": bank.atoms["speak"]})
    pattern = dataclasses.replace(bank.patterns["repeat"], options={})  # any atom: the one left
    text, entries = COMPUTE["repeat"](pattern, _Draws(random.Random(seed), bank), "{a} {times}")
    label = Response.model_validate(entries)
    times = next(int(n) for n, words in bank.values["times"].items() for w in words if text.endswith(" " + w))
    spoken = _spoken(label)
    assert len(spoken) == times >= 2 and len(set(spoken)) == 1 and f"'{spoken[0]}'" in text, text


@pytest.mark.parametrize(
    "phrase, spoken",
    [
        pytest.param("{a}, then do it again", ["one", "one"], id="again"),
        pytest.param("{a}, then {b}, and then repeat both", ["one", "two", "one", "two"], id="repeat-both"),
    ],
)
def test_do_it_again_repeats_what_was_asked(phrase: str, spoken: list[str]):
    _, label = _pattern("again", phrase, draws=_NumberedDraws(1))
    assert _spoken(label) == spoken


@pytest.mark.parametrize(
    "phrase",
    [
        pytest.param("{b}, but {a} first", id="but-first"),
        pytest.param("{b}. Before that, {a}", id="before-that"),
        pytest.param("before you {b}, {a}", id="before-you"),
        pytest.param("{b} after you {a}", id="after-you"),
        pytest.param("{c}; prior to that, {b}; and prior to that, {a}", id="prior-to-that"),
        pytest.param("{c} last, {b} second and {a} first", id="last-second-first"),
    ],
)
def test_ordering_words_put_the_instructions_in_the_order_they_happen(phrase: str):
    text, label = _pattern("sequence", phrase, draws=_NumberedDraws(1))
    assert len(label.entries) == 1 and "Direct" in label.model_dump(mode="json")[0]
    assert _spoken(label) == ["one", "two", "three"][: len(_spoken(label))] and len(_spoken(label)) >= 2, text


@pytest.mark.parametrize(
    "name, phrase, branches",
    [
        pytest.param("parallel", "{a} while you {b}", 2, id="while"),
        pytest.param(
            "parallel", "three actions, all simultaneously: {a}, {b} and {c}", 3, id="three-at-once"
        ),
        pytest.param("two_responses", "Loomo A should {a}, Loomo B should {b}", 2, id="two-robots"),
    ],
)
def test_parallel_requests_and_two_responses_are_one_direct_entry_per_branch(name, phrase, branches):
    for seed in range(10):
        text, label = _pattern(name, phrase, seed)
        entries = label.model_dump(mode="json")
        assert len(entries) == branches and all("Direct" in e for e in entries), text


def test_turning_around_is_a_half_turn_and_spinning_once_fully_a_whole_one():
    bank, rng = load_phrase_bank(3), random.Random(0)
    for name, degrees in (("turn_around", 180), ("full_turn_left", 360), ("three_quarter_right", -270)):
        kind = bank.instructions[name]
        assert _fill(kind, bank, rng)[1] == [{"LoomoRotates": degrees}]
    assert "turn around" in bank.instructions["turn_around"].phrases
    assert "spin once fully" in bank.instructions["full_turn_left"].phrases


@pytest.mark.parametrize(
    "name, yaws, pitches",
    [
        pytest.param("nod", [0, 0], [-30, 30], id="nod"),
        pytest.param("shake_head", [45, -45], [0, 0], id="shake"),
        pytest.param("look_around", [90, -90, 0], [0, 0, 0], id="look-around"),
    ],
)
def test_head_gestures_are_head_instructions_never_speech(name, yaws, pitches):
    for bank in (load_phrase_bank(3), load_phrase_bank(3).german):
        if name not in bank.instructions:
            continue
        label = bank.instructions[name].label
        heads = [i["LoomoSetsHeadRotationPitchYaw"] for i in label]
        assert [h["yaw"] for h in heads] == yaws and [h["pitch"] for h in heads] == pitches


def test_nodding_twice_nods_twice_and_says_nothing():
    bank = load_phrase_bank(3)
    bank = dataclasses.replace(bank, atoms={"nod": bank.atoms["nod"]})
    for seed in range(5):
        pattern = dataclasses.replace(bank.patterns["repeat"], options={})
        text, entries = COMPUTE["repeat"](pattern, _Draws(random.Random(seed), bank), "{a} {times}")
        label = Response.model_validate(entries)
        pitches = [i["LoomoSetsHeadRotationPitchYaw"]["pitch"] for i in _instructions(label)]
        times = len(pitches) // 2
        assert pitches == [-30, 30] * times and times >= 2 and not _spoken(label), text


def test_greetings_keep_their_wording():
    bank, rng = load_phrase_bank(3), random.Random(2)
    assert bank.instructions["welcome"].label == [{"LoomoSpeaks": "Welcome"}]
    for _ in range(20):
        text, label = _fill(bank.instructions["greet_with"], bank, rng)
        assert f"'{label[0]['LoomoSpeaks']}'" in text


@pytest.mark.parametrize(
    "name, reverse, by_length",
    [
        pytest.param("sort_words_alpha", False, False, id="alphabetical"),
        pytest.param("sort_words_reverse", True, False, id="reverse"),
        pytest.param("sort_words_length", False, True, id="by-length"),
        pytest.param("sort_words_length_desc", True, True, id="longest-first"),
    ],
)
def test_sorted_words_are_said_in_their_order(name: str, reverse: bool, by_length: bool):
    phrase = load_phrase_bank(3).patterns[name].phrases[0]
    for seed in range(10):
        text, label = _pattern(name, phrase, seed)
        pool = {w for group in load_phrase_bank(3).values["sort_words"] for w in group}
        words = [w for w in pool if re.search(rf"\b{w}\b", text)]
        key = len if by_length else str.casefold
        assert _spoken(label) == [", ".join(sorted(words, key=key, reverse=reverse))], text


def test_places_are_visited_in_alphabetical_order():
    for seed in range(10):
        text, label = _pattern("sort_places_alpha", "stop at {list}, ordering the stops alphabetically", seed)
        places = [i["LoomoDrivesTo"]["NamedLocation"] for i in _instructions(label)]
        assert places == sorted(places) and all(p in text for p in places), text


@pytest.mark.parametrize("name", ["polygon", "rectangle"])
def test_a_shape_is_drives_and_turns_that_close_it(name: str):
    for seed in range(10):
        pattern = load_phrase_bank(3).patterns[name]
        text, label = _pattern(name, pattern.phrases[seed % len(pattern.phrases)], seed)
        steps = _instructions(label)
        turns = [i["LoomoRotates"] for i in steps[1::2]]
        assert all("LoomoDrivesTo" in i for i in steps[::2]) and len(turns) == len(steps) // 2 >= 3
        assert abs(sum(turns)) == 360 and len(set(turns)) == 1, text
        assert (turns[0] > 0) == (" left" in text), text


def test_keywords_go_into_what_is_said():
    for seed in range(10):
        text, label = _pattern("keyword_colon", "say '{text}' with the prefix '{kw}:'", seed)
        (spoken,) = _spoken(label)
        keyword, said = spoken.split(": ", 1)
        assert f"'{said}'" in text and f"'{keyword}:'" in text


def test_a_place_described_by_its_use_is_the_map_location():
    clues = load_phrase_bank(3).values["place_clues"]
    assert set(clues) <= set(DEFAULT_LOCATIONS)
    for seed in range(20):
        text, label = _pattern("place_clue", "go {clue}", seed)
        (place,) = [i["LoomoDrivesTo"]["NamedLocation"] for i in _instructions(label)]
        assert text.removeprefix("go ") in clues[place]


def test_the_room_with_the_most_or_least_is_deduced_from_the_readings():
    measures = load_phrase_bank(3).values["measures"]
    for seed in range(20):
        text, label = _pattern("extreme_place", "sensor check: {readings}. Head for the {sup} room", seed)
        found = re.findall(r"(living room|kitchen|bedroom|bathroom|hallway) (\d+)", text)
        readings = {room: int(value) for room, value in found}
        wants_max = any(f" {m['max']} " in text for m in measures)
        target = (max if wants_max else min)(readings, key=readings.__getitem__)
        assert _instructions(label) == [{"LoomoDrivesTo": {"NamedLocation": target}}], text


def test_an_event_then_a_direct_request_are_an_event_and_a_direct_entry():
    text, label = _pattern("event_then_direct", "{event}. Right now, {a}", draws=_NumberedDraws(1))
    assert text == "when someone comes in, say 'one'. Right now, say 'two'"
    assert [next(iter(e)) for e in label.model_dump(mode="json")] == ["EventBased", "Direct"]


def test_edition_3_data_is_near_no_prompt_of_the_main_or_either_held_out_set():
    prompts = [s.prompt for s in generate_dataset(700, 3001, edition=3)]
    guarded = [i.prompt for path in (None, *HELD_OUT_SETS) for i in load_evaluation_set(path)]
    closest = near_duplicates(prompts, guarded, threshold=0.0)[:1]
    print("closest pair:", *(f"{m.similarity}: {m.prompt!r} ~ [a guarded prompt]" for m in closest))
    assert closest and closest[0].similarity < NEAR_DUPLICATE


def test_edition_3_filters_its_draws_against_the_held_out_sets_too():
    held_out = load_evaluation_set(HELD_OUT_SETS[1])[0]
    samples = generate_dataset(3, 1, edition=3)
    bad = [samples[0].__class__(held_out.prompt, held_out.label, tuple(describe(held_out.label))), *samples]
    with pytest.raises(NearDuplicate, match="near evaluation prompts"):
        check_no_eval_prompts(bad)


def test_edition_3_is_about_half_new_kinds_and_a_german_share():
    samples = generate_dataset(700, 3001, edition=3)
    german = [s for s in samples if re.search(r"\b(fahr|dreh|sag|frag|schau|wenn|und|nick)\b", s.prompt)]
    assert 0.08 < len(german) / len(samples) < 0.25
    several = [s for s in samples if sum("Direct" in e for e in s.label.model_dump(mode="json")) > 1]
    assert several  # parallel branches and two responses
    assert all(list(s.human) == describe(s.label) for s in samples)


def test_endings_and_openers_never_say_bitte_or_please_twice():
    bank = load_phrase_bank(3)
    settings = dataclasses.replace(EDITION_SETTINGS[3], german_share=1.0)
    rng = random.Random(4)
    prompts = [draw_sample(bank, rng, settings).prompt for _ in range(600)]
    prompts += [s.prompt for s in generate_dataset(700, 3001, edition=3)]
    assert any(p.endswith(", bitte.") for p in prompts) and any(p.startswith("Bitte ") for p in prompts)
    for prompt in prompts:
        for word in ("bitte", "please"):
            ending = prompt.endswith(f", {word}.") and word in prompt.lower()[: -len(word) - 3]
            opener = re.match(rf"((Loomo|Hey Loomo), )?{word.capitalize()} ", prompt, re.IGNORECASE)
            assert not ending and not (opener and word in prompt.lower()[opener.end() :]), prompt


@pytest.mark.parametrize(
    "entry, message",
    [
        pytest.param(
            {"compute": "nope", "phrases": ["{a}"]}, "needs phrases and a known compute", id="compute"
        ),
        pytest.param({"compute": "repeat", "phrases": []}, "needs phrases", id="no-phrases"),
        pytest.param({"compute": "repeat", "phrases": ["{a} {zz}"]}, r"unknown slots \['zz'\]", id="slot"),
    ],
)
def test_a_bad_pattern_is_refused_with_its_name(entry: dict, message: str):
    with pytest.raises(PhraseBankError, match=message):
        phrasebank._patterns({"bad": entry})
