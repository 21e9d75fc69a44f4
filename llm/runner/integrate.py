"""The whole integration process of thesis chapter 5 for one model, step by step, resumable.

Steps, each recorded in ``integrate.json`` when it finishes (a rerun skips it):

1. ``baseline``: both system prompts, guided and unguided (§5.2.1, figures 5.3-5.6).
2. ``fewshot``: the few-shot search with the better prompt (§5.2.3).
3. ``lora``: the LoRA rank study (§5.2.2), local models only, then the best
   adapter evaluated with the chosen prompt and examples.
4. ``temperature``: the temperature and multi-response study (§5.2.4) with
   everything chosen so far.
5. ``self_correction``: re-prompting with the reasons (beyond the thesis):
   everything chosen so far evaluated without and with one correction turn
   (same items, same run), the score gain and the time it costs per request.

Then one report (markdown and HTML) with every step's tables and figures and
a table setting this model's figures beside the thesis' (the average of its
four models). ``quick`` runs every step on three items with tiny studies, so
the whole pipeline can be tested end to end.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..backends import Backend
from ..evalset import load_evaluation_set
from ._document import Document
from .aggregate import summarize
from .config import RunConfig
from .exceptions import ConfigMismatch
from .report import write_report
from .results import ResultFile
from .runner import run_evaluation

__all__ = [
    "STATE_FILE", "STEPS", "THESIS", "IntegrateSettings", "quick_ids", "run_integration", "spread_ids",
]  # fmt: skip

STATE_FILE = "integrate.json"
STEPS = ("baseline", "fewshot", "lora", "temperature", "self_correction")
#: The thesis' final figures, averaged over Gemma2, Llama3.1, Mistral Nemo and Phi3 (§6, figures 6.2-6.3),
#: and the mean of their starting scores (0.51, 0.23, 0.46, 0.23).
THESIS = {"basic": 0.86, "total": 0.70, "baseline_total": 0.3575}
_QUICK_CATEGORIES = ("Basic Evaluation", "Transaction System Logic", "Abstraction of Movement")
BASIC = "Basic Evaluation"

#: ``make_backend(config) -> Backend`` (the runner's factory by default; tests pass fakes).
BackendFactory = Callable[[RunConfig], Backend]


@dataclass(frozen=True)
class IntegrateSettings:
    """One model and how thoroughly to study it."""

    out: Path
    """The folder of every step's results and the report."""
    backend: str = "local"
    """"local" or "openai"."""
    model: str | None = None
    """local: a GGUF file or HF folder (None: the embedded model); openai: the model name."""
    base_url: str | None = None
    """openai: the server's URL."""
    engine: str | None = None
    """local: llamacpp or transformers (None: the default)."""
    runs: int | None = None
    """Runs per LoRA rank and per temperature (None: 7 per rank, the sample-size estimate per temperature)."""
    items: int | None = None
    """At most this many evaluation items per evaluation, spread over the subcategories in turn
    (None: all 133; quick: three)."""
    adapter: Path | None = None
    """A LoRA adapter trained before: the ``lora`` step evaluates it with what was chosen instead of
    running the rank study (local models only)."""
    sample_runs: int | None = None
    """Runs of the temperature study's sample-size estimate (None: the thesis' 50; quick: 2)."""
    quick: bool = False
    """Every step on a few items with tiny studies (CI)."""
    skip: tuple[str, ...] = ()
    """Steps not to run (reported as skipped)."""
    batch: int = 8
    """Prompts per backend call."""
    max_tokens: int = 192
    """Token limit per answer."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form notes recorded with the state (the command line)."""

    def __post_init__(self) -> None:
        unknown = [s for s in self.skip if s not in STEPS]
        if unknown:
            raise ValueError(f"unknown step(s) {', '.join(unknown)}; steps: {', '.join(STEPS)}")
        if self.items is not None and self.items < 1:
            raise ValueError(f"items must be at least 1, got {self.items}")
        if self.sample_runs is not None and self.sample_runs < 2:
            raise ValueError(f"sample_runs must be at least 2, got {self.sample_runs}")
        if self.adapter is not None and self.backend != "local":
            raise ValueError("an adapter applies to a local model only (backend local)")
        if self.adapter is not None and not Path(self.adapter).is_dir():
            raise ValueError(f"adapter {str(self.adapter)!r} is not a folder")

    def identity(self) -> dict[str, Any]:
        """What must match for a rerun to resume."""
        return {
            "backend": self.backend,
            "model": self.model,
            "base_url": self.base_url,
            "engine": self.engine,
            "runs": self.runs,
            "items": self.items,
            "adapter": None if self.adapter is None else str(self.adapter),
            "sample_runs": self.sample_runs,
            "quick": self.quick,
            "max_tokens": self.max_tokens,
        }

    def run_config(self, output: Path, **fields: Any) -> RunConfig:
        """A runner configuration for this model over the integration's items."""
        from ..backends import default_engine

        options: dict[str, Any] = {
            "backend": self.backend,
            "model": self.model,
            "base_url": self.base_url,
            "engine": self.engine or default_engine(),
            "batch": self.batch,
            "max_tokens": self.max_tokens,
            "adapter": None,
        }
        if self.quick and self.items is None:
            options["ids"] = quick_ids()
        elif self.items is not None:
            options["ids"] = spread_ids(self.items)
        return RunConfig(output=output, **{**options, **fields})


def spread_ids(count: int) -> tuple[str, ...]:
    """``count`` items taken from each subcategory in turn, in the set's order (all of a small
    subcategory before a larger one runs out), so a reduced run still covers every category."""
    queues: dict[str, list[str]] = {}
    for item in load_evaluation_set():
        queues.setdefault(item.subcategory, []).append(item.id)
    chosen: list[str] = []
    while len(chosen) < count and any(queues.values()):
        for ids in queues.values():
            if ids and len(chosen) < count:
                chosen.append(ids.pop(0))
    order = {item.id: n for n, item in enumerate(load_evaluation_set())}
    return tuple(sorted(chosen, key=order.__getitem__))


def quick_ids() -> tuple[str, ...]:
    """The first item of three categories: what ``quick`` evaluates."""
    items = load_evaluation_set()
    return tuple(next(i.id for i in items if i.category == c) for c in _QUICK_CATEGORIES)


async def run_integration(
    settings: IntegrateSettings,
    *,
    make_backend: BackendFactory | None = None,
    train: Callable[[Any], dict[str, Any]] | None = None,
    progress: bool = False,
    say: Callable[[str], None] = print,
    self_correction: Callable[[], bool] | None = None,
) -> dict[str, Any]:
    """Run every step ``integrate.json`` does not mark done, then write the report; returns the state.

    ``self_correction`` says whether the LLM service can re-prompt with the reasons (None: ask nobody;
    the step measures the correction turn of :mod:`txrobot.llm.correction` either way).
    """
    from . import factory

    factory_of = make_backend or factory.make_backend
    context = _Context(settings, factory_of, train, progress, say, self_correction)
    state = _open(settings)
    for number, step in enumerate(STEPS, start=1):
        previous = state["steps"].get(step)
        if previous and previous["status"] in ("done", "skipped") and step not in settings.skip:
            say(f"integrate: step {number}/{len(STEPS)} {step}: {previous['status']} before, kept")
            context.results[step] = previous
            continue
        say(f"integrate: step {number}/{len(STEPS)} {step} ...")
        started = time.perf_counter()
        if step in settings.skip:
            outcome = {"status": "skipped", "message": f"{step}: skipped (--skip)"}
        else:
            outcome = await _STEP_FUNCTIONS[step](context)
        outcome["seconds"] = round(time.perf_counter() - started, 1)
        if outcome.get("message"):
            say(f"integrate: {outcome['message']}")
        context.results[step] = outcome
        if step not in settings.skip:
            state["steps"][step] = outcome
            _save(settings.out / STATE_FILE, state)
    state["report"] = [str(p) for p in _report(context)]
    _save(settings.out / STATE_FILE, state)
    say(f"integrate: report -> {state['report'][0]}")
    return state


@dataclass
class _Context:
    settings: IntegrateSettings
    make_backend: BackendFactory
    train: Callable[[Any], dict[str, Any]] | None
    progress: bool
    say: Callable[[str], None]
    self_correction: Callable[[], bool] | None = None
    results: dict[str, dict[str, Any]] = field(default_factory=dict)

    async def evaluate(self, config: RunConfig) -> ResultFile:
        backend = self.make_backend(config)
        try:
            return await run_evaluation(config, backend, progress=self.progress)
        finally:
            await backend.aclose()

    def chosen(self) -> dict[str, Any]:
        """What the earlier steps chose: prompt, few-shot ids, adapter."""
        baseline = self.results.get("baseline", {}).get("summary", {})
        fewshot = self.results.get("fewshot", {}).get("summary", {})
        lora = self.results.get("lora", {}).get("summary", {})
        adapter = lora.get("adapter") if lora.get("helps") else None
        # examples chosen for the untuned model are kept with the adapter only if they still help it
        keeps = fewshot.get("helps") and (adapter is None or lora.get("examples_kept", True))
        return {
            "prompt": baseline.get("best_prompt", "default"),
            "fewshot": tuple(fewshot["best"]) if keeps else (),
            "adapter": adapter,
        }


async def _baseline(context: _Context) -> dict[str, Any]:
    folder = context.settings.out / "baseline"
    runs = {}
    for prompt in ("default", "markdown"):
        for guided in (True, False):
            name = f"{prompt}-{'guided' if guided else 'unguided'}"
            config = context.settings.run_config(folder / f"{name}.json", prompt=prompt, guided=guided)
            runs[name] = await context.evaluate(config)
    write_report(list(runs.values()), folder, title="Baseline: both system prompts, guided and unguided")
    figures = {name: _figures_of(result) for name, result in runs.items()}
    best = max(("default", "markdown"), key=lambda p: figures[f"{p}-guided"]["total"])
    return {"status": "done", "summary": {"runs": figures, "best_prompt": best}}


async def _fewshot(context: _Context) -> dict[str, Any]:
    from ..fewshot import run_fewshot_search, write_fewshot_report

    folder = context.settings.out / "fewshot"
    base = context.settings.run_config(folder / "unused.json", prompt=context.chosen()["prompt"])
    backend = context.make_backend(base)
    try:
        record = await run_fewshot_search(base, folder, backend, progress=context.progress)
    finally:
        await backend.aclose()
    write_fewshot_report(record, folder)
    best = record["best"]
    summary = {
        "best": best["ids"],
        "helps": record["helps"],
        "zero_shot": record["zero_shot"]["score"],
        "total": best["score"],
        "basic": best["categories"].get(BASIC),
    }
    return {"status": "done", "summary": summary}


async def _lora(context: _Context) -> dict[str, Any]:
    settings = context.settings
    if settings.backend != "local":
        return {
            "status": "skipped",
            "message": f"lora: skipped, fine-tuning needs a local model (backend {settings.backend})",
        }
    import asyncio

    from ..training.study import StudySettings, analyse, mean_score, run_study, write_figures

    folder = settings.out / "lora"
    if settings.adapter is not None:
        return await _given_adapter(context, Path(settings.adapter))
    study = StudySettings(
        ranks=(8, 16) if settings.quick else (8, 16, 32), runs=settings.runs or (2 if settings.quick else 7)
    )
    chosen = context.chosen()

    def evaluate(adapter: Path) -> float:
        config = settings.run_config(adapter / "eval.json", prompt=chosen["prompt"], adapter=str(adapter))
        return mean_score(_run_sync(context.evaluate(config)).results)

    train = context.train or _default_train
    # the study's train/evaluate are synchronous (torch); run them off the event loop
    record = await asyncio.to_thread(
        run_study, study, _train_config(settings, folder, chosen["prompt"]), folder, train, evaluate
    )
    analysis = analyse(record, study)
    (folder / "analysis.json").write_text(json.dumps(analysis, indent=1) + "\n", encoding="utf-8")
    write_figures(record, folder, f"Scores of {study.runs} fine-tuning runs per rank")
    key, best = max(record["runs"].items(), key=lambda kv: kv[1]["score"])
    adapter = folder / "adapters" / key
    summary = await _adapter_summary(context, adapter)
    summary.update(rank=best["rank"], means=analysis["means"])
    return {"status": "done", "summary": summary, "analysis": analysis}


async def _given_adapter(context: _Context, adapter: Path) -> dict[str, Any]:
    """The ``lora`` step with an adapter trained before: evaluated with what was chosen, no study."""
    summary = await _adapter_summary(context, adapter)
    summary.update(rank=None, means={})
    message = f"lora: the given adapter {adapter.name} evaluated (no rank study: --adapter)"
    return {"status": "done", "summary": summary, "message": message}


async def _adapter_summary(context: _Context, adapter: Path) -> dict[str, Any]:
    """The adapter with the chosen prompt and examples and, where examples were chosen, without them.

    The few-shot search ran on the untuned model; its examples may not help the tuned one (on the
    embedded model they cost 0.10), so the better of the two is what the later steps use.
    """
    chosen, folder = context.chosen(), context.settings.out / "lora"

    async def figures(name: str, fewshot: tuple[str, ...]) -> dict[str, Any]:
        config = context.settings.run_config(
            folder / name, prompt=chosen["prompt"], adapter=str(adapter), fewshot=fewshot
        )
        return _figures_of(await context.evaluate(config))

    with_examples = await figures("finetuned.json", chosen["fewshot"])
    without = await figures("finetuned-zero-shot.json", ()) if chosen["fewshot"] else None
    kept = without is None or with_examples["total"] >= without["total"]
    best = with_examples if kept else without
    before = context.results.get("fewshot", {}).get("summary", {}).get("total")
    return {
        "adapter": str(adapter),
        "helps": before is None or best["total"] > before,
        "examples_kept": kept,
        "with_examples": with_examples if chosen["fewshot"] else None,
        "without_examples": without,
        **best,
    }


def _run_sync(coroutine: Any) -> Any:
    import asyncio

    return asyncio.run(coroutine)  # in the study's worker thread: a loop of its own


def _train_config(settings: IntegrateSettings, folder: Path, prompt: str) -> Any:
    from ..training.config import TrainConfig

    options: dict[str, Any] = {}
    if settings.model:
        from ..backends import model_location

        options.update(model_location(settings.model))
    if settings.quick:
        options.update(max_steps=2, max_samples=8, batch_size=2, eval_points=2, eval_fraction=0.02)
    return TrainConfig(output=folder / "adapters", prompt=prompt, **options)


def _default_train(config: Any) -> dict[str, Any]:
    from ..training.trainer import train

    return train(config).to_json()


async def _temperature(context: _Context) -> dict[str, Any]:
    from .temperature import TemperatureSettings, run_temperature_study
    from .temperature_report import write_temperature_report

    settings, chosen = context.settings, context.chosen()
    folder = settings.out / "temperature"
    base = settings.run_config(folder / "unused.json", **chosen)
    study = TemperatureSettings(
        sample_runs=settings.sample_runs or (2 if settings.quick else 50),
        runs=settings.runs or (2 if settings.quick else None),
    )
    backend = context.make_backend(base)
    try:
        record = await run_temperature_study(base, study, folder, backend, progress=context.progress)
    finally:
        await backend.aclose()
    write_temperature_report(record, folder)
    analysis = record["analysis"]
    best = analysis["best_temperature"]
    summary = {
        "best_temperature": best,
        "greedy": analysis["greedy"],
        "chat_best": analysis["chat_best"]["groups"][best]["mean"],
        "best_of_three": analysis["best"]["groups"][best]["mean"],
        "mean_of_three": analysis["mean"]["groups"][best]["mean"],
        "chosen": _jsonable(chosen),
    }
    return {"status": "done", "summary": summary}


async def _self_correction(context: _Context) -> dict[str, Any]:
    # llm/ may not import services/: a caller may say the LLM service does not offer re-prompting
    if context.self_correction is not None and not context.self_correction():
        return {"status": "skipped", "message": "self-correction: not available in this build"}
    settings, chosen = context.settings, context.chosen()
    folder = settings.out / "self_correction"
    runs = {}
    for name, retries in (("without", 0), ("with", 1)):
        config = settings.run_config(folder / f"{name}.json", retries=retries, **chosen)
        runs[name] = await context.evaluate(config)
    summary = {name: {**_figures_of(result), **_timing(result)} for name, result in runs.items()}
    summary["retried"] = sum(1 for r in runs["with"].results if r.attempts > 1)
    summary["gain"] = round(summary["with"]["total"] - summary["without"]["total"], 6)
    summary["chosen"] = _jsonable(chosen)
    return {"status": "done", "summary": summary, "message": _correction_message(summary)}


def _correction_message(summary: dict[str, Any]) -> str:
    without, with_ = summary["without"], summary["with"]

    def change(key: str, digits: int) -> str:
        return f"{without[key]:.{digits}f} -> {with_[key]:.{digits}f}"

    return (
        f"self-correction: total {change('total', 3)} ({summary['gain']:+.3f}), "
        f"parsable {change('parsability', 1)} %, {summary['retried']} of {with_['items']} asked again; "
        f"seconds per request: mean {change('mean_s', 2)}, p90 {change('p90_s', 2)}"
    )


def _timing(result: ResultFile) -> dict[str, float]:
    """Mean and 90th percentile (nearest rank) of the seconds per request."""
    seconds = sorted(r.seconds for r in result.results) or [0.0]
    p90 = seconds[max(0, math.ceil(0.9 * len(seconds)) - 1)]
    return {"mean_s": round(sum(seconds) / len(seconds), 4), "p90_s": round(p90, 4)}


_STEP_FUNCTIONS = {
    "baseline": _baseline,
    "fewshot": _fewshot,
    "lora": _lora,
    "temperature": _temperature,
    "self_correction": _self_correction,
}


def _figures_of(result: ResultFile) -> dict[str, Any]:
    summary = summarize(result.results)
    basic = summary.categories.get(BASIC)
    return {
        "total": round(summary.overall.mean_score, 6),
        "parsability": round(summary.overall.parsability, 3),
        "basic": None if basic is None else round(basic.mean_score, 6),
        "items": summary.overall.count,
    }


def _jsonable(value: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in value.items()}


def _open(settings: IntegrateSettings) -> dict[str, Any]:
    path = settings.out / STATE_FILE
    identity = settings.identity()
    if not path.exists():
        return {"format": "txrobot-integrate", "settings": identity, "steps": {}}
    state = json.loads(path.read_text(encoding="utf-8"))
    differences = {
        k: (state["settings"].get(k), v) for k, v in identity.items() if state["settings"].get(k) != v
    }
    if differences:
        raise ConfigMismatch(
            f"{path} is an integration of another configuration ({', '.join(sorted(differences))} differ); "
            "use another --out, or delete the folder to start over",
            path=str(path),
            differences=differences,
        )
    return state


def _save(path: Path, state: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".tmp")
    temporary.write_text(json.dumps(state, indent=1) + "\n", encoding="utf-8")
    temporary.replace(path)


def _report(context: _Context) -> tuple[Path, Path]:
    from ._integrate_report import build_report

    document: Document = build_report(context.settings, context.results)
    return document.write(context.settings.out)
