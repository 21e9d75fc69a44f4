"""Sample size, Levene's test, t-tests and the rank study's bookkeeping (no model needed)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from txrobot.llm.training.config import TrainConfig
from txrobot.llm.training.stats import (
    cohens_d,
    levene_test,
    pairwise_t_tests,
    required_runs,
    sample_size,
    t_test_power,
)
from txrobot.llm.training.study import StudySettings, analyse, run_study, scores_by_rank, write_figures


@pytest.mark.parametrize(
    "d, power, runs",
    [
        pytest.param(0.5, 0.8, 64, id="medium-effect-80"),  # the textbook value (Cohen 1988)
        pytest.param(0.8, 0.8, 26, id="large-effect-80"),
        pytest.param(1.0, 0.9, 23, id="d1-90"),
        pytest.param(-1.0, 0.9, 23, id="sign-ignored"),
    ],
)
def test_required_runs_match_the_t_test_tables(d: float, power: float, runs: int):
    assert required_runs(d, power, 0.05) == runs
    assert t_test_power(d, runs) >= power > t_test_power(d, runs - 1)


def test_sample_size_uses_the_spread_of_the_repeated_runs():
    scores = [0.515, 0.52, 0.525, 0.51, 0.53, 0.52, 0.518, 0.522]
    result = sample_size(scores, difference=0.01)
    assert result.effect_size == pytest.approx(0.01 / result.std)
    assert result.runs == required_runs(result.effect_size)
    assert sample_size(scores, difference=0.02).runs < result.runs


def test_identical_runs_need_the_minimum():
    assert sample_size([0.5, 0.5, 0.5]).runs == 2


def test_cohens_d_is_the_mean_difference_over_the_pooled_spread():
    assert cohens_d([1.0, 2.0, 3.0], [2.0, 3.0, 4.0]) == pytest.approx(-1.0)


def test_levene_tells_equal_from_unequal_variances():
    steady = [0.50, 0.51, 0.49, 0.50, 0.51, 0.49, 0.50]
    similar = [0.60, 0.61, 0.59, 0.60, 0.59, 0.61, 0.60]
    wild = [0.2, 0.8, 0.1, 0.9, 0.3, 0.7, 0.5]
    assert levene_test({"a": steady, "b": similar}).equal_variances
    assert not levene_test({"a": steady, "b": wild}).equal_variances


@pytest.mark.parametrize(
    ("groups", "equal"),
    [
        pytest.param({"r8": [0.0625, 0.03125], "r16": [0.0625, 0.03125]}, True, id="same-spread"),
        pytest.param({"r8": [0.0625, 0.03125], "r16": [0.5, 0.1]}, False, id="different-spread"),
    ],
)
def test_levene_with_two_runs_per_group_gives_json_numbers(groups, equal):
    # regression: two runs per group made scipy's W 0/0 (NaN) or x/0 (inf), and analysis.json
    # got "NaN", which is not JSON
    result = levene_test(groups)
    assert result.equal_variances is equal
    json.dumps(dataclasses.asdict(result), allow_nan=False)


def test_t_tests_find_the_different_rank():
    groups = {
        "r8": [0.60, 0.61, 0.62, 0.60],
        "r16": [0.50, 0.51, 0.52, 0.50],
        "r32": [0.505, 0.51, 0.515, 0.50],
    }
    tests = {(t.a, t.b): t for t in pairwise_t_tests(groups)}
    assert tests["r8", "r16"].significant and tests["r8", "r32"].significant
    assert not tests["r16", "r32"].significant
    assert tests["r8", "r16"].mean_difference == pytest.approx(0.1)


@pytest.mark.parametrize(
    "call, message",
    [
        pytest.param(lambda: required_runs(0.0), "non-zero", id="zero-effect"),
        pytest.param(lambda: required_runs(0.5, power=1.5), "within", id="bad-power"),
        pytest.param(lambda: sample_size([0.5]), "at least 2", id="one-score"),
        pytest.param(lambda: levene_test({"a": [1.0, 2.0]}), "two groups", id="one-group"),
        pytest.param(lambda: cohens_d([1.0, 1.0], [1.0, 1.0]), "zero variance", id="no-spread"),
        pytest.param(lambda: StudySettings(runs=0), "runs must be", id="no-runs"),
    ],
)
def test_bad_statistics_input_is_refused(call, message: str):
    with pytest.raises(ValueError, match=message):
        call()


def test_study_runs_each_rank_and_resumes(tmp_path: Path):
    calls: list[tuple[int, int]] = []

    def train(config: TrainConfig) -> dict:
        calls.append((config.rank, config.seed))
        return {
            "train_loss": [[1, 1.0 / config.rank], [2, 0.5 / config.rank]],
            "eval_loss": [[0.0, 1.0], [1.0, 0.5]],
        }

    def evaluate(adapter: Path) -> float:
        rank, seed = calls[-1]
        return 0.5 + 0.1 * (rank == 8) + 0.001 * seed

    settings = StudySettings(ranks=(8, 16), runs=3, reference_rank=16)
    base = TrainConfig(output=tmp_path / "unused")
    record = run_study(settings, base, tmp_path, train, evaluate)
    assert len(calls) == 6 and scores_by_rank(record)["r8"] == pytest.approx([0.6, 0.601, 0.602])
    run_study(settings, base, tmp_path, train, evaluate)
    assert len(calls) == 6, "a finished run is not trained again"
    analysis = analyse(json.loads((tmp_path / "study.json").read_text()), settings)
    assert analysis["sample_size"]["runs"] >= 2 and analysis["t_tests"][0]["significant"]
    assert not math.isnan(analysis["levene"]["p_value"])
    paths = write_figures(record, tmp_path, "test")
    assert all(p.stat().st_size > 0 for p in paths) and {p.name for p in paths} >= {"scores_boxplot.png"}
