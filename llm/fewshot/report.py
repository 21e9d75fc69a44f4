"""The few-shot search's tables and figures (thesis figures A.1, 5.20-5.25), as report sections."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..runner._document import Document
from ..runner.charts import grouped_bars, heatmap, lines
from .pool import load_pool

__all__ = ["add_fewshot_sections", "write_fewshot_report"]


def write_fewshot_report(record: dict[str, Any], out: Path) -> tuple[Path, Path]:
    """``report.md`` and ``report.html`` of a search record (``search.json``) with its figures in ``out``."""
    document = Document("Few-shot examples (thesis §5.2.3)")
    add_fewshot_sections(document, record, out, "")
    return document.write(out)


def add_fewshot_sections(document: Document, record: dict[str, Any], folder: Path, prefix: str) -> None:
    """Add the search's sections to ``document``; figures go to ``folder`` (``prefix`` + name in links)."""
    zero = record["zero_shot"]["score"]
    names = {c.id: c.name for c in load_pool()}
    document.heading("Few-shot examples (§5.2.3)")
    document.text(
        f"{len(record['single_shot'])} candidate examples, each appended alone to the system prompt, then "
        f"the thesis' {len(record['sets'])} multi-shot sets built from their order; {record['items']} "
        f"item(s) per evaluation. Without examples: {zero:.3f}. Best set: {', '.join(record['best']['ids'])} "
        f"({record['best']['score']:.3f}, {record['best']['score'] - zero:+.3f})"
        + ("." if record["helps"] else "; it does not beat the prompt without examples.")
    )
    document.heading("Single shots", 3)
    rows = [["rank", "example", "id", "score", "vs no example"]]
    rows += [
        [str(i), names[r["id"]], r["id"], f"{r['score']:.3f}", f"{r['score'] - zero:+.3f}"]
        for i, r in enumerate(record["single_shot"])
    ]
    document.table(rows)
    document.heading("Multi-shot sets", 3)
    rows = [["set (indices)", "examples", "length", "offset", "order", "score", "vs no example"]]
    rows += [
        [
            r["key"],
            ", ".join(r["ids"]),
            str(r["length"]),
            str(r["stride"] - 1),
            "descending" if r["descending"] else "ascending",
            f"{r['score']:.3f}",
            f"{r['score'] - zero:+.3f}",
        ]
        for r in record["sets"]
    ]
    document.table(rows)
    document.heading("Per set length and per order", 3)
    document.table([["length", "mean score"]] + [[n, f"{v:.3f}"] for n, v in record["per_length"].items()])
    rows = [["ascending", "descending", "ascending - descending"]]
    rows += [[r["ascending"], r["descending"], f"{r['difference']:+.3f}"] for r in record["recency"]]
    document.table(rows)
    document.heading("Per category: best set against no examples", 3)
    categories = list(record["zero_shot"]["categories"])
    best = record["best"]["categories"]
    rows = [["category", "no examples", "best set", "difference"]]
    rows += [
        [
            c,
            f"{record['zero_shot']['categories'][c]:.3f}",
            f"{best[c]:.3f}",
            f"{best[c] - record['zero_shot']['categories'][c]:+.3f}",
        ]
        for c in categories
    ]
    document.table(rows)
    for name, caption in _figures(record, folder, names):
        document.figure(prefix + name, caption)


def _figures(record: dict[str, Any], folder: Path, names: dict[str, str]) -> list[tuple[str, str]]:
    zero = record["zero_shot"]["score"]
    single = record["single_shot"]
    grouped_bars(
        folder / "fewshot_single.png",
        title="Single-shot examples against no example",
        ylabel="score difference",
        groups=[f"{names[r['id']]} ({r['id']})" for r in single],
        series={"difference": [r["score"] - zero for r in single]},
        ymax=1,
        horizontal=True,
    )
    heatmap(
        folder / "fewshot_sets.png",
        title="Score of every multi-shot set",
        rows=[f"{r['key']} ({', '.join(r['ids'])})" for r in record["sets"]],
        columns=["score"],
        values=[[r["score"]] for r in record["sets"]],
    )
    lengths = list(record["per_length"])
    lines(
        folder / "fewshot_length.png",
        title="Mean score per set length",
        xlabel="examples in the set",
        ylabel="mean score",
        x=[int(n) for n in lengths],
        series={"mean": list(record["per_length"].values())},
        references={"no examples": zero},
    )
    grouped_bars(
        folder / "fewshot_recency.png",
        title="Ascending minus descending order (recency bias)",
        ylabel="score difference",
        groups=[r["ascending"] for r in record["recency"]],
        series={"asc - desc": [r["difference"] for r in record["recency"]]},
        ymax=1,
    )
    categories = list(record["zero_shot"]["categories"])
    best = record["best"]["categories"]
    heatmap(
        folder / "fewshot_best_by_category.png",
        title="Best set minus no examples, per category",
        rows=[f"best set {', '.join(record['best']['ids'])}"],
        columns=categories,
        values=[[best[c] - record["zero_shot"]["categories"][c] for c in categories]],
        vmin=-1,
        vmax=1,
        diverging=True,
    )
    return [
        (
            "fewshot_single.png",
            "Single-shot analysis (thesis figure A.1): each candidate's score alone in "
            "the system prompt minus the score without examples, best first",
        ),
        (
            "fewshot_sets.png",
            "Every multi-shot set's mean score (figure 5.21); a set's indices point into "
            "the single-shot order, 0 being the best single example",
        ),
        ("fewshot_length.png", "Mean score of the sets of each length (figure 5.22); dashed: no examples"),
        (
            "fewshot_recency.png",
            "Each ascending set's score minus its reversed set's (figure 5.23): above 0, "
            "the best example first does better",
        ),
        (
            "fewshot_best_by_category.png",
            "The best set's score minus the score without examples in each "
            "category (figures 5.24-5.25): blue better, red worse",
        ),
    ]
