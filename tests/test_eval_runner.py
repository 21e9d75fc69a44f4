"""The evaluation runner with a scripted backend: aggregation, resuming, refusals, report, compare, CLI."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import replace
from importlib.resources import files
from pathlib import Path
from typing import Any

import pytest

from txrobot import cli
from txrobot.llm import runner as runner_package
from txrobot.llm.backends import Backend, GenerationRequest, Message
from txrobot.llm.evalset import CATEGORIES, DATA_FILE, SUBCATEGORIES, EvalItem, load_evaluation_set
from txrobot.llm.metric import score
from txrobot.llm.runner import (
    ConfigMismatch,
    GenerationFailed,
    ResultFileError,
    RunConfig,
    SelectionError,
    compare_answers,
    compare_results,
    format_answer_check,
    format_comparison,
    load_results,
    run_evaluation,
    summarize,
    write_report,
)

STOP = '[{"Direct":{"instructions":["StartingEmergencyStop"]}}]'
ITEMS = load_evaluation_set()
BY_PROMPT = {item.prompt: (index, item) for index, item in enumerate(ITEMS)}


def answer_for(index: int, item: EvalItem) -> str:
    """Every third item right, every third garbage, the rest an emergency stop (parses, partly wrong)."""
    if index % 3 == 0:
        return item.label.model_dump_json()
    if index % 3 == 1:
        return "I'm sorry, I'm sorry"
    return STOP


class ScriptedBackend(Backend):
    """Answers by the request's user text; raises after ``fail_after`` answers (an interruption)."""

    def __init__(self, fail_after: int | None = None) -> None:
        self.fail_after = fail_after
        self.answered: list[str] = []
        self.calls: list[dict[str, Any]] = []

    async def complete(self, messages: list[Message], *, temperature=0.0, max_tokens=512, schema=None) -> str:
        raise AssertionError("the runner batches through complete_many")

    async def complete_many(
        self, requests: Sequence[GenerationRequest], *, max_tokens: int = 512, schema=None
    ) -> list[str]:
        self.calls.append({"n": len(requests), "max_tokens": max_tokens, "schema": schema})
        if self.fail_after is not None and len(self.answered) + len(requests) > self.fail_after:
            raise RuntimeError("backend went away")
        answers = []
        for request in requests:
            assert request.messages[0].role == "system" and request.temperature == 0.0
            index, item = BY_PROMPT[request.messages[-1].content]
            self.answered.append(item.id)
            answers.append(answer_for(index, item))
        return answers


def expected(items: Sequence[tuple[int, EvalItem]]) -> tuple[float, float]:
    """(parsability %, mean score) of the scripted answers, computed item by item."""
    parsed = [i % 3 != 1 for i, _ in items]
    scores = [0.0 if i % 3 == 1 else score(answer_for(i, item), item.label) for i, item in items]
    return 100 * sum(parsed) / len(items), sum(scores) / len(items)


def config(tmp_path: Path, name: str = "run.json", **fields: Any) -> RunConfig:
    return RunConfig(output=tmp_path / name, **{"batch": 8, **fields})


async def test_parsability_and_scores_aggregate_exactly(tmp_path):
    backend = ScriptedBackend()
    result = await run_evaluation(config(tmp_path), backend)
    assert (
        result.complete
        and len(result.results) == 133
        and sorted(backend.answered) == sorted(BY_PROMPT[p][1].id for p in BY_PROMPT)
    )
    assert backend.calls[0]["schema"] is not None and backend.calls[0]["max_tokens"] == 192
    summary = summarize(result.results)
    parsability, mean = expected(list(enumerate(ITEMS)))
    assert summary.overall.parsability == pytest.approx(parsability)
    assert summary.overall.mean_score == pytest.approx(mean, abs=1e-5)
    assert list(summary.categories) == list(CATEGORIES) and list(summary.subcategories) == list(SUBCATEGORIES)
    for name, group in summary.subcategories.items():
        members = [(i, item) for i, item in enumerate(ITEMS) if item.subcategory == name]
        assert group.count == len(members)
        assert (group.parsability, group.mean_score) == pytest.approx(expected(members), abs=1e-5)
    for name, group in summary.categories.items():
        members = [(i, item) for i, item in enumerate(ITEMS) if item.category == name]
        assert (group.parsability, group.mean_score) == pytest.approx(expected(members), abs=1e-5)
    unparsed = [r for r in result.results if not r.parsed]
    assert all(r.error.startswith("NotJSON") and r.score == 0 for r in unparsed)


async def test_an_interrupted_run_resumes_without_redoing_items(tmp_path):
    cfg = config(tmp_path, batch=4)
    with pytest.raises(GenerationFailed, match="rerun the same command") as caught:
        await run_evaluation(cfg, ScriptedBackend(fail_after=10))
    assert caught.value.done == 8  # two whole batches; the third failed
    saved = load_results(cfg.output)
    assert [r.id for r in saved.results] == [item.id for item in ITEMS[:8]] and not saved.complete
    backend = ScriptedBackend()
    result = await run_evaluation(cfg, backend)
    assert backend.answered == [item.id for item in ITEMS[8:]]
    assert result.complete and [r.id for r in result.results] == [item.id for item in ITEMS]
    assert summarize(result.results).overall.mean_score == pytest.approx(
        expected(list(enumerate(ITEMS)))[1], abs=1e-5
    )


async def test_a_higher_limit_extends_a_run_and_no_temporary_files_stay(tmp_path):
    await run_evaluation(config(tmp_path, limit=5), ScriptedBackend())
    assert load_results(tmp_path / "run.json").complete
    backend = ScriptedBackend()
    result = await run_evaluation(config(tmp_path, limit=12, batch=3), backend)
    assert backend.answered == [item.id for item in ITEMS[5:12]] and len(result.results) == 12
    assert [p.name for p in tmp_path.iterdir()] == ["run.json"]
    assert (tmp_path / "run.json").stat().st_mode & 0o777 == 0o644


async def test_a_file_of_another_configuration_is_refused_and_left_alone(tmp_path):
    await run_evaluation(config(tmp_path, limit=3), ScriptedBackend())
    before = (tmp_path / "run.json").read_bytes()
    backend = ScriptedBackend()
    with pytest.raises(ConfigMismatch, match="prompt: file has 'default', now 'markdown'") as caught:
        await run_evaluation(config(tmp_path, limit=3, prompt="markdown"), backend)
    assert set(caught.value.differences) == {"prompt"} and not backend.calls
    assert (tmp_path / "run.json").read_bytes() == before


async def test_a_file_made_under_another_guide_schema_is_refused(tmp_path, monkeypatch):
    # regression: a guided file made under the faulty coordinate guide would have resumed under the fixed one
    await run_evaluation(config(tmp_path, limit=2), ScriptedBackend())
    recorded = json.loads((tmp_path / "run.json").read_text())["schema_sha256"]
    assert recorded == runner_package.schema_digest(runner_package.schema_for(config(tmp_path)))
    changed = {"type": "array", "items": {}}
    monkeypatch.setattr("txrobot.llm.runner.runner.schema_for", lambda _config: changed)
    with pytest.raises(ConfigMismatch, match="schema_sha256: file has") as caught:
        await run_evaluation(config(tmp_path, limit=3), ScriptedBackend())
    assert set(caught.value.differences) == {"schema_sha256"}


async def test_a_file_from_before_schema_digests_is_resumed_and_gains_one(tmp_path):
    await run_evaluation(config(tmp_path, limit=2), ScriptedBackend())
    document = json.loads((tmp_path / "run.json").read_text())
    del document["schema_sha256"]
    (tmp_path / "run.json").write_text(json.dumps(document))
    await run_evaluation(config(tmp_path, limit=3), ScriptedBackend())
    assert json.loads((tmp_path / "run.json").read_text())["schema_sha256"] is not None


async def test_another_evaluation_set_file_is_run_and_a_changed_one_refused(tmp_path):
    lines = (files("txrobot.llm.evalset") / DATA_FILE).read_text().splitlines()
    evalset = tmp_path / "mine.jsonl"
    evalset.write_text("\n".join(lines[:3]) + "\n")
    result = await run_evaluation(config(tmp_path, evalset=evalset), ScriptedBackend())
    assert [r.id for r in result.results] == [item.id for item in ITEMS[:3]] and result.available == 3
    assert result.evalset_sha256 == runner_package.evalset_digest(evalset) != runner_package.evalset_digest()
    evalset.write_text("\n".join(lines[:4]) + "\n")
    with pytest.raises(ConfigMismatch, match="evalset_sha256"):
        await run_evaluation(config(tmp_path, evalset=evalset), ScriptedBackend())


async def test_unguided_runs_send_no_schema_and_ignore_the_guide_name(tmp_path):
    backend = ScriptedBackend()
    await run_evaluation(config(tmp_path, limit=2, guided=False, guide="llguidance"), backend)
    assert backend.calls[0]["schema"] is None
    await run_evaluation(config(tmp_path, limit=4, guided=False), backend)  # same run: resumes
    assert len(load_results(tmp_path / "run.json").results) == 4


async def test_subsets_by_category_subcategory_and_id(tmp_path):
    result = await run_evaluation(
        config(tmp_path, "a.json", categories=("Multilingual Test",)), ScriptedBackend()
    )
    assert {r.subcategory for r in result.results} == {"German Basic Evaluation"} and len(result.results) == 6
    result = await run_evaluation(config(tmp_path, "b.json", ids=("basic-02", "basic-01")), ScriptedBackend())
    assert [r.id for r in result.results] == ["basic-01", "basic-02"]
    with pytest.raises(SelectionError, match="unknown category 'Nope'"):
        await run_evaluation(config(tmp_path, "c.json", categories=("Nope",)), ScriptedBackend())
    with pytest.raises(SelectionError, match="unknown subcategory"):
        await run_evaluation(config(tmp_path, "c.json", subcategories=("Basic",)), ScriptedBackend())
    assert not (tmp_path / "c.json").exists()


def test_bad_configurations_are_refused(tmp_path):
    for fields, match in (
        ({"prompt": "fancy"}, "prompt must be"),
        ({"guide": "regex"}, "guide must be"),
        ({"batch": 0}, "batch must be"),
        ({"backend": "openai"}, "model must be"),
        ({"max_tokens": 0}, "max_tokens must be"),
    ):
        with pytest.raises(ValueError, match=match):
            config(tmp_path, **fields)


async def _two_runs(tmp_path: Path):
    a = await run_evaluation(config(tmp_path, "a.json", guided=False), ScriptedBackend())
    b = await run_evaluation(config(tmp_path, "b.json", limit=40), ScriptedBackend())
    return a, b


async def test_reports_in_markdown_and_html_with_their_charts(tmp_path):
    a, b = await _two_runs(tmp_path)
    report = write_report([a, b], tmp_path / "report")
    text = report.read_text()
    overall = summarize(a.results).overall
    assert f"{overall.parsability:.1f}" in text and f"{overall.mean_score:.3f}" in text
    assert "SmolLM2-135M default unguided" in text and "SmolLM2-135M default xgrammar" in text
    assert "40 of 133" in text and "(50 % of 6)" not in text and "Keyword Frequency" in text and "![" in text
    for chart in ("parsability.png", "score.png", "score_by_category.png", "score_by_subcategory.png"):
        assert (tmp_path / "report" / chart).read_bytes()[:4] == b"\x89PNG"
        assert chart in text
    page = write_report([a], tmp_path / "html", html=True).read_text()
    assert page.startswith("<!doctype html>") and "<img src='score_by_category.png'" in page


async def test_compare_shows_the_difference_per_category_on_common_items(tmp_path):
    a, b = await _two_runs(tmp_path)
    comparison = compare_results(a, b)
    assert comparison.common == 40 and comparison.only_a == 93 and comparison.only_b == 0
    assert comparison.rows[0].name == "Overall"
    assert all(row.score_delta == pytest.approx(0) for row in comparison.rows)  # same answers
    text = format_comparison(comparison)
    assert "| Basic Evaluation | 31 |" in text and "+0.000" in text and "93 only in A" in text


async def test_compare_answers_lists_each_different_answer_with_both_scores(tmp_path):
    a, b = await _two_runs(tmp_path)
    same = compare_answers(a, b)
    assert (same.common, same.identical, same.differences) == (40, 40, [])
    assert format_answer_check(same).startswith("identical answers: 40 of 40")
    first = b.results[0]
    other = replace(first, output='[{"Direct": {"instructions": [{"LoomoSpeaks": "a|b"}]}}]', score=0.0)
    check = compare_answers(a, replace(b, results=[other, *b.results[1:]]))
    assert check.identical == 39 and [d.a.id for d in check.differences] == [first.id]
    text = format_answer_check(check)
    assert "identical answers: 39 of 40" in text and "lower on 1" in text
    assert f"| {first.id} | {first.category} | {first.score:.3f} | 0.000 |" in text and "a\\|b" in text


def test_the_cli_runs_reports_and_compares(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(runner_package, "make_backend", lambda config: ScriptedBackend())
    out = tmp_path / "cli.json"
    base = ["eval", "run", "--limit", "6", "--batch", "4", "--out", str(out)]
    assert cli.main([*base, "--quiet"]) == 0
    assert "6 item(s), parsable 66.7 %" in capsys.readouterr().out
    assert cli.main([*base, "--prompt", "markdown"]) == 2
    assert "holds results of a different run" in capsys.readouterr().err
    assert cli.main(["eval", "report", str(out), "--out", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "report.md").exists()
    assert cli.main(["eval", "compare", str(out), str(out)]) == 0
    assert "| Overall | 6 |" in capsys.readouterr().out
    assert cli.main(["eval", "compare", "--answers", str(out), str(out)]) == 0
    assert "identical answers: 6 of 6" in capsys.readouterr().out


def test_the_cli_explains_bad_input(tmp_path, capsys):
    (tmp_path / "bad.json").write_text("{not json")
    (tmp_path / "other.json").write_text('{"some": "thing"}')
    cases = [
        (["eval", "report", str(tmp_path / "missing.json"), "--out", str(tmp_path)], "no such result file"),
        (["eval", "compare", str(tmp_path / "bad.json"), str(tmp_path / "bad.json")], "not JSON"),
        (["eval", "compare", str(tmp_path / "other.json"), str(tmp_path / "bad.json")], "not a txrobot"),
        (["eval", "run", "--category", "Nope", "--out", str(tmp_path / "x.json")], "unknown category 'Nope'"),
        (
            ["eval", "run", "--set", str(tmp_path / "no.jsonl"), "--out", str(tmp_path / "x.json")],
            "cannot read",
        ),
        (
            ["eval", "run", "--set", str(tmp_path / "bad.json"), "--out", str(tmp_path / "x.json")],
            "bad.json:1",
        ),
    ]
    for argv, message in cases:
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err
    assert not (tmp_path / "x.json").exists()
    with pytest.raises(SystemExit) as caught:
        cli.main(["eval", "run", "--batch", "0", "--out", "x.json"])
    assert caught.value.code == 2


def test_a_malformed_result_file_is_named(tmp_path):
    path = tmp_path / "r.json"
    path.write_text(json.dumps({"format": "txrobot-eval-results", "version": 1, "results": []}))
    with pytest.raises(ResultFileError, match="malformed result file"):
        load_results(path)
    path.write_text(json.dumps({"format": "txrobot-eval-results", "version": 9}))
    with pytest.raises(ResultFileError, match="version 9"):
        load_results(path)


@pytest.mark.parametrize(
    ("extra", "environment", "expected"),
    [
        pytest.param([], None, "embedded", id="embedded-default"),
        pytest.param(["--adapter", "none"], None, None, id="untuned"),
        pytest.param(["--adapter", "runs/lora-1"], None, "runs/lora-1", id="chosen"),
        pytest.param([], "none", None, id="env-none"),
        pytest.param(["--model", "models/other.gguf"], None, None, id="other-model"),
        # regression: the embedded model by name lost its adapter (txrobot up kept it)
        pytest.param(["--model", "smollm2-135m"], None, "embedded", id="embedded-by-name"),
        pytest.param(
            ["--backend", "openai", "--model", "m", "--base-url", "http://127.0.0.1:9/v1"],
            None,
            None,
            id="openai",
        ),
    ],
)
def test_eval_run_uses_the_embedded_adapter_unless_told_otherwise(
    tmp_path, monkeypatch, extra, environment, expected
):
    from txrobot.llm.backends import DEFAULT_ADAPTER

    seen = []
    monkeypatch.setattr(
        runner_package, "make_backend", lambda config: seen.append(config) or ScriptedBackend()
    )
    if environment is None:
        monkeypatch.delenv("TXROBOT_ADAPTER", raising=False)
    else:
        monkeypatch.setenv("TXROBOT_ADAPTER", environment)
    monkeypatch.chdir(DEFAULT_ADAPTER.parents[3])  # the checkout: the adapter is named relative to it
    out = tmp_path / "a.json"
    assert cli.main(["eval", "run", "--limit", "1", "--quiet", "--out", str(out), *extra]) == 0
    if expected == "embedded":
        assert seen[0].adapter == str(DEFAULT_ADAPTER.relative_to(DEFAULT_ADAPTER.parents[3]))
        assert "smollm2-135m-r8-5ep" in json.loads(out.read_text())["config"]["adapter"]
    else:
        assert seen[0].adapter == expected


async def test_many_runs_per_category_are_a_heatmap_at_page_width(tmp_path):
    from PIL import Image

    from txrobot.llm.runner.charts import DPI, MAX_WIDTH_IN

    runs = []
    for index in range(10):  # ten runs, like docs/results/finetuned (5,060 px of bars before)
        cfg = config(tmp_path, f"r{index}.json", max_tokens=100 + index)
        runs.append(await run_evaluation(cfg, ScriptedBackend()))
    report = write_report(runs, tmp_path / "report")
    for chart in ("score_by_category.png", "score_by_subcategory.png", "parsability.png", "score.png"):
        width, _ = Image.open(tmp_path / "report" / chart).size
        assert width <= MAX_WIDTH_IN * DPI + 1, (chart, width)
    assert "heatmap with one row per run" in report.read_text()


async def test_a_result_file_from_before_few_shot_sets_resumes_as_zero_shot(tmp_path):
    cfg = config(tmp_path, limit=4)
    await run_evaluation(cfg, ScriptedBackend())
    data = json.loads(cfg.output.read_text())
    del data["config"]["fewshot"]
    cfg.output.write_text(json.dumps(data))
    backend = ScriptedBackend()
    assert len((await run_evaluation(replace(cfg, limit=6), backend)).results) == 6
    assert len(backend.answered) == 2
    with pytest.raises(ConfigMismatch, match="fewshot"):
        await run_evaluation(replace(cfg, fewshot=("aom-0",)), ScriptedBackend())


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        pytest.param([], "default", id="auto-five-epoch-adapter"),
        pytest.param(
            ["--adapter", "llm/training/adapters/smollm2-135m-r8-compact"], "compact", id="auto-compact"
        ),
        pytest.param(["--adapter", "none"], "default", id="auto-untuned"),
        pytest.param(["--prompt", "markdown"], "markdown", id="named"),
    ],
)
def test_eval_run_takes_the_prompt_the_adapter_was_trained_with(tmp_path, monkeypatch, extra, expected):
    from txrobot.llm.backends import DEFAULT_ADAPTER

    seen = []
    monkeypatch.setattr(
        runner_package, "make_backend", lambda config: seen.append(config) or ScriptedBackend()
    )
    monkeypatch.delenv("TXROBOT_ADAPTER", raising=False)
    monkeypatch.chdir(DEFAULT_ADAPTER.parents[3])  # the checkout: the adapters are named relative to it
    out = tmp_path / "a.json"
    assert cli.main(["eval", "run", "--limit", "1", "--quiet", "--out", str(out), *extra]) == 0
    assert seen[0].prompt == expected
    assert f" {expected} " in json.loads(out.read_text())["label"]
