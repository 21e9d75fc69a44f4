"""The difference between two runs on the items both have results for.

:func:`compare_results` gives it per category (and overall); :func:`compare_answers` item by item,
the check that two engines (or two builds of one) give the same greedy answers, with each
difference listed and both of its scores.
"""

from __future__ import annotations

from dataclasses import dataclass

from .aggregate import Group, summarize
from .results import ItemResult, ResultFile

__all__ = [
    "AnswerCheck",
    "AnswerDifference",
    "Comparison",
    "Row",
    "compare_answers",
    "compare_results",
    "format_answer_check",
    "format_comparison",
]


@dataclass(frozen=True)
class Row:
    """One line of a comparison."""

    name: str
    """"Overall" or a category."""
    a: Group
    """The figures of run A."""
    b: Group
    """The figures of run B."""

    @property
    def score_delta(self) -> float:
        """B's mean score minus A's."""
        return self.b.mean_score - self.a.mean_score

    @property
    def parsability_delta(self) -> float:
        """B's parsability minus A's, in percentage points."""
        return self.b.parsability - self.a.parsability


@dataclass(frozen=True)
class Comparison:
    """Run A against run B."""

    a_label: str
    """A's name."""
    b_label: str
    """B's name."""
    common: int
    """Items with a result in both (the figures are over these only)."""
    only_a: int
    """Items only A has (left out)."""
    only_b: int
    """Items only B has (left out)."""
    rows: list[Row]
    """Overall first, then the categories."""


def compare_results(a: ResultFile, b: ResultFile) -> Comparison:
    """Compare ``b`` to ``a`` over the items both hold, so a partial run is compared fairly."""
    common = a.done_ids & b.done_ids
    summary_a = summarize([r for r in a.results if r.id in common], a.label)
    summary_b = summarize([r for r in b.results if r.id in common], b.label)
    rows = [Row("Overall", summary_a.overall, summary_b.overall)]
    rows += [Row(name, group, summary_b.categories[name]) for name, group in summary_a.categories.items()]
    return Comparison(a.label, b.label, len(common), len(a.done_ids - common), len(b.done_ids - common), rows)


def format_comparison(comparison: Comparison) -> str:
    """A markdown table: per row A's and B's mean score and parsability, and B - A."""
    lines = [
        f"A: {comparison.a_label}",
        f"B: {comparison.b_label}",
        f"items compared: {comparison.common}"
        + (f" (left out: {comparison.only_a} only in A, {comparison.only_b} only in B)"
           if comparison.only_a or comparison.only_b else ""),
        "",
        "| category | n | score A | score B | Δ score | parsable A % | parsable B % | Δ pp |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]  # fmt: skip
    for row in comparison.rows:
        lines.append(
            f"| {row.name} | {row.a.count} | {row.a.mean_score:.3f} | {row.b.mean_score:.3f} "
            f"| {row.score_delta:+.3f} | {row.a.parsability:.1f} | {row.b.parsability:.1f} "
            f"| {row.parsability_delta:+.1f} |"
        )
    return "\n".join(lines)


@dataclass(frozen=True)
class AnswerDifference:
    """One item whose two answers differ."""

    a: ItemResult
    """Run A's result for it."""
    b: ItemResult
    """Run B's result for it."""

    @property
    def score_delta(self) -> float:
        """B's score minus A's."""
        return self.b.score - self.a.score


@dataclass(frozen=True)
class AnswerCheck:
    """Run A's answers against run B's, item by item."""

    a_label: str
    """A's name."""
    b_label: str
    """B's name."""
    common: int
    """Items with a result in both."""
    differences: list[AnswerDifference]
    """The items whose answers are not the same text, in A's order."""

    @property
    def identical(self) -> int:
        """Items with the same answer, character for character."""
        return self.common - len(self.differences)


def compare_answers(a: ResultFile, b: ResultFile) -> AnswerCheck:
    """The items both runs answered whose answers differ (verbatim: greedy answers must be equal)."""
    by_id = {result.id: result for result in b.results}
    common = [result for result in a.results if result.id in by_id]
    differences = [AnswerDifference(r, by_id[r.id]) for r in common if r.output != by_id[r.id].output]
    return AnswerCheck(a.label, b.label, len(common), differences)


def format_answer_check(check: AnswerCheck) -> str:
    """The count of identical answers, then each difference with both answers and both scores."""
    higher = sum(1 for d in check.differences if d.score_delta > 0)
    lower = sum(1 for d in check.differences if d.score_delta < 0)
    lines = [
        f"identical answers: {check.identical} of {check.common}",
        f"different: {len(check.differences)} (B scores higher on {higher}, lower on {lower}, "
        f"the same on {len(check.differences) - higher - lower})",
    ]
    if not check.differences:
        return "\n".join(lines)
    lines += [
        "",
        "| item | category | score A | score B | answer A | answer B |",
        "|---|---|---:|---:|---|---|",
    ]  # fmt: skip
    for d in check.differences:
        lines.append(
            f"| {d.a.id} | {d.a.category} | {d.a.score:.3f} | {d.b.score:.3f} "
            f"| {_cell(d.a.output)} | {_cell(d.b.output)} |"
        )
    return "\n".join(lines)


def _cell(text: str) -> str:
    """``text`` as one markdown table cell: code, its pipes and line breaks escaped."""
    return "`" + text.replace("|", "\\|").replace("\n", " ") + "`" if text else "(empty)"
