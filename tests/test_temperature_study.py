"""The temperature and multi-response study (thesis §5.2.4) with a seeded sampling fake."""

from __future__ import annotations

import json
import random
from collections.abc import Sequence

import pytest

from txrobot import cli
from txrobot.llm import runner as runner_package
from txrobot.llm.backends import Backend, GenerationRequest
from txrobot.llm.evalset import load_evaluation_set
from txrobot.llm.runner import ConfigMismatch, RunConfig
from txrobot.llm.runner.temperature import TemperatureSettings, run_temperature_study

ITEMS = load_evaluation_set()
BY_PROMPT = {item.prompt: item for item in ITEMS}
STOP = '[{"Direct":{"instructions":["StartingEmergencyStop"]}}]'


class SamplingBackend(Backend):
    """Greedy answers are right for every other item; a sampled answer is right with chance 1 - T / 2."""

    def __init__(self, seed: int = 7) -> None:
        self.random = random.Random(seed)
        self.requests: list[GenerationRequest] = []

    async def complete(self, messages, *, temperature=0.0, max_tokens=512, schema=None) -> str:
        raise AssertionError("the study batches through complete_many")

    async def complete_many(self, requests: Sequence[GenerationRequest], *, max_tokens=512, schema=None):
        self.requests += requests
        answers = []
        for request in requests:
            item = BY_PROMPT[request.messages[-1].content]
            if request.temperature == 0:
                right = ITEMS.index(item) % 2 == 0
            else:
                right = self.random.random() < 1 - request.temperature / 2
            answers.append(item.label.model_dump_json() if right else STOP)
        return answers


def settings(**fields) -> TemperatureSettings:
    return TemperatureSettings(**{"sample_runs": 4, "runs": 3, **fields})


async def test_the_study_estimates_the_sample_size_then_tests_every_temperature(tmp_path):
    base = RunConfig(output=tmp_path / "unused.json", limit=6, batch=3)
    backend = SamplingBackend()
    record = await run_temperature_study(base, settings(), tmp_path, backend)
    greedy = [r for r in backend.requests if r.temperature == 0]
    assert len(greedy) == 6  # one answer per item, once
    assert len(backend.requests) == 6 + 3 * 6 * (4 + 3 + 3)  # the 4 reference runs count for 1.0
    estimate = record["sample_size"]
    assert len(estimate["best_scores"]) == 4 and estimate["runs"] >= 2
    analysis = record["analysis"]
    assert analysis["greedy"] == pytest.approx(0.5, abs=0.2)
    for metric in ("best", "mean", "chat_best"):
        assert set(analysis[metric]["groups"]) == {"0.4", "0.7", "1"}
    assert analysis["best"]["groups"]["1"]["runs"] == 4
    assert {(t["a"], t["b"]) for t in analysis["best"]["t_tests"]} == {
        ("0.4", "0.7"),
        ("0.4", "1"),
        ("0.7", "1"),
    }
    assert set(analysis["best"]["levene_vs_reference"]) == {"0.4", "0.7"}
    for name, group in analysis["best"]["groups"].items():
        assert group["mean"] >= analysis["mean"]["groups"][name]["mean"]  # the best of three beats their mean
    assert analysis["best_temperature"] in ("0.4", "0.7", "1")


async def test_a_stopped_study_resumes_and_another_configuration_is_refused(tmp_path):
    base = RunConfig(output=tmp_path / "unused.json", limit=4, batch=2)
    first = await run_temperature_study(base, settings(), tmp_path, SamplingBackend())
    again = SamplingBackend()
    second = await run_temperature_study(base, settings(), tmp_path, again)
    assert again.requests == [] and second["analysis"] == first["analysis"]
    more = SamplingBackend()
    extended = await run_temperature_study(base, settings(runs=5), tmp_path, more)
    assert len(more.requests) == 3 * 4 * (2 + 2 + 1)  # two more runs at 0.4 and 0.7, one more at 1.0
    assert extended["analysis"]["best"]["groups"]["0.4"]["runs"] == 5
    with pytest.raises(ConfigMismatch, match="prompt"):
        await run_temperature_study(
            RunConfig(output=base.output, limit=4, prompt="markdown"), settings(), tmp_path, SamplingBackend()
        )


def test_settings_are_checked():
    with pytest.raises(ValueError, match="reference"):
        TemperatureSettings(temperatures=(0.4, 0.7), reference=1.0)
    with pytest.raises(ValueError, match="at least 2"):
        TemperatureSettings(responses=1)


def test_eval_temperature_writes_the_report(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(runner_package, "make_backend", lambda config: SamplingBackend())
    out = tmp_path / "t"
    assert cli.main(["eval", "temperature", "--quick", "--quiet", "--out", str(out)]) == 0
    assert "best for the chat" in capsys.readouterr().out
    text = (out / "report.md").read_text()
    assert "Levene" in text and "Cohen's d" in text and "greedy" in text
    for figure in ("temperature.png", "temperature_sample_size.png", "temperature_best_boxplot.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG" and figure in text
    assert json.loads((out / "temperature.json").read_text())["config"]["ids"]
