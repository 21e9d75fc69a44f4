"""The temperature study's tables and figures (thesis figures 5.27-5.29, A.2-A.5), as report sections."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..training.plots import box_plot
from ._document import Document
from .charts import lines
from .temperature import TemperatureSettings, metric_groups

__all__ = ["add_temperature_sections", "write_temperature_report"]

_NAMES = {"best": "best of three", "mean": "mean of three", "chat_best": "chat: greedy + two sampled, best"}


def write_temperature_report(record: dict[str, Any], out: Path) -> tuple[Path, Path]:
    """``report.md`` and ``report.html`` of a study record with its figures in ``out``."""
    document = Document("Temperature and multi-response (thesis §5.2.4)")
    add_temperature_sections(document, record, out, "")
    return document.write(out)


def add_temperature_sections(document: Document, record: dict[str, Any], folder: Path, prefix: str) -> None:
    """Add the study's sections to ``document``; figures go to ``folder``."""
    settings = TemperatureSettings(
        **{k: tuple(v) if k == "temperatures" else v for k, v in record["settings"].items()}
    )
    analysis, estimate = record["analysis"], record["sample_size"]
    document.heading("Temperature and multi-response (§5.2.4)")
    document.text(
        f"{settings.responses} answers per request, {len(record['config']['items'])} item(s) per run. "
        f"Sample size: {settings.sample_runs} runs at {settings.reference:g} give a best-of-three spread of "
        f"{estimate['std']:.4f} (mean {estimate['mean']:.3f}); detecting {settings.difference:.1%} with "
        f"{settings.power:.0%} power at alpha {settings.alpha} needs {estimate['runs']} run(s) per "
        f"temperature (Cohen's d {estimate['effect_size']:.2f}); {record['runs_per_temperature']} were run. "
        f"Greedy (one answer): {analysis['greedy']:.3f}. Best temperature for the chat's pattern: "
        f"{analysis['best_temperature']}."
    )
    rows = [["temperature", *(_NAMES[m] for m in ("best", "mean", "chat_best")), "runs"]]
    for name, group in analysis["best"]["groups"].items():
        rows.append(
            [
                name,
                *(
                    f"{analysis[m]['groups'][name]['mean']:.3f} ± {analysis[m]['groups'][name]['std']:.3f}"
                    for m in ("best", "mean", "chat_best")
                ),
                str(group["runs"]),
            ]
        )
    rows.append(["greedy", *(f"{analysis['greedy']:.3f}",) * 3, "1"])
    document.table(rows)
    for metric in ("best", "mean"):
        block = analysis[metric]
        if "levene" not in block:
            continue
        levene = block["levene"]
        document.text(
            f"{_NAMES[metric]}: Levene W = {levene['statistic']}, p = {levene['p_value']:.3f} "
            f"({'equal' if levene['equal_variances'] else 'unequal'} variances)."
        )
        rows = [["a", "b", "mean a - b", "t", "p", "significant", "Cohen's d"]]
        rows += [
            [
                t["a"],
                t["b"],
                f"{t['mean_difference']:+.3f}",
                f"{t['statistic']:.2f}",
                f"{t['p_value']:.3g}",
                "yes" if t["significant"] else "no",
                "-" if t["cohens_d"] is None else f"{t['cohens_d']:.2f}",
            ]
            for t in block["t_tests"]
        ]
        document.table(rows)
    for name, caption in _figures(record, settings, folder):
        document.figure(prefix + name, caption)


def _figures(record: dict[str, Any], settings: TemperatureSettings, folder: Path) -> list[tuple[str, str]]:
    analysis, estimate = record["analysis"], record["sample_size"]
    box_plot(
        {"best of 3": estimate["best_scores"], "mean of 3": estimate["mean_scores"]},
        folder / "temperature_sample_size.png",
        f"{settings.sample_runs} runs at {settings.reference:g}",
    )
    x = list(settings.temperatures)
    series = {
        _NAMES[m]: [analysis[m]["groups"][f"{t:g}"]["mean"] for t in x] for m in ("best", "mean", "chat_best")
    }
    lines(
        folder / "temperature.png",
        title="Score per temperature",
        xlabel="temperature",
        ylabel="mean score over the runs",
        x=x,
        series=series,
        references={"greedy": analysis["greedy"]},
    )
    for metric in ("best", "mean"):
        box_plot(
            metric_groups(record, settings, metric),
            folder / f"temperature_{metric}_boxplot.png",
            f"{_NAMES[metric]} per temperature",
        )
    return [
        (
            "temperature_sample_size.png",
            f"Sample-size runs (thesis figure 5.27): {settings.sample_runs} runs "
            f"at temperature {settings.reference:g}, the best and the mean of three answers per request",
        ),
        (
            "temperature.png",
            "Mean over the runs per temperature (figure 5.29): best of three, mean of three "
            "and the chat's pattern (the greedy answer plus two sampled); dashed: greedy alone",
        ),
        ("temperature_best_boxplot.png", "Best of three per run, per temperature (figures A.4-A.5)"),
        ("temperature_mean_boxplot.png", "Mean of three per run, per temperature (figures A.2-A.3)"),
    ]
