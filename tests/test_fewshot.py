"""Few-shot examples (thesis §5.2.3): the pool, its near-duplicate check, the sets, the search, the CLI."""

from __future__ import annotations

import json
from collections.abc import Sequence

import jsonschema
import pytest

from txrobot import cli
from txrobot.llm import runner as runner_package
from txrobot.llm.backends import Backend, GenerationRequest
from txrobot.llm.choices import ChoiceSettings, chat_for
from txrobot.llm.evalset import SUBCATEGORIES, load_evaluation_set
from txrobot.llm.fewshot import (
    UnknownSet,
    examples_for,
    load_pool,
    multi_shot_sets,
    near_evaluation_prompts,
    resolve_fewshot,
    run_fewshot_search,
    single_shot_order,
)
from txrobot.llm.parsing import Environment
from txrobot.llm.runner import RunConfig, load_results
from txrobot.llm.vocabulary import response_schema
from txrobot.shared.locations import DEFAULT_LOCATIONS

ITEMS = load_evaluation_set()
BY_PROMPT = {item.prompt: item for item in ITEMS}
STOP = '[{"Direct":{"instructions":["StartingEmergencyStop"]}}]'
POOL = load_pool()
REQUEST = {c.id: c.request for c in POOL}


class RecencyBackend(Backend):
    """Answers an item right only when the last example of the system prompt is ``favourite``."""

    def __init__(self, favourite: str = "aom-0") -> None:
        self.favourite = REQUEST[favourite]
        self.calls = 0

    async def complete(self, messages, *, temperature=0.0, max_tokens=512, schema=None) -> str:
        raise AssertionError("the runner batches through complete_many")

    async def complete_many(self, requests: Sequence[GenerationRequest], *, max_tokens=512, schema=None):
        self.calls += len(requests)
        answers = []
        for request in requests:
            system, user = request.messages[0].content, request.messages[-1].content
            last = system.rsplit("Request: ", 1)[-1] if "Examples:" in system else ""
            right = last.startswith(self.favourite)
            answers.append(BY_PROMPT[user].label.model_dump_json() if right else STOP)
        return answers


def test_the_pool_has_one_candidate_per_subcategory_outside_the_two_easy_categories():
    wanted = {
        sub for sub, (cat, _) in SUBCATEGORIES.items() if cat not in ("Basic Evaluation", "Multilingual Test")
    }
    assert len(POOL) == 16 and {c.subcategory for c in POOL} == wanted
    assert all(SUBCATEGORIES[c.subcategory][0] == c.category for c in POOL)
    assert POOL[-1].name == "Abstraction of Movement 1" and POOL[0].name == "Transaction System Logic 0"


def test_every_label_passes_the_guide_schema_and_the_map():
    schema = response_schema(bounded=True, locations=DEFAULT_LOCATIONS)
    for candidate in POOL:
        jsonschema.validate(json.loads(candidate.example.response), schema)


def test_no_candidate_is_near_an_evaluation_prompt():
    assert near_evaluation_prompts() == []
    # the measure itself finds the closest evaluation prompt: at threshold 0 every candidate has one
    assert len(near_evaluation_prompts(threshold=0)) == 16


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        pytest.param("none", (), id="none"),
        pytest.param("", (), id="empty"),
        pytest.param("aom-0, tsl-1", ("aom-0", "tsl-1"), id="ids"),
    ],
)
def test_fewshot_names_resolve_to_pool_ids(spec, expected):
    assert resolve_fewshot(spec) == expected


def test_a_set_file_of_the_search_resolves_and_an_unknown_name_is_refused(tmp_path):
    path = tmp_path / "best-set.json"
    path.write_text(json.dumps({"name": "x", "examples": ["ld-1", "aom-0"]}))
    assert resolve_fewshot(str(path)) == ("ld-1", "aom-0")
    with pytest.raises(UnknownSet, match="unknown few-shot set or example 'nonsense'"):
        resolve_fewshot("nonsense")
    with pytest.raises(UnknownSet, match="'zzz-9'"):
        RunConfig(output=tmp_path / "r.json", fewshot=("aom-0", "zzz-9"))


def test_examples_go_at_the_end_of_the_system_prompt_in_order():
    settings = ChoiceSettings(examples=examples_for(["tsl-1", "aom-0"]))
    system = chat_for("hello", Environment.of(DEFAULT_LOCATIONS), settings)[0].content
    first, second = system.index(REQUEST["tsl-1"]), system.index(REQUEST["aom-0"])
    assert system.index("JSON schema of the response") < first < second
    assert '"event":"PersonDetected"' in system


def test_the_thesis_24_multi_shot_sets():
    order = [c.id for c in POOL]
    sets = multi_shot_sets(order)
    indices = [s.indices for s in sets]
    assert len(sets) == 24 and len(set(indices)) == 24
    assert {(0, 1), (0, 1, 2), (0, 1, 2, 3), (0, 1, 2, 3, 4), (4, 2, 0), (0, 3, 6, 9, 12)} <= set(indices)
    assert all(s.indices[::-1] in indices for s in sets)
    assert sets[0].ids == (order[0], order[1]) and sets[1].descending


def test_single_shot_order_is_by_score_then_pool_order():
    assert single_shot_order({"a": 0.1, "b": 0.5, "c": 0.1}, ["a", "b", "c"]) == ["b", "a", "c"]


async def test_the_search_finds_the_favourite_last_and_resumes(tmp_path):
    items = ITEMS[:2]
    base = RunConfig(output=tmp_path / "unused.json", batch=4)
    backend = RecencyBackend("aom-0")
    record = await run_fewshot_search(base, tmp_path, backend, items=items)
    assert record["order"][0] == "aom-0" and record["single_shot"][0]["score"] == 1.0
    assert len(record["sets"]) == 24 and record["helps"]
    assert record["best"]["ids"][-1] == "aom-0" and record["best"]["key"] == "set-1-0"
    assert all(r["difference"] < 0 for r in record["recency"])  # the favourite last always wins
    assert backend.calls == (1 + 16 + 24) * len(items)
    assert json.loads((tmp_path / "best-set.json").read_text())["examples"] == record["best"]["ids"]
    saved = load_results(tmp_path / "runs" / "single-aom-0.json")
    assert saved.config["fewshot"] == ["aom-0"] and "1-shot" in saved.label
    again = RecencyBackend("aom-0")
    assert (await run_fewshot_search(base, tmp_path, again, items=items))["best"] == record["best"]
    assert again.calls == 0


def test_eval_fewshot_and_eval_run_with_the_best_set(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(runner_package, "make_backend", lambda config: RecencyBackend("aom-0"))
    out = tmp_path / "search"
    assert cli.main(["eval", "fewshot", "--quick", "--quiet", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "best set" in printed and "use it" in printed
    text = (out / "report.md").read_text()
    for heading in ("Single shots", "Multi-shot sets", "Per set length and per order", "Per category"):
        assert f"### {heading}" in text
    for figure in ("fewshot_single.png", "fewshot_sets.png", "fewshot_length.png", "fewshot_recency.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG" and figure in text
    assert (out / "report.html").read_text().startswith("<!doctype html>")
    result = tmp_path / "run.json"
    best = str(out / "best-set.json")
    assert cli.main(["eval", "run", "--limit", "2", "--quiet", "--fewshot", best, "--out", str(result)]) == 0
    assert "mean score 1.000" in capsys.readouterr().out
    assert (
        cli.main(["eval", "run", "--limit", "2", "--quiet", "--fewshot", "aom-0,tsl-0", "--out", str(result)])
        == 2
    )
    assert "fewshot: file has" in capsys.readouterr().err
    assert cli.main(["eval", "run", "--limit", "2", "--fewshot", "bogus", "--out", str(result)]) == 2
    assert "unknown few-shot set" in capsys.readouterr().err


def test_the_packaged_set_of_the_embedded_integration_resolves_by_name():
    """``smollm2-untuned``: the best set of `txrobot integrate` on the untuned embedded model
    (docs/results/integrate-smollm2); usable by name, not the default (it lowers the adapter's score)."""
    from txrobot.llm.fewshot import examples_for, named_sets, resolve_fewshot

    assert named_sets()["smollm2-untuned"] == ("tbp-3", "tbp-0", "ld-0", "iie-1")
    assert len(examples_for(resolve_fewshot("smollm2-untuned"))) == 4


def test_the_compact_adapter_has_its_set_by_name():
    """``smollm2-compact``: the three examples the compact-prompt adapter is measured with (a drive
    then a speech, an ordering word, a count; chosen before measuring, not searched on a set)."""
    from txrobot.llm.fewshot import examples_for, named_sets, resolve_fewshot

    assert named_sets()["smollm2-compact"] == ("ipr-0", "tsl-0", "tbp-1")
    requests = [example.request for example in examples_for(resolve_fewshot("smollm2-compact"))]
    assert requests[0].startswith("Drive to the bedroom and say")


@pytest.mark.parametrize(
    "command", [pytest.param("txrobot up", id="up"), pytest.param("txrobot serve", id="serve")]
)
def test_an_unknown_fewshot_set_stops_the_command_that_was_given_it(command):
    """Regression: `txrobot serve scheduler --fewshot NOSUCH` said "txrobot up: --fewshot: ..."."""
    from txrobot._llm_setup import llm_config

    assert llm_config(None, command=command) is None
    with pytest.raises(SystemExit, match=rf"^{command}: --fewshot: "):
        llm_config("no-such-set", command=command)
    assert llm_config("smollm2-untuned", command=command).fewshot == "smollm2-untuned"
