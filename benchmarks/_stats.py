"""Small helpers shared by the benchmark scripts: percentiles, medians, tables.

Nothing here times anything; the scripts measure, these helpers summarise and
print. Percentiles interpolate linearly between the closest ranks (the same
definition as ``statistics.quantiles(..., method="inclusive")`` and NumPy's
default), so the p50 of ``[1, 2, 3, 4]`` is 2.5.
"""

from __future__ import annotations

import gc
import itertools
import math
import os
import platform
import statistics
import sys
from collections.abc import Callable, Iterable, Sequence
from datetime import UTC, datetime

__all__ = [
    "TIMES",
    "Summary",
    "growth",
    "load_line",
    "machine_line",
    "median",
    "nanmedian",
    "percentile",
    "print_table",
    "quiet_gc",
    "summarize",
]


TIMES = "\u00d7"
"""The multiplication sign, for ratio columns ("growth \u00d7")."""


def percentile(data: Sequence[float], q: float, *, is_sorted: bool = False) -> float:
    """The ``q``-th percentile (0..100) of ``data``, linearly interpolated."""
    if not data:
        return math.nan
    if not 0 <= q <= 100:
        raise ValueError(f"percentile must be within 0..100, got {q}")
    values = data if is_sorted else sorted(data)
    position = (len(values) - 1) * q / 100
    low = math.floor(position)
    high = min(low + 1, len(values) - 1)
    fraction = position - low
    return values[low] + (values[high] - values[low]) * fraction


def median(data: Iterable[float]) -> float:
    """The median, or NaN for no data."""
    values = list(data)
    return statistics.median(values) if values else math.nan


def nanmedian(data: Iterable[float]) -> float:
    """The median ignoring NaN values (like NumPy's ``nanmedian``), or NaN for none left."""
    return median(v for v in data if not math.isnan(v))


class Summary:
    """Mean and percentiles of one sample (e.g. one round's latencies)."""

    __slots__ = ("count", "max", "mean", "min", "p50", "p90", "p99")

    def __init__(self, data: Sequence[float]) -> None:
        values = sorted(data)
        self.count = len(values)
        self.mean = math.fsum(values) / len(values) if values else math.nan
        self.p50 = percentile(values, 50, is_sorted=True)
        self.p90 = percentile(values, 90, is_sorted=True)
        self.p99 = percentile(values, 99, is_sorted=True)
        self.min = values[0] if values else math.nan
        self.max = values[-1] if values else math.nan

    def __repr__(self) -> str:
        return f"Summary(n={self.count}, mean={self.mean:.3g}, p50={self.p50:.3g}, p99={self.p99:.3g})"


def summarize(data: Sequence[float]) -> Summary:
    """:class:`Summary` of ``data``."""
    return Summary(data)


def growth(values: Sequence[float]) -> list[float]:
    """Ratio of each value to the one before it (NaN for the first)."""
    out = [math.nan]
    for before, after in itertools.pairwise(values):
        out.append(after / before if before > 0 else math.nan)
    return out


class quiet_gc:
    """Collect garbage before a measurement; optionally keep the collector off during it."""

    def __init__(self, disable: bool = False) -> None:
        self.disable = disable
        self._was_enabled = gc.isenabled()

    def __enter__(self) -> quiet_gc:
        gc.collect()
        if self.disable:
            gc.disable()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.disable and self._was_enabled:
            gc.enable()


def machine_line() -> str:
    """Date, CPU count and Python version, for the head of a report."""
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    return (
        f"{now} | nproc={os.cpu_count()} | Python {platform.python_version()} "
        f"({sys.implementation.name}) | {platform.system()} {platform.machine()}"
    )


def load_line(when: str) -> str:
    """The load average, for the head and the foot of a report (the machines are shared)."""
    return f"load average (1, 5, 15 min) at {when}: " + "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


Cell = str | int | float | None


def _format(value: Cell, spec: str | Callable[[Cell], str] | None) -> str:
    if value is None:
        return "-"
    if callable(spec):
        return spec(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        return format(value, spec or ".3g")
    if spec and isinstance(value, int):
        return format(value, spec)
    return str(value)


def print_table(
    headers: Sequence[str],
    rows: Iterable[Sequence[Cell]],
    *,
    title: str = "",
    formats: Sequence[str | Callable[[Cell], str] | None] | None = None,
    file=None,
) -> None:
    """Print ``rows`` as an aligned plain-text (Markdown-compatible) table.

    ``formats`` gives one format spec per column (``".1f"``, ``","`` ...) or
    ``None`` for the default (floats with 3 significant digits).
    """
    out = file or sys.stdout
    specs = list(formats or [None] * len(headers))
    cells = [[_format(value, specs[i]) for i, value in enumerate(row)] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    numeric = [all(_looks_numeric(r[i]) for r in cells) and bool(cells) for i in range(len(headers))]

    def line(values: Sequence[str]) -> str:
        parts = [v.rjust(w) if num else v.ljust(w) for v, w, num in zip(values, widths, numeric, strict=True)]
        return "| " + " | ".join(parts) + " |"

    if title:
        print(f"\n{title}", file=out)
    print(line(headers), file=out)
    rule = [("-" * (w + 1) + ":") if num else ("-" * (w + 2)) for w, num in zip(widths, numeric, strict=True)]
    print("|" + "|".join(rule) + "|", file=out)
    for row in cells:
        print(line(row), file=out)
    out.flush()


def _looks_numeric(text: str) -> bool:
    stripped = text.replace(",", "").replace(TIMES, "").replace("%", "").strip()
    if stripped in ("-", ""):
        return True
    try:
        float(stripped)
    except ValueError:
        return False
    return True
