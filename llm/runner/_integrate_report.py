"""The integration report: every step's tables and figures, and this model beside the thesis."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ._document import Document
from .integrate import STEPS, THESIS, IntegrateSettings
from .report import CHARTS

__all__ = ["build_report"]


def build_report(settings: IntegrateSettings, results: dict[str, dict[str, Any]]) -> Document:
    """The report's document (the caller writes it as markdown and HTML)."""
    name = settings.model or ("SmolLM2-135M (embedded)" if settings.backend == "local" else "?")
    document = Document(f"Integration of {name} (thesis chapter 5)")
    document.text(
        f"Backend {settings.backend}"
        + (f" at {settings.base_url}" if settings.base_url else "")
        + (
            " — quick mode: every step on three items with tiny studies; the figures show that the "
            "pipeline runs, not how good the model is."
            if settings.quick
            else "."
        )
    )
    _overview(document, results)
    _comparison(document, results)
    _baseline(document, settings.out, results.get("baseline", {}))
    _fewshot(document, settings.out, results.get("fewshot", {}))
    _lora(document, results.get("lora", {}))
    _temperature(document, settings.out, results.get("temperature", {}))
    document.heading("Self-correction")
    document.text(results.get("self_correction", {}).get("message") or "self-correction: not run")
    return document


def _overview(document: Document, results: dict[str, dict[str, Any]]) -> None:
    document.heading("Steps")
    rows = [["step", "status", "seconds", "note"]]
    for step in STEPS:
        outcome = results.get(step, {})
        rows.append(
            [
                step,
                outcome.get("status", "not run"),
                f"{outcome.get('seconds', 0):.0f}",
                outcome.get("message", ""),
            ]
        )
    document.table(rows)


def _comparison(document: Document, results: dict[str, dict[str, Any]]) -> None:
    document.heading("This model beside the thesis")
    document.text(
        "Mean evaluation score over every item (total) and over the Basic Evaluation category (basic) after "
        "each step. The thesis' column is the average of its four models (Gemma2, Llama3.1, Mistral Nemo, "
        "Phi3): 0.36 total before the process (the mean of 0.51, 0.23, 0.46 and 0.23 in §6), basic 0.86 "
        "and total 0.70 after it (figures 6.2-6.3)."
    )
    rows = [["after", "basic", "total", "thesis basic", "thesis total"]]
    baseline = results.get("baseline", {}).get("summary", {})
    if baseline:
        guided = baseline["runs"][f"{baseline['best_prompt']}-guided"]
        rows.append(
            [
                f"baseline ({baseline['best_prompt']} prompt, guided)",
                _f(guided["basic"]),
                _f(guided["total"]),
                "-",
                f"{THESIS['baseline_total']:.2f}",
            ]
        )
    fewshot = results.get("fewshot", {}).get("summary", {})
    if fewshot:
        rows.append(["few-shot (best set)", _f(fewshot["basic"]), _f(fewshot["total"]), "-", "-"])
    lora = results.get("lora", {}).get("summary", {})
    if lora:
        rows.append([_lora_row(lora), _f(lora["basic"]), _f(lora["total"]), "-", "-"])
    temperature = results.get("temperature", {}).get("summary", {})
    if temperature:
        rows.append(
            [
                f"three answers, greedy + {temperature['best_temperature']} (best of them)",
                "-",
                _f(temperature["chat_best"]),
                "-",
                "-",
            ]
        )
    rows.append(["the whole process", "", "", f"{THESIS['basic']:.2f}", f"{THESIS['total']:.2f}"])
    document.table(rows)


def _baseline(document: Document, out: Path, outcome: dict[str, Any]) -> None:
    document.heading("Baseline: system prompts, guided and unguided (§5.2.1)")
    if outcome.get("status") != "done":
        document.text(outcome.get("message") or "not run")
        return
    runs = outcome["summary"]["runs"]
    rows = [["run", "items", "parsable %", "total", "basic"]]
    rows += [
        [name, str(r["items"]), f"{r['parsability']:.1f}", _f(r["total"]), _f(r["basic"])]
        for name, r in runs.items()
    ]
    document.table(rows)
    for prompt in ("default", "markdown"):
        guided, unguided = runs[f"{prompt}-guided"], runs[f"{prompt}-unguided"]
        document.text(
            f"{prompt} prompt: guided generation {guided['parsability'] - unguided['parsability']:+.1f} "
            f"points parsable, {guided['total'] - unguided['total']:+.3f} score."
        )
    for name, caption in CHARTS.items():
        if (out / "baseline" / name).exists():
            document.figure(f"baseline/{name}", caption)


def _fewshot(document: Document, out: Path, outcome: dict[str, Any]) -> None:
    from ..fewshot import add_fewshot_sections

    record = out / "fewshot" / "search.json"
    if outcome.get("status") != "done" or not record.exists():
        document.heading("Few-shot examples (§5.2.3)")
        document.text(outcome.get("message") or "not run")
        return
    add_fewshot_sections(
        document, json.loads(record.read_text(encoding="utf-8")), out / "fewshot", "fewshot/"
    )


def _examples_with_the_adapter(document: Document, summary: dict[str, Any]) -> None:
    with_examples, without = summary.get("with_examples"), summary.get("without_examples")
    if not with_examples or not without:
        return
    verdict = "kept" if summary.get("examples_kept", True) else "dropped from here on"
    document.text(
        f"The few-shot examples (chosen on the untuned model) with the adapter: total "
        f"{_f(with_examples['total'])}, without them {_f(without['total'])}; the examples are {verdict}."
    )


def _lora_row(lora: dict[str, Any]) -> str:
    examples = " + examples" if lora.get("examples_kept", True) else ""
    if lora.get("rank") is None:
        return f"LoRA (adapter {Path(lora['adapter']).name}){examples}"
    return f"LoRA (rank {lora['rank']}){examples}"


def _lora(document: Document, outcome: dict[str, Any]) -> None:
    document.heading("LoRA fine-tuning and the rank study (§5.2.2)")
    if outcome.get("status") != "done":
        document.text(outcome.get("message") or "not run")
        return
    summary = outcome["summary"]
    _examples_with_the_adapter(document, summary)
    if "analysis" not in outcome:  # --adapter: an adapter trained before, no rank study here
        document.text(
            f"No rank study in this run: the adapter given with --adapter ({summary['adapter']}) was "
            f"evaluated with the chosen prompt and examples: total {_f(summary['total'])}, "
            f"basic {_f(summary['basic'])}."
        )
        return
    analysis = outcome["analysis"]
    rows = [["rank", "runs", "mean score"]]
    rows += [[rank, str(analysis["runs"][rank]), f"{mean:.3f}"] for rank, mean in analysis["means"].items()]
    document.table(rows)
    if "levene" in analysis:
        levene = analysis["levene"]
        document.text(
            f"Levene p = {levene['p_value']:.3f}; t-tests: "
            + "; ".join(f"{t['a']}-{t['b']} p = {t['p_value']:.3g}" for t in analysis["t_tests"])
        )
    document.text(
        f"The best run's adapter ({summary['adapter']}) with the chosen prompt and examples: "
        f"total {_f(summary['total'])}, basic {_f(summary['basic'])}."
    )
    for name, caption in (
        ("scores_boxplot.png", "Scores of the fine-tuning runs per rank (figures 5.9-5.13)"),
        ("train_loss.png", "Training loss per rank (figure 5.14)"),
        ("eval_loss.png", "Held-out loss per rank (figure 5.15)"),
    ):
        document.figure(f"lora/{name}", caption)


def _temperature(document: Document, out: Path, outcome: dict[str, Any]) -> None:
    from .temperature_report import add_temperature_sections

    record = out / "temperature" / "temperature.json"
    if outcome.get("status") != "done" or not record.exists():
        document.heading("Temperature and multi-response (§5.2.4)")
        document.text(outcome.get("message") or "not run")
        return
    data = json.loads(record.read_text(encoding="utf-8"))
    add_temperature_sections(document, data, out / "temperature", "temperature/")
    chosen = outcome["summary"]["chosen"]
    document.text(
        f"Studied with the {chosen['prompt']} prompt, few-shot set "
        f"{', '.join(chosen['fewshot']) or 'none'} and adapter {chosen['adapter'] or 'none'}."
    )


def _f(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"
