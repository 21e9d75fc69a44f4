"""The held-out set across all 19 subcategories (issue 19), written before any new training data: it loads,
its labels pass the parser, the checks and the guide, each subcategory keeps the main set's shape, and no
prompt is near a training prompt, a prompt the phrase banks write, or a prompt of the other sets."""

from __future__ import annotations

import json
import re
from collections import Counter
from importlib.resources import files

import jsonschema
import pytest
import test_evalset as main_set  # the main set's per-subcategory shape checks: one home
from test_training_data import EPOCH_DATA

from txrobot.llm.evalset import SUBCATEGORIES, EvalItem, load_evaluation_set, named_locations, subset
from txrobot.llm.metric import score
from txrobot.llm.parsing import Environment, check_response, parse_response
from txrobot.llm.training.dataset import NEAR_DUPLICATE, generate_dataset, near_duplicates, read_dataset
from txrobot.llm.training.generator import EDITION_SETTINGS
from txrobot.llm.vocabulary import LoomoDrivesTo, LoomoRotates, response_schema
from txrobot.shared.locations import DEFAULT_LOCATIONS

HELD_OUT_ALL = files("txrobot.llm.evalset") / "heldout_all.jsonl"
HELD_OUT_BASIC = files("txrobot.llm.evalset") / "heldout_basic.jsonl"
#: The sixth epoch (seed 2030, edition 2) trained an adapter that was not adopted; its data counts as seen.
STUDIED_DATA = ((2030, 2),)
#: Fresh draws per phrase-bank edition, so that no request the banks can write lands near a held-out prompt.
BANK_DRAWS, BANK_SEED = 10000, 19


@pytest.fixture(scope="module")
def held_out() -> list[EvalItem]:
    return load_evaluation_set(HELD_OUT_ALL)


def test_at_least_60_items_and_at_least_3_in_every_subcategory(held_out):
    assert len(held_out) >= 60
    counts = Counter(item.subcategory for item in held_out)
    assert set(counts) == set(SUBCATEGORIES)
    assert min(counts.values()) >= 3, counts
    assert all(SUBCATEGORIES[item.subcategory][0] == item.category for item in held_out)


def test_ids_and_prompts_are_unique_and_collide_with_no_other_set(held_out):
    ids = [item.id for item in held_out]
    assert ids == [f"heldout2-{n:02d}" for n in range(1, len(held_out) + 1)]
    others = {item.id for item in load_evaluation_set()} | {i.id for i in load_evaluation_set(HELD_OUT_BASIC)}
    assert not set(ids) & others
    assert len({item.prompt for item in held_out}) == len(held_out)
    for item in held_out:
        assert item.prompt == item.prompt.strip() and "  " not in item.prompt, item.id


def test_every_label_parses_passes_the_checks_fits_the_guide_and_scores_one(held_out):
    environment = Environment.of(DEFAULT_LOCATIONS)
    guide = response_schema(bounded=True, locations=DEFAULT_LOCATIONS)  # what guided decoding can write
    text_lines = HELD_OUT_ALL.read_text(encoding="utf-8").splitlines()
    lines = [json.loads(line) for line in text_lines if line.strip()]
    for item, line in zip(held_out, lines, strict=True):
        text = json.dumps(line["label"], ensure_ascii=False)
        assert parse_response(text) == item.label, item.id
        check_response(item.label, environment)
        jsonschema.validate(line["label"], guide)
        assert item.to_json() == line and list(line) == ["id", "category", "subcategory", "prompt", "label"]
        assert score(text, item.label) == pytest.approx(1.0), item.id
        assert set(named_locations(item.label)) <= set(DEFAULT_LOCATIONS), item.id


def test_subcategories_have_the_main_sets_shape(held_out):
    main_set.test_subcategories_have_their_shape(held_out)
    for item in subset(held_out, subcategory="Inferring User Responses"):
        assert not re.search(r"\b(wait|expect)", item.prompt, re.IGNORECASE), item.id


def test_word_sorting_and_geometrics_follow_the_label_rules(held_out):
    for item in subset(held_out, subcategory="Word Sorting"):
        names = [name.casefold() for name in named_locations(item.label)]
        turns = [abs(i.LoomoRotates) for i in main_set.instructions(item) if isinstance(i, LoomoRotates)]
        assert names in (sorted(names), sorted(names, reverse=True)), item.id
        assert turns == sorted(turns), item.id  # angles by size, smallest first
    for item in subset(held_out, subcategory="Geometrics"):
        turns = [i.LoomoRotates for i in main_set.instructions(item) if isinstance(i, LoomoRotates)]
        sides = [i for i in main_set.instructions(item) if isinstance(i, LoomoDrivesTo)]
        if len(turns) == len(sides) >= 3:  # a polygon turns at every corner, the last too, and closes
            assert abs(sum(turns)) == 360, item.id


def test_no_prompt_is_near_a_prompt_any_adapter_was_trained_on(held_out):
    trained = [s.prompt for s in read_dataset()] + [
        s.prompt
        for seed, edition in EPOCH_DATA + STUDIED_DATA
        for s in generate_dataset(700, seed, edition=edition)
    ]
    prompts = [item.prompt for item in held_out]
    matches = near_duplicates(trained, prompts, threshold=NEAR_DUPLICATE)
    assert not matches, matches[:3]


@pytest.mark.parametrize("edition", [pytest.param(e, id=f"edition-{e}") for e in EDITION_SETTINGS])
def test_no_prompt_is_near_what_a_phrase_bank_edition_writes(held_out, edition):
    # every edition, the later ones too: new training data must stay clear of this set
    drawn = [s.prompt for s in generate_dataset(BANK_DRAWS, BANK_SEED, edition=edition)]
    matches = near_duplicates(drawn, [item.prompt for item in held_out], threshold=NEAR_DUPLICATE)
    assert not matches, matches[:3]


def test_no_prompt_is_near_a_main_set_or_held_out_basic_prompt(held_out):
    others = [i.prompt for i in [*load_evaluation_set(), *load_evaluation_set(HELD_OUT_BASIC)]]
    prompts = [item.prompt for item in held_out]
    matches = near_duplicates(prompts, others, threshold=NEAR_DUPLICATE)
    assert not matches, matches[:3]
    for n, prompt in enumerate(prompts):  # nor near each other
        assert not near_duplicates([prompt], prompts[n + 1 :], threshold=NEAR_DUPLICATE), prompt


def test_no_few_shot_candidate_is_near_a_held_out_prompt(held_out):
    # few-shot examples sit in the system prompt, so the model sees them as it sees training data
    pool = pytest.importorskip("txrobot.llm.fewshot.pool")
    requests = [candidate.request for candidate in pool.load_pool()]
    matches = near_duplicates(requests, [item.prompt for item in held_out], threshold=NEAR_DUPLICATE)
    assert not matches, matches[:3]
