"""``txrobot integrate --quick`` end to end with a fake server model: every step, the report, resuming."""

from __future__ import annotations

import random
import re
from collections.abc import Sequence
from pathlib import Path

import pytest

from txrobot import cli
from txrobot.llm.backends import Backend, GenerationRequest
from txrobot.llm.evalset import load_evaluation_set
from txrobot.llm.runner.integrate import IntegrateSettings, run_integration

ITEMS = load_evaluation_set()
BY_PROMPT = {item.prompt: item for item in ITEMS}
STOP = '[{"Direct":{"instructions":["StartingEmergencyStop"]}}]'


class FakeServerModel(Backend):
    """Right when guided and given examples (or by chance when sampling); prose when unguided."""

    calls = 0

    def __init__(self) -> None:
        self.random = random.Random(3)

    async def complete(self, messages, *, temperature=0.0, max_tokens=512, schema=None) -> str:
        raise AssertionError("batched through complete_many")

    async def complete_many(self, requests: Sequence[GenerationRequest], *, max_tokens=512, schema=None):
        FakeServerModel.calls += len(requests)
        answers = []
        for request in requests:
            item = BY_PROMPT[request.messages[-1].content]
            shots = request.messages[0].content.count("Request: ")
            right = shots >= 2 if request.temperature == 0 else self.random.random() < 0.5
            answers.append("Sure!" if schema is None else item.label.model_dump_json() if right else STOP)
        return answers


def settings(out: Path) -> IntegrateSettings:
    return IntegrateSettings(
        out=out, backend="openai", model="fake", base_url="http://127.0.0.1:9/v1", quick=True
    )


async def test_integrate_quick_runs_every_step_and_a_rerun_resumes(tmp_path):
    said: list[str] = []
    FakeServerModel.calls = 0
    state = await run_integration(
        settings(tmp_path), make_backend=lambda c: FakeServerModel(), say=said.append
    )
    steps = state["steps"]
    assert [steps[s]["status"] for s in ("baseline", "fewshot", "temperature")] == ["done"] * 3
    assert steps["lora"]["status"] == "skipped" and "needs a local model" in steps["lora"]["message"]
    correction = steps["self_correction"]
    assert correction["status"] == "done" and "asked again" in correction["message"]
    assert steps["fewshot"]["summary"]["helps"] and len(steps["fewshot"]["summary"]["best"]) >= 2
    assert steps["temperature"]["summary"]["chosen"]["fewshot"] == steps["fewshot"]["summary"]["best"]
    text = (tmp_path / "report.md").read_text()
    for heading in (
        "## Steps",
        "## This model beside the thesis",
        "## Baseline",
        "## Few-shot examples",
        "## LoRA fine-tuning",
        "## Temperature and multi-response",
        "## Self-correction",
    ):
        assert heading in text, heading
    assert "| the whole process |  |  | 0.86 | 0.70 |" in text
    for link in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        if not link.startswith("lora/"):  # the skipped step has no figures
            assert (tmp_path / link).read_bytes()[:4] == b"\x89PNG", link
    assert (tmp_path / "report.html").read_text().count("<figure>") >= 10
    first = FakeServerModel.calls
    said.clear()
    await run_integration(settings(tmp_path), make_backend=lambda c: FakeServerModel(), say=said.append)
    assert FakeServerModel.calls == first  # nothing generated again
    assert sum("before, kept" in line for line in said) == 5


async def test_a_rerun_with_other_settings_is_refused(tmp_path):
    await run_integration(settings(tmp_path), make_backend=lambda c: FakeServerModel(), say=lambda _: None)
    other = IntegrateSettings(
        out=tmp_path, backend="openai", model="other", base_url="http://x/v1", quick=True
    )
    with pytest.raises(ValueError, match="another configuration"):
        await run_integration(other, make_backend=lambda c: FakeServerModel(), say=lambda _: None)


def test_the_cli_checks_its_options(tmp_path, capsys):
    assert cli.main(["integrate", "--backend", "openai", "--out", str(tmp_path)]) == 2
    assert "needs --model and --base-url" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["integrate", "--skip", "nonsense", "--out", str(tmp_path)])


def test_items_are_spread_over_every_subcategory():
    from txrobot.llm.runner.integrate import spread_ids

    subcategories = {item.subcategory for item in ITEMS}
    chosen = spread_ids(len(subcategories))
    by_id = {item.id: item for item in ITEMS}
    assert {by_id[i].subcategory for i in chosen} == subcategories
    assert list(chosen) == [item.id for item in ITEMS if item.id in set(chosen)]  # the set's order
    assert len(spread_ids(2 * len(subcategories))) == 2 * len(subcategories)
    assert set(spread_ids(10_000)) == set(by_id)


async def test_a_given_adapter_is_evaluated_instead_of_a_rank_study(tmp_path):
    adapter = tmp_path / "my-adapter"
    adapter.mkdir()
    seen: list[str | None] = []

    def backend(config):
        seen.append(config.adapter)
        return FakeServerModel()

    local = IntegrateSettings(out=tmp_path / "run", backend="local", quick=True, adapter=adapter)
    state = await run_integration(
        local, make_backend=backend, train=_no_training, say=lambda _: None,
    )  # fmt: skip
    lora = state["steps"]["lora"]
    assert lora["status"] == "done" and "--adapter" in lora["message"]
    assert lora["summary"]["adapter"] == str(adapter) and lora["summary"]["rank"] is None
    assert str(adapter) in seen
    assert "No rank study in this run" in (tmp_path / "run" / "report.md").read_text()


def _no_training(config):
    raise AssertionError("a given adapter is not trained again")


@pytest.mark.parametrize(
    ("options", "message"),
    [
        pytest.param({"adapter": Path("/nonexistent/adapter")}, "is not a folder", id="missing-adapter"),
        pytest.param(
            {"adapter": Path("."), "backend": "openai", "model": "m", "base_url": "http://x/v1"},
            "local model only",
            id="adapter-on-a-server",
        ),
        pytest.param({"sample_runs": 1}, "sample_runs must be at least 2", id="one-sample-run"),
        pytest.param({"items": 0}, "items must be at least 1", id="no-items"),
    ],
)
def test_bad_settings_are_refused(tmp_path, options, message):
    with pytest.raises(ValueError, match=message):
        IntegrateSettings(out=tmp_path, **options)


class TunedModel(FakeServerModel):
    """With the adapter: right without examples, wrong with them; untuned: right on basic requests
    with two examples or more."""

    def __init__(self, config) -> None:
        super().__init__()
        self.tuned = bool(config.adapter)

    async def complete_many(self, requests: Sequence[GenerationRequest], *, max_tokens=512, schema=None):
        answers = []
        for request in requests:
            item = BY_PROMPT[request.messages[-1].content]
            shots = request.messages[0].content.count("Request: ")
            # examples help the untuned model, on basic requests only
            basic = item.category == "Basic Evaluation"
            right = not shots if self.tuned else shots >= 2 and basic
            answers.append(item.label.model_dump_json() if right and schema is not None else STOP)
        return answers


async def test_examples_that_do_not_help_the_adapter_are_dropped_for_the_later_steps(tmp_path):
    """Regression: the examples chosen on the untuned model went on with the adapter, though they
    lowered its score (on the embedded model 0.544 -> 0.439 over 19 items)."""
    adapter = tmp_path / "my-adapter"
    adapter.mkdir()
    local = IntegrateSettings(out=tmp_path / "run", backend="local", quick=True, adapter=adapter)
    state = await run_integration(local, make_backend=TunedModel, train=_no_training, say=lambda _: None)
    fewshot, lora = state["steps"]["fewshot"]["summary"], state["steps"]["lora"]["summary"]
    assert fewshot["helps"] and fewshot["best"]
    assert lora["examples_kept"] is False
    assert lora["with_examples"]["total"] < lora["without_examples"]["total"] == lora["total"]
    assert state["steps"]["temperature"]["summary"]["chosen"]["fewshot"] == []
    report = (tmp_path / "run" / "report.md").read_text()
    assert "the examples are dropped from here on" in report
