"""The temperature and multi-response study of thesis §5.2.4.

Every *run* asks the model for ``responses`` (3) answers per request at one
temperature and scores each answer with the metric; a run's two figures are
the mean over requests of the **best of three** (the user picks the best
choice) and of the **mean of three** (what a user gets on average). Steps:

1. Sample size: ``sample_runs`` (the thesis: 50) runs at the reference
   temperature (1.0); from the spread of their best-of-three scores, the
   runs per temperature a two-sided t-test needs to detect ``difference``
   (2.5 %) with 90 % power at alpha 0.05 (``training.stats.sample_size``).
2. That many runs (or ``runs``) at 0.4, 0.7 and 1.0 (the reference runs are
   reused), and one greedy run (temperature 0: one answer, deterministic).
3. Levene's test (each temperature against the reference, and all
   together), pairwise t-tests (Welch's where Levene finds unequal
   variances) and Cohen's d, for the best and for the mean of three. The
   chat's own pattern, the greedy answer plus ``responses - 1`` sampled ones,
   is scored too ("chat best"), from the same answers.

``temperature.json`` is rewritten after every batch, so a stopped study resumes.
"""

from __future__ import annotations

import json
import statistics
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from txrobot.shared.locations import DEFAULT_LOCATIONS

from ..backends import Backend, GenerationRequest
from ..choices import ChoiceSettings, chat_for
from ..evalset import EvalItem
from ..parsing import Environment
from .config import RunConfig
from .exceptions import ConfigMismatch, GenerationFailed
from .factory import schema_for
from .scoring import evaluate_answer
from .selection import select_items

__all__ = [
    "STUDY_FILE",
    "TEMPERATURES",
    "TemperatureSettings",
    "analyse_temperatures",
    "metric_groups",
    "run_temperature_study",
]

STUDY_FILE = "temperature.json"
#: The thesis' temperatures (0.4 one step from 0.7, ChatGPT's default, towards determinism; 1.0 the balance).
TEMPERATURES = (0.4, 0.7, 1.0)
GREEDY = "greedy"
METRICS = ("best", "mean", "chat_best")


@dataclass(frozen=True)
class TemperatureSettings:
    """What the study varies and how its statistics are read."""

    temperatures: tuple[float, ...] = TEMPERATURES
    """Sampling temperatures compared (greedy is always added)."""
    responses: int = 3
    """Answers per request and run (the thesis: 3, so a user is not overwhelmed)."""
    reference: float = 1.0
    """The temperature whose runs give the sample size (the thesis: 1.0, the largest spread)."""
    sample_runs: int = 50
    """Runs at ``reference`` for the sample size (the thesis: 50)."""
    runs: int | None = None
    """Runs per temperature; None: the sample size the estimate finds (at least 2)."""
    difference: float = 0.025
    """The score difference the sample size should detect (2.5 %)."""
    power: float = 0.9
    """Statistical power of the sample size."""
    alpha: float = 0.05
    """Significance level of every test."""

    def __post_init__(self) -> None:
        if not self.temperatures or any(not 0 < t <= 2 for t in self.temperatures):
            raise ValueError(f"temperatures must be within (0, 2], got {self.temperatures}")
        if self.reference not in self.temperatures:
            raise ValueError(f"the reference {self.reference} must be one of {self.temperatures}")
        if self.responses < 2 or self.sample_runs < 2 or (self.runs is not None and self.runs < 2):
            raise ValueError("responses, sample_runs and runs must be at least 2")


async def run_temperature_study(
    base: RunConfig,
    settings: TemperatureSettings,
    out_dir: Path,
    backend: Backend,
    *,
    progress: bool = False,
    items: Sequence[EvalItem] | None = None,
) -> dict[str, Any]:
    """Run (or resume) the study on the items ``base`` selects; returns the record with its analysis."""
    selected = select_items(base, items)
    path = out_dir / STUDY_FILE
    record = _open(path, base, settings, selected)
    study = _Study(base, settings, backend, record, path, selected)
    bar = tqdm(
        desc="temperature study",
        unit="run",
        file=sys.stderr,
        disable=not progress,
        total=settings.sample_runs + 1,
    )
    try:
        await study.run(GREEDY, 0)
        bar.update()
        for seed in range(settings.sample_runs):
            await study.run(settings.reference, seed)
            bar.update()
        record["sample_size"] = _sample_size(record, settings)
        runs = settings.runs or max(2, record["sample_size"]["runs"])
        record["runs_per_temperature"] = runs
        plan = [
            (t, s)
            for t in settings.temperatures
            for s in range(runs)
            if not (t == settings.reference and s < settings.sample_runs)
        ]
        bar.total = settings.sample_runs + 1 + len(plan)
        for temperature, seed in plan:
            await study.run(temperature, seed)
            bar.update()
    finally:
        bar.close()
    record["analysis"] = analyse_temperatures(record, settings)
    _save(path, record)
    return record


class _Study:
    """Runs one (temperature, seed) at a time into the record, saving after every batch."""

    def __init__(self, base, settings, backend, record, path, items) -> None:
        self.base, self.settings, self.backend = base, settings, backend
        self.record, self.path, self.items = record, path, items
        self.environment = Environment.of(DEFAULT_LOCATIONS)
        from ..fewshot.pool import examples_for  # lazy: the few-shot package imports the runner

        self.choice = ChoiceSettings(
            n=1, prompt=base.prompt, max_tokens=base.max_tokens, examples=examples_for(base.fewshot)
        )

    async def run(self, temperature: float | str, seed: int) -> None:
        key = _key(temperature, seed)
        entry = self.record["runs"].setdefault(key, {"temperature": temperature, "seed": seed, "items": {}})
        todo = [item for item in self.items if item.id not in entry["items"]]
        for start in range(0, len(todo), self.base.batch):
            await self._batch(entry, todo[start : start + self.base.batch], temperature)

    async def _batch(self, entry: dict, batch: list[EvalItem], temperature: float | str) -> None:
        greedy = temperature == GREEDY
        count = 1 if greedy else self.settings.responses
        value = 0.0 if greedy else float(temperature)
        requests = [
            GenerationRequest(chat_for(item.prompt, self.environment, self.choice), value)
            for item in batch
            for _ in range(count)
        ]
        try:
            answers = await self.backend.complete_many(
                requests, max_tokens=self.base.max_tokens, schema=schema_for(self.base)
            )
        except Exception as exc:
            raise GenerationFailed(
                f"the backend failed at temperature {temperature} on items {batch[0].id}..{batch[-1].id}: "
                f"{exc}; the study so far is saved in {self.path}, rerun the same command to resume",
                done=len(entry["items"]),
            ) from exc
        for index, item in enumerate(batch):
            scored = [evaluate_answer(item, a) for a in answers[index * count : (index + 1) * count]]
            entry["items"][item.id] = [r.score for r in scored]
        _save(self.path, self.record)


def analyse_temperatures(record: dict[str, Any], settings: TemperatureSettings) -> dict[str, Any]:
    """Per metric: each group's mean, spread and runs; Levene's tests; pairwise t-tests with Cohen's d."""
    from ..training.stats import cohens_d, levene_test, pairwise_t_tests

    result: dict[str, Any] = {"greedy": _run_scores(record["runs"][_key(GREEDY, 0)], None)["best"]}
    reference = f"{settings.reference:g}"
    for metric in METRICS:
        groups = metric_groups(record, settings, metric)
        block: dict[str, Any] = {
            "groups": {
                name: {
                    "mean": statistics.fmean(v),
                    "runs": len(v),
                    "std": statistics.stdev(v) if len(v) > 1 else 0.0,
                }
                for name, v in groups.items()
            }
        }
        testable = {name: v for name, v in groups.items() if len(v) >= 2}
        if len(testable) >= 2:
            levene = levene_test(testable, settings.alpha)
            block["levene"] = asdict(levene)
            block["levene_vs_reference"] = {
                name: asdict(levene_test({reference: testable[reference], name: v}, settings.alpha))
                for name, v in testable.items()
                if name != reference and reference in testable
            }
            tests = pairwise_t_tests(testable, settings.alpha, equal_var=levene.equal_variances)
            block["t_tests"] = [
                {**asdict(t), "cohens_d": _d(cohens_d, testable[t.a], testable[t.b])} for t in tests
            ]
        result[metric] = block
    chat = result["chat_best"]["groups"]
    result["best_temperature"] = max(chat, key=lambda name: chat[name]["mean"]) if chat else None
    return result


def metric_groups(
    record: dict[str, Any], settings: TemperatureSettings, metric: str
) -> dict[str, list[float]]:
    greedy = record["runs"][_key(GREEDY, 0)]["items"]
    groups: dict[str, list[float]] = {}
    for temperature in settings.temperatures:
        for run in record["runs"].values():
            if run["temperature"] == temperature and run["items"]:
                groups.setdefault(f"{temperature:g}", []).append(_run_scores(run, greedy)[metric])
    return groups


def _run_scores(run: dict[str, Any], greedy: dict[str, list[float]] | None) -> dict[str, float]:
    scores = list(run["items"].values())
    figures = {
        "best": statistics.fmean(max(s) for s in scores),
        "mean": statistics.fmean(statistics.fmean(s) for s in scores),
    }
    if greedy is not None:
        # the chat's pattern: the greedy answer first, then responses - 1 sampled ones
        figures["chat_best"] = statistics.fmean(max([greedy[i][0], *s[:-1]]) for i, s in run["items"].items())
    return figures


def _sample_size(record: dict[str, Any], settings: TemperatureSettings) -> dict[str, Any]:
    from ..training.stats import sample_size

    runs = [record["runs"][_key(settings.reference, s)] for s in range(settings.sample_runs)]
    best = [_run_scores(run, None)["best"] for run in runs]
    mean = [_run_scores(run, None)["mean"] for run in runs]
    estimate = sample_size(best, settings.difference, settings.power, settings.alpha)
    return {**asdict(estimate), "best_scores": best, "mean_scores": mean, "difference": settings.difference}


def _d(cohens_d, a: list[float], b: list[float]) -> float | None:
    try:
        return cohens_d(a, b)
    except ValueError:  # both groups constant: d is undefined
        return None


def _key(temperature: float | str, seed: int) -> str:
    return GREEDY if temperature == GREEDY else f"t{float(temperature):g}-s{seed}"


def _open(
    path: Path, base: RunConfig, settings: TemperatureSettings, items: list[EvalItem]
) -> dict[str, Any]:
    identity = {**base.identity(), "responses": settings.responses, "items": [i.id for i in items]}
    if not path.exists():
        return {
            "format": "txrobot-temperature-study",
            "config": identity,
            "settings": asdict(settings),
            "runs": {},
        }
    record = json.loads(path.read_text(encoding="utf-8"))
    before = record.get("config", {})
    differences = {k: (before.get(k), v) for k, v in identity.items() if before.get(k) != v}
    if differences:
        raise ConfigMismatch(
            f"{path} holds a study of another configuration ({', '.join(sorted(differences))} differ); "
            "use another --out, or delete the file to start over",
            path=str(path),
            differences=differences,
        )
    record["settings"] = asdict(settings)
    return record


def _save(path: Path, record: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".tmp")
    temporary.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    temporary.replace(path)
