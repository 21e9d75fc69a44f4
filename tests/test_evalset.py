"""The evaluation set (thesis §5.1.2): the packaged 133 items load and validate, the basic 25 cover the whole
vocabulary, the labels round-trip and score 1.0 against themselves, and every loader error is clear."""

from __future__ import annotations

import dataclasses
import json
import re
import time
import tomllib
from collections import Counter
from importlib.resources import files
from pathlib import Path

import pytest

from txrobot.llm.evalset import (
    CATEGORIES,
    SUBCATEGORIES,
    CountMismatch,
    DuplicateId,
    EvalItem,
    EvalSetError,
    InvalidLabel,
    ItemFormatError,
    UnknownCategory,
    UnknownLocation,
    load_evaluation_set,
    named_locations,
    subset,
    validate_evaluation_set,
)
from txrobot.llm.metric import response_similarity, score
from txrobot.llm.vocabulary import (
    Direct,
    EventBased,
    GlobalCoordinateInCm,
    LocalCoordinateInCm,
    LoomoDrivesTo,
    LoomoRotates,
    LoomoSetsHeadRotationPitchYaw,
    LoomoSpeaks,
    LoomoWaitsForUserResponse,
    NamedLocation,
    Response,
    TopicEvent,
)
from txrobot.services.parameters import DEFAULT_LOCATIONS

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "llm" / "evalset" / "evaluation_set.jsonl"


@pytest.fixture(scope="module")
def items() -> list[EvalItem]:
    return load_evaluation_set()


def instructions(item: EvalItem):
    for entry in item.label.root:
        yield from (entry.Direct if isinstance(entry, Direct) else entry.EventBased).instructions


def events(item: EvalItem) -> list[object]:
    return [entry.EventBased.event for entry in item.label.root if isinstance(entry, EventBased)]


def directs(item: EvalItem) -> list[Direct]:
    return [entry for entry in item.label.root if isinstance(entry, Direct)]


def form(instruction) -> str:
    """The instruction form, with drive targets and rotation directions told apart."""
    if isinstance(instruction, str):
        return instruction
    if isinstance(instruction, LoomoDrivesTo):
        return f"drive:{type(instruction.LoomoDrivesTo).__name__}"
    if isinstance(instruction, LoomoRotates):
        return "rotate:left" if instruction.LoomoRotates > 0 else "rotate:right"
    if isinstance(instruction, LoomoWaitsForUserResponse):
        return f"wait:{instruction.LoomoWaitsForUserResponse}"
    return type(instruction).__name__


def event_kind(event) -> str:
    return "Topic" if isinstance(event, TopicEvent) else event


# --- the packaged set ----------------------------------------------------------


def test_the_packaged_set_loads_and_validates(items):
    assert len(items) == 133
    validate_evaluation_set(items)
    assert load_evaluation_set(DATA) == items  # the packaged resource is the file in the tree


def test_counts_per_subcategory_and_category(items):
    assert sum(count for _, count in SUBCATEGORIES.values()) == 133
    assert Counter(item.subcategory for item in items) == {sub: n for sub, (_, n) in SUBCATEGORIES.items()}
    assert len(SUBCATEGORIES) == 19 and len(CATEGORIES) == 8
    for item in items:
        assert SUBCATEGORIES[item.subcategory][0] == item.category
    assert len(subset(items, subcategory="Basic Evaluation")) == 25
    assert all(len(subset(items, subcategory=sub)) == 6 for sub in SUBCATEGORIES if sub != "Basic Evaluation")
    assert len(subset(items, category="Basic Evaluation")) == 31
    assert len(subset(items, category="Text Based Patterns")) == 24
    assert subset(items, category="Logical Deduction", subcategory="Geometrics") == []
    assert subset(items) == items


def test_ids_and_prompts_are_unique_and_well_formed(items):
    assert len({item.id for item in items}) == 133
    assert len({item.prompt for item in items}) == 133
    for item in items:
        assert re.fullmatch(r"[a-z]+(-[a-z]+)*-\d{2}", item.id), item.id
        assert item.prompt == item.prompt.strip() and "  " not in item.prompt
    prefixes = {
        sub: {item.id.rsplit("-", 1)[0] for item in subset(items, subcategory=sub)} for sub in SUBCATEGORIES
    }
    assert all(len(p) == 1 for p in prefixes.values()), prefixes  # one id prefix per subcategory


def test_the_basic_25_cover_the_whole_vocabulary(items):
    basic = subset(items, subcategory="Basic Evaluation")
    forms = {form(i) for item in basic for i in instructions(item)}
    assert forms == {
        "StartingEmergencyStop",
        "drive:LocalCoordinateInCm",
        "drive:GlobalCoordinateInCm",
        "drive:NamedLocation",
        "rotate:left",
        "rotate:right",
        "LoomoSetsHeadRotationPitchYaw",
        "LoomoSpeaks",
        "wait:yes",
        "wait:no",
    }
    kinds = {event_kind(e) for item in basic for e in events(item)}
    assert kinds == {"DangerousStateDetected", "LoomoBadUserResponseReceived", "PersonDetected", "Topic"}
    assert any(directs(item) and events(item) for item in basic)  # a mixed response too
    heads = [
        i.LoomoSetsHeadRotationPitchYaw
        for item in basic
        for i in instructions(item)
        if form(i) == ("LoomoSetsHeadRotationPitchYaw")
    ]
    assert {h.pitch > 0 for h in heads if h.pitch} == {True, False} and any(h.yaw for h in heads)
    assert any(
        d.LoomoDrivesTo.LocalCoordinateInCm.x < 0
        for item in basic
        for d in instructions(item)
        if isinstance(d, LoomoDrivesTo) and isinstance(d.LoomoDrivesTo, LocalCoordinateInCm)
    )


def test_every_label_round_trips(items):
    lines = [json.loads(line) for line in DATA.read_text(encoding="utf-8").splitlines() if line.strip()]
    assert [item.to_json() for item in items] == lines
    for item, line in zip(items, lines, strict=True):
        assert Response.model_validate(line["label"]) == item.label
        assert json.loads(item.label.model_dump_json()) == line["label"]
        assert list(line) == ["id", "category", "subcategory", "prompt", "label"]


def test_every_label_scores_one_against_itself(items):
    started = time.perf_counter()
    for item in items:
        assert response_similarity(item.label, item.label) == pytest.approx(1.0), item.id
        assert score(item.label.model_dump_json(), item.label) == pytest.approx(1.0), item.id
    assert time.perf_counter() - started < 5


def test_named_locations_are_the_maps(items):
    used = {name for item in items for name in named_locations(item.label)}
    assert used <= set(DEFAULT_LOCATIONS)
    assert used == set(DEFAULT_LOCATIONS)  # every place of the map is used somewhere


# --- what each subcategory promises -------------------------------------------


def test_subcategories_have_their_shape(items):
    def of(sub):
        return subset(items, subcategory=sub)

    for item in of("Values for Event Topics"):
        assert any(isinstance(e, TopicEvent) for e in events(item)), item.id
        for e in events(item):
            if isinstance(e, TopicEvent):
                assert f"'{e.Topic}'" in item.prompt, item.id  # the topic is named in the prompt
    for item in of("Multiple Events"):
        assert len(events(item)) >= 2 and len(set(map(str, events(item)))) == len(events(item)), item.id
    for item in of("Parallel Instructions"):
        assert len(directs(item)) >= 2, item.id
    for item in of("Two Responses"):
        assert len(item.label.root) == 2 and len(directs(item)) == 2, item.id
    for item in of("Inferring User Responses"):
        assert any(form(i).startswith("wait:") for i in instructions(item)), item.id
        assert "LoomoBadUserResponseReceived" in events(item), item.id
        assert not re.search(r"\b(wait|expect)", item.prompt), item.id  # the answer to wait for is inferred
    for item in of("Inferring Danger Events"):
        assert "DangerousStateDetected" in events(item), item.id
        assert "dangerous state" not in item.prompt.lower(), item.id
    for item in of("Environment Deduction"):
        assert any(named_locations(item.label)), item.id
    for item in of("Geometrics"):  # local drives and turns, all turns one way
        forms = {form(i) for i in instructions(item)}
        assert forms in (
            {"drive:LocalCoordinateInCm", "rotate:left"},
            {"drive:LocalCoordinateInCm", "rotate:right"},
        )
    for item in of("Head Movements"):
        assert any(isinstance(i, LoomoSetsHeadRotationPitchYaw) for i in instructions(item)), item.id
    for item in of("Keyword Frequency"):
        repeated = Counter(i.model_dump_json() if not isinstance(i, str) else i for i in instructions(item))
        assert max(repeated.values()) >= 2, item.id
    for item in of("Include Keywords"):
        keywords = re.findall(r"(?<!\w)'([^']+)'(?!\w)", item.prompt)
        speech = " ".join(i.LoomoSpeaks for i in instructions(item) if isinstance(i, LoomoSpeaks))
        assert keywords and all(k in speech for k in keywords), item.id
    for item in of("German Basic Evaluation"):
        assert re.search(r"\b(dich|bitte|mich|Fahr|Sag|Wenn|Falls)\b", item.prompt), item.id
    for item in of("Navigation Deduction"):
        assert not any(
            isinstance(i, LoomoDrivesTo) and isinstance(i.LoomoDrivesTo, NamedLocation)
            for i in instructions(item)
        ), item.id


def test_word_sorting_drives_in_the_asked_order(items):
    orders = {
        item.id: [n.casefold() for n in named_locations(item.label)]
        for item in subset(items, subcategory="Word Sorting")
    }
    assert orders["sorting-01"] == sorted(orders["sorting-01"])
    assert orders["sorting-02"] == sorted(orders["sorting-02"], reverse=True)
    assert orders["sorting-04"] == sorted(orders["sorting-04"])
    rotations = [i.LoomoRotates for i in instructions(subset(items, subcategory="Word Sorting")[4])]
    assert rotations == sorted(rotations)


def test_geometric_turns_close_the_shape(items):
    """A closed polygon turns a full 360 degrees in total (the last corner is turned too)."""
    for item in subset(items, subcategory="Geometrics"):
        turns = [i.LoomoRotates for i in instructions(item) if isinstance(i, LoomoRotates)]
        if item.id in {"geometric-01", "geometric-02", "geometric-03", "geometric-05"}:
            assert abs(sum(turns)) == 360, item.id


def test_global_targets_are_on_the_map_floor(items):
    xs = [p["x_cm"] for p in DEFAULT_LOCATIONS.values()]
    ys = [p["y_cm"] for p in DEFAULT_LOCATIONS.values()]
    for item in items:
        for i in instructions(item):
            if isinstance(i, LoomoDrivesTo) and isinstance(i.LoomoDrivesTo, GlobalCoordinateInCm):
                point = i.LoomoDrivesTo.GlobalCoordinateInCm
                assert min(xs) - 200 <= point.x <= max(xs) + 200 and min(ys) - 200 <= point.y <= max(ys) + 200


# --- the loader's errors --------------------------------------------------------

GOOD = {
    "id": "basic-01",
    "category": "Basic Evaluation",
    "subcategory": "Basic Evaluation",
    "prompt": "Go to the kitchen.",
    "label": [{"Direct": {"instructions": [{"LoomoDrivesTo": {"NamedLocation": "kitchen"}}]}}],
}


def write(tmp_path: Path, *lines: object) -> Path:
    path = tmp_path / "set.jsonl"
    path.write_text("\n".join(x if isinstance(x, str) else json.dumps(x) for x in lines) + "\n", "utf-8")
    return path


def good(**changes) -> dict:
    return {**GOOD, **changes}


def test_a_small_file_loads_and_blank_lines_are_skipped(tmp_path):
    items = load_evaluation_set(write(tmp_path, good(), "", "   ", good(id="basic-02")))
    assert [(i.id, i.line) for i in items] == [("basic-01", 1), ("basic-02", 4)]
    assert items[0].label == Response.model_validate(GOOD["label"])
    assert load_evaluation_set(str(write(tmp_path, good()))) == items[:1]


def test_bad_json_names_the_line(tmp_path):
    path = write(tmp_path, good(), '{"id": "basic-02", "category": ')
    with pytest.raises(ItemFormatError, match=r"set\.jsonl:2: not valid JSON") as caught:
        load_evaluation_set(path)
    assert caught.value.line == 2 and caught.value.id is None
    with pytest.raises(ItemFormatError, match=r":1: expected a JSON object, got list"):
        load_evaluation_set(write(tmp_path, [GOOD]))


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({k: v for k, v in GOOD.items() if k != "prompt"}, r"missing prompt"),
        ({k: v for k, v in GOOD.items() if k not in ("label", "category")}, r"missing category, label"),
        (good(difficulty="easy"), r"unexpected difficulty"),
        (good(prompt="   "), r"prompt must be a non-empty string"),
        (good(category=3), r"category must be a non-empty string"),
    ],
)
def test_missing_extra_and_mistyped_keys(tmp_path, data, message):
    with pytest.raises(ItemFormatError, match=message) as caught:
        load_evaluation_set(write(tmp_path, good(id="x-01"), data))
    assert caught.value.line == 2 and caught.value.id == "basic-01"


def test_an_invalid_label_says_which_item_and_what_pydantic_said(tmp_path):
    bad = good(label=[{"Direct": {"instructions": [{"LoomoRotates": "left"}]}}])
    with pytest.raises(InvalidLabel, match=r":1: item 'basic-01': invalid label: at 0\.Direct") as caught:
        load_evaluation_set(write(tmp_path, bad))
    assert caught.value.line == 1 and caught.value.id == "basic-01"
    assert caught.value.errors and all("url" not in e for e in caught.value.errors)
    for label in (
        [],
        "kitchen",
        [{"Direct": {"instructions": []}}],
        [{"EventBased": {"event": "Doorbell", "instructions": ["Stop"]}}],
    ):
        with pytest.raises(InvalidLabel):
            load_evaluation_set(write(tmp_path, good(label=label)))


def test_duplicate_ids(tmp_path):
    path = write(tmp_path, good(), good(id="basic-02"), good(prompt="Another."))
    with pytest.raises(DuplicateId, match=r":3: duplicate id 'basic-01' \(first used on line 1\)") as caught:
        load_evaluation_set(path)
    assert (caught.value.line, caught.value.id, caught.value.first_line) == (3, "basic-01", 1)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"subcategory": "Basics"}, r"unknown subcategory 'Basics'"),
        (
            {"category": "Basic"},
            r"belongs to category 'Basic Evaluation', not 'Basic' \(not a category at all\)",
        ),
        (
            {"category": "Logical Deduction"},
            r"belongs to category 'Basic Evaluation', not 'Logical Deduction'$",
        ),
    ],
)
def test_unknown_category_or_subcategory(tmp_path, changes, message):
    with pytest.raises(UnknownCategory, match=message) as caught:
        load_evaluation_set(write(tmp_path, good(**changes)))
    assert (caught.value.line, caught.value.id) == (1, "basic-01")


def test_every_error_is_an_evalset_error_and_a_value_error():
    for error in (
        ItemFormatError,
        InvalidLabel,
        DuplicateId,
        UnknownCategory,
        CountMismatch,
        UnknownLocation,
    ):
        assert issubclass(error, EvalSetError) and issubclass(error, ValueError)
    assert EvalSetError("x", line=3, id="a", extra=1).extra == 1


# --- the validator ---------------------------------------------------------------


def test_validation_checks_the_counts(items):
    with pytest.raises(CountMismatch, match=r"'Geometrics': 5 instead of 6") as caught:
        validate_evaluation_set([i for i in items if i.id != "geometric-03"])
    assert caught.value.counts == {"Geometrics": (6, 5)}
    with pytest.raises(CountMismatch) as caught:
        validate_evaluation_set(subset(items, category="Basic Evaluation"))
    assert len(caught.value.counts) == 17
    extra = EvalItem("basic-99", "Basic Evaluation", "Basic Evaluation", "Hi.", items[0].label)
    with pytest.raises(CountMismatch, match=r"'Basic Evaluation': 26 instead of 25"):
        validate_evaluation_set([*items, extra])


def test_validation_checks_named_locations(tmp_path, items):
    garage = load_evaluation_set(
        write(
            tmp_path,
            good(label=[{"Direct": {"instructions": [{"LoomoDrivesTo": {"NamedLocation": "garage"}}]}}]),
        )
    )
    with pytest.raises(
        UnknownLocation, match=r"item 'basic-01' on line 1: named location 'garage'"
    ) as caught:
        validate_evaluation_set([*garage, *items[1:]])
    assert (caught.value.location, caught.value.line, caught.value.id) == ("garage", 1, "basic-01")
    kitchen = load_evaluation_set(
        write(
            tmp_path,
            good(label=[{"Direct": {"instructions": [{"LoomoDrivesTo": {"NamedLocation": "Kitchen"}}]}}]),
        )
    )
    with pytest.raises(UnknownLocation, match=r"did you mean 'kitchen'\?"):
        validate_evaluation_set([*kitchen, *items[1:]])
    validate_evaluation_set([*garage, *items[1:]], locations={**DEFAULT_LOCATIONS, "garage": {}})


def test_validation_checks_ids_and_categories(items):
    with pytest.raises(DuplicateId, match=r"duplicate id 'basic-01' on line 2 \(first used on line 1\)"):
        validate_evaluation_set([*items, dataclasses.replace(items[0], line=2)])
    moved = EvalItem("basic-01", "Logical Deduction", "Basic Evaluation", "Hi.", items[0].label)
    with pytest.raises(UnknownCategory, match=r"item 'basic-01': subcategory 'Basic Evaluation' belongs"):
        validate_evaluation_set([moved, *items[1:]])


def test_an_item_holds_a_parsed_label(items):
    with pytest.raises(TypeError, match="label must be a Response, not list"):
        EvalItem("x-01", "Basic Evaluation", "Basic Evaluation", "Hi.", GOOD["label"])
    assert dataclasses.replace(items[0], line=99) == items[0]  # the line is not compared


def test_subset_refuses_unknown_names(items):
    with pytest.raises(UnknownCategory, match=r"unknown category 'Basics'"):
        subset(items, category="Basics")
    with pytest.raises(UnknownCategory, match=r"unknown subcategory 'Geometry'"):
        subset(items, subcategory="Geometry")


def test_the_set_is_package_data():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "txrobot.llm.evalset" in config["packages"]
    assert "*.jsonl" in config["package-data"]["txrobot.llm.evalset"]
    assert files("txrobot.llm.evalset").joinpath("evaluation_set.jsonl").is_file()
