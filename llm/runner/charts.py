"""The charts of the reports (matplotlib, saved as PNG), all readable at page width.

Every chart is at most :data:`MAX_WIDTH_IN` inches wide at :data:`DPI` (about
1,500 px), however many runs or groups it shows: few runs are grouped bars
(thesis figures 5.3-5.6), many runs over many groups a heatmap with the value
in each cell (:func:`heatmap`), so ten runs over eight categories stay one
readable figure instead of eighty thin bars. :func:`lines` draws a score
over a numeric axis (the temperature study, figure 5.29).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["DPI", "MAX_WIDTH_IN", "grouped_bars", "heatmap", "lines", "per_group_chart"]

#: Resolution of every saved chart.
DPI = 110
#: Widest chart in inches (1,540 px at :data:`DPI`).
MAX_WIDTH_IN = 14.0
#: More series than this over several groups become a heatmap (:func:`per_group_chart`).
MAX_BAR_SERIES = 3


def grouped_bars(
    path: Path,
    *,
    title: str,
    ylabel: str,
    groups: Sequence[str],
    series: dict[str, Sequence[float]],
    ymax: float,
    horizontal: bool = False,
) -> Path:
    """Save a bar chart: for each group one bar per series (labelled with its value); returns ``path``."""
    plt = _pyplot()
    count = max(len(series), 1)
    width = 0.8 / count
    size = (8, min(18.0, max(3.0, 0.45 * len(groups) * max(1, count / 2) + 1.5))) if horizontal else (
        min(MAX_WIDTH_IN, max(6.0, 1.1 * len(groups) * max(1, count / 2) + 2)), 4.8)  # fmt: skip
    figure, axes = plt.subplots(figsize=size)
    for index, (name, values) in enumerate(series.items()):
        offsets = [g + (index - (count - 1) / 2) * width for g in range(len(groups))]
        draw = axes.barh if horizontal else axes.bar
        bars = draw(offsets, values, width, label=name)
        axes.bar_label(bars, fmt="%.2f" if ymax <= 1 else "%.0f", fontsize=7, padding=2)
    _axes(axes, groups, ylabel, ymax, horizontal)
    axes.set_title(title)
    if len(series) > 1:
        axes.legend(fontsize=8, loc="best")
    return _save(plt, figure, path)


def heatmap(
    path: Path,
    *,
    title: str,
    rows: Sequence[str],
    columns: Sequence[str],
    values: Sequence[Sequence[float | None]],
    vmin: float = 0.0,
    vmax: float = 1.0,
    diverging: bool = False,
) -> Path:
    """Save a table of coloured cells (rows x columns) with each value written in it; None is blank.

    ``diverging`` centres the colours on 0 (differences: red worse, blue better).
    """
    import numpy as np

    plt = _pyplot()
    grid = np.array([[np.nan if v is None else v for v in row] for row in values], dtype=float)
    width = min(MAX_WIDTH_IN, max(6.0, 0.95 * len(columns) + 3.5))
    height = min(18.0, max(2.6, 0.38 * len(rows) + 2.2))
    figure, axes = plt.subplots(figsize=(width, height))
    cmap = plt.get_cmap("RdBu" if diverging else "viridis").with_extremes(bad="#eeeeee")
    image = axes.imshow(grid, cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
    if len(columns) > 10:  # many columns: slanted single-line names instead of wrapped ones overlapping
        axes.set_xticks(range(len(columns)), columns, fontsize=8, rotation=40, ha="right")
    else:
        axes.set_xticks(range(len(columns)), [_wrap(c, 14) for c in columns], fontsize=8)
    axes.set_yticks(range(len(rows)), [_wrap(r, 40) for r in rows], fontsize=8)
    middle = (vmin + vmax) / 2
    for (r, c), value in np.ndenumerate(grid):
        if not np.isnan(value):
            light = abs(value - middle) > 0.3 * (vmax - vmin) if diverging else value < middle
            axes.text(c, r, f"{value:.2f}", ha="center", va="center", fontsize=7,
                      color="white" if light else "black")  # fmt: skip
    figure.colorbar(image, ax=axes, fraction=0.03, pad=0.02)
    axes.set_title(title)
    return _save(plt, figure, path)


def per_group_chart(
    path: Path, *, title: str, groups: Sequence[str], series: dict[str, Sequence[float]], horizontal: bool
) -> Path:
    """Mean score per group for each run: grouped bars for a few runs, a heatmap (runs x groups) for more."""
    if len(series) <= MAX_BAR_SERIES:
        return grouped_bars(path, title=title, ylabel="mean score", groups=groups, series=series, ymax=1,
                            horizontal=horizontal)  # fmt: skip
    return heatmap(path, title=title, rows=list(series), columns=groups,
                   values=[list(v) for v in series.values()])  # fmt: skip


def lines(
    path: Path,
    *,
    title: str,
    xlabel: str,
    ylabel: str,
    x: Sequence[float],
    series: dict[str, Sequence[float]],
    references: dict[str, float] | None = None,
    ymax: float | None = 1.0,
) -> Path:
    """Save one line per series over ``x`` (with markers) and dashed horizontal ``references``."""
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(7, 4))
    for name, values in series.items():
        axes.plot(list(x), list(values), marker="o", label=name)
    for name, value in (references or {}).items():
        axes.axhline(value, linestyle="--", linewidth=1, color="grey")
        axes.annotate(name, (x[0], value), textcoords="offset points", xytext=(2, 3), fontsize=7)
    axes.set(xlabel=xlabel, ylabel=ylabel, title=title, xticks=list(x))
    if ymax is not None:
        axes.set_ylim(0, ymax)
    axes.legend(fontsize=8, loc="best")
    axes.grid(alpha=0.3)
    return _save(plt, figure, path)


def _axes(axes: Any, groups: Sequence[str], ylabel: str, ymax: float, horizontal: bool) -> None:
    names = [_wrap(group, 18) for group in groups]
    limit = ymax * 1.12  # room for the value labels
    if horizontal:
        axes.set_yticks(range(len(groups)), names, fontsize=8)
        axes.invert_yaxis()  # first group on top, like a table
        axes.set_xlim(0, limit)
        axes.set_xlabel(ylabel)
    else:
        axes.set_xticks(range(len(groups)), names, fontsize=8)
        axes.set_ylim(0, limit)
        axes.set_ylabel(ylabel)


def _wrap(text: str, width: int) -> str:
    return "\n".join(textwrap.wrap(text, width)) or text


def _save(plt: Any, figure: Any, path: Path) -> Path:
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI)
    plt.close(figure)
    return path


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # files only: no display on a server
    import matplotlib.pyplot as plt

    return plt
