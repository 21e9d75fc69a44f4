"""A report of one or more runs: tables and bar charts (PNG next to it), as markdown or HTML."""

from __future__ import annotations

import html as html_lib
from collections.abc import Sequence
from pathlib import Path

from .aggregate import Summary, summarize
from .charts import grouped_bars, per_group_chart
from .results import ResultFile

__all__ = ["CHARTS", "write_report"]

#: The chart files of a report, each like a figure of the thesis.
CHARTS = {
    "parsability.png": "Parsability: the share of each run's outputs that parse as a response of the "
    "vocabulary (like thesis figures 5.3 and 5.4)",
    "score.png": "Mean evaluation score of each run over its items, unparsable outputs counted as 0 "
    "(like thesis figure 5.5)",
    "score_by_category.png": "Mean evaluation score per category: one bar per run for up to three runs, "
    "otherwise a heatmap with one row per run and the score in each cell (like thesis figure 5.6)",
    "score_by_subcategory.png": "Mean evaluation score per subcategory: bars for up to three runs, "
    "otherwise a heatmap with one row per run",
}

_SAMPLE_CHARS = 160


def write_report(runs: Sequence[ResultFile], out: Path, *, html: bool = False, title: str = "") -> Path:
    """Write ``report.md`` (or ``report.html``) and its charts into ``out``; returns the report's path."""
    if not runs:
        raise ValueError("a report needs at least one result file")
    summaries = [summarize(run.results, _unique_label(run, runs)) for run in runs]
    out.mkdir(parents=True, exist_ok=True)
    _charts(summaries, out)
    tables = _tables(runs, summaries)
    title = title or "Evaluation results"
    if html:
        path, text = out / "report.html", _html(title, tables, runs, summaries)
    else:
        path, text = out / "report.md", _markdown(title, tables, runs, summaries)
    path.write_text(text, encoding="utf-8")
    return path


def _unique_label(run: ResultFile, runs: Sequence[ResultFile]) -> str:
    # two runs of the same configuration (e.g. a rerun) would share a label: add the file name
    same = [other for other in runs if other.label == run.label]
    return run.label if len(same) == 1 else f"{run.label} ({run.path.stem})"


def _charts(summaries: list[Summary], out: Path) -> None:
    labels = [s.label for s in summaries]
    grouped_bars(
        out / "parsability.png",
        title="Parsability",
        ylabel="parsable outputs (%)",
        groups=labels,
        series={"parsable %": [s.overall.parsability for s in summaries]},
        ymax=100,
    )
    grouped_bars(
        out / "score.png",
        title="Evaluation score",
        ylabel="mean score",
        groups=labels,
        series={"mean score": [s.overall.mean_score for s in summaries]},
        ymax=1,
    )
    for key, chart, horizontal in (
        ("categories", "score_by_category.png", False),
        ("subcategories", "score_by_subcategory.png", True),
    ):
        names = list(dict.fromkeys(n for s in summaries for n in getattr(s, key)))
        series = {s.label: [_mean(getattr(s, key), n) for n in names] for s in summaries}
        per_group_chart(out / chart, title=f"Evaluation score per {key[:-3]}y", groups=names,
                        series=series, horizontal=horizontal)  # fmt: skip


def _mean(groups: dict, name: str) -> float:
    return groups[name].mean_score if name in groups else 0.0


def _tables(runs: Sequence[ResultFile], summaries: list[Summary]) -> dict[str, list[list[str]]]:
    overview = [["run", "items", "parsable %", "mean score", "generation s", "prompts/min", "all done"]]
    for run, s in zip(runs, summaries, strict=True):
        rate = 60 * len(run.results) / run.generation_seconds if run.generation_seconds else 0.0
        items = f"{s.overall.count} of {run.available or run.planned}"
        overview.append([s.label, items, f"{s.overall.parsability:.1f}",
                         f"{s.overall.mean_score:.3f}", f"{run.generation_seconds:.0f}", f"{rate:.1f}",
                         "yes" if _finished(run) else "no"])  # fmt: skip
    tables = {"Overview": overview}
    for key, heading in (("categories", "Category"), ("subcategories", "Subcategory")):
        names = list(dict.fromkeys(n for s in summaries for n in getattr(s, key)))
        rows = [[heading.lower(), *(f"{s.label}: score (parsable % of n)" for s in summaries)]]
        rows += [[name, *(_cell(getattr(s, key), name) for s in summaries)] for name in names]
        tables[f"Per {heading.lower()}"] = rows
    return tables


def _finished(run: ResultFile) -> bool:
    # a --limit run is complete once its limit is reached; the report asks about the whole selection
    return run.complete and len(run.done_ids) >= (run.available or run.planned)


def _cell(groups: dict, name: str) -> str:
    if name not in groups:
        return "-"
    group = groups[name]
    return f"{group.mean_score:.3f} ({group.parsability:.0f} % of {group.count})"


def _samples(run: ResultFile) -> list[tuple[str, str]]:
    chosen = run.results[:3]
    return [(r.id, r.output[:_SAMPLE_CHARS] + ("…" if len(r.output) > _SAMPLE_CHARS else "")) for r in chosen]


def _markdown(title: str, tables: dict, runs: Sequence[ResultFile], summaries: list[Summary]) -> str:
    lines = [f"# {title}", "", _intro(runs), ""]
    for heading, rows in tables.items():
        lines += [f"## {heading}", "", _md_table(rows), ""]
    lines += ["## Charts", ""]
    lines += [f"![{caption}]({name})\n\n*{caption}.*\n" for name, caption in CHARTS.items()]
    lines += ["## Sample outputs (the first three items of each run)", ""]
    for run, s in zip(runs, summaries, strict=True):
        lines += [f"**{s.label}**", ""]
        lines += [f"- `{item}`: `{_code(text)}`" for item, text in _samples(run)] + [""]
    return "\n".join(lines)


def _code(text: str) -> str:
    # inline code cannot hold a backtick or a line break
    return text.replace("`", "'").replace("\n", " ")


def _md_table(rows: list[list[str]]) -> str:
    head, *body = rows
    rule = ["---"] + ["---:"] * (len(head) - 1)
    return "\n".join("| " + " | ".join(row) + " |" for row in [head, rule, *body])


def _html(title: str, tables: dict, runs: Sequence[ResultFile], summaries: list[Summary]) -> str:
    esc = html_lib.escape
    parts = [f"<!doctype html><meta charset='utf-8'><title>{esc(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
             "td,th{border:1px solid #ccc;padding:2px 6px}table{border-collapse:collapse}</style>",
             f"<h1>{esc(title)}</h1><p>{esc(_intro(runs))}</p>"]  # fmt: skip
    for heading, (head, *body) in tables.items():
        rows = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>" for row in body)
        header = "".join(f"<th>{esc(c)}</th>" for c in head)
        parts.append(f"<h2>{esc(heading)}</h2><table><tr>{header}</tr>{rows}</table>")
    parts.append("<h2>Charts</h2>")
    parts += [f"<figure><img src='{n}' alt='{esc(c)}'><figcaption>{esc(c)}</figcaption></figure>"
              for n, c in CHARTS.items()]  # fmt: skip
    parts.append("<h2>Sample outputs</h2>")
    for run, s in zip(runs, summaries, strict=True):
        items = "".join(f"<li><code>{esc(i)}</code>: <code>{esc(t)}</code></li>" for i, t in _samples(run))
        parts.append(f"<h3>{esc(s.label)}</h3><ul>{items}</ul>")
    return "\n".join(parts) + "\n"


def _intro(runs: Sequence[ResultFile]) -> str:
    settings = {f"{k}={v}" for run in runs for k, v in run.config.items() if k in ("max_tokens", "backend")}
    return (f"{len(runs)} run(s) over the evaluation set (thesis §5.1.2), scored with the metric of §5.1.3; "
            f"unparsable outputs score 0. Settings: {', '.join(sorted(settings))}.")  # fmt: skip
