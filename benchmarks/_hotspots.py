"""cProfile hot spots: summarised in a server process, printed by the load generator."""

from __future__ import annotations

import contextlib
import cProfile
import pstats
import re
from pathlib import Path
from typing import Any

from _stats import print_table

HotSpots = dict[str, list[list[Any]]]
"""``{"own": rows, "project": rows}``, each row [function, calls, own s, own %, cumulative s]."""

_PROJECT_DIRS = ("services/", "shared/", "txrobot/", "twin/")


def hot_spots(profiler: cProfile.Profile, count: int) -> HotSpots:
    """Rows [function, calls, own s, own %, cumulative s]: the ``count`` with the most own time
    ("own"), and the project's own functions with the most cumulative time ("project")."""
    stats = pstats.Stats(profiler)
    table = stats.stats  # type: ignore[attr-defined]
    total = sum(entry[2] for entry in table.values()) or 1.0
    rows, project = [], []
    for (path, line, name), (_, calls, own, cumulative, _) in table.items():
        short = _short(path)
        row = [f"{short}:{line} {name}" if line else f"~ {name}", calls, own, 100 * own / total, cumulative]
        rows.append(row)
        if short.startswith(_PROJECT_DIRS) and not name.startswith("<"):
            project.append(row)
    rows.sort(key=lambda row: row[2], reverse=True)
    project.sort(key=lambda row: row[4], reverse=True)
    return {"own": rows[:count], "project": project[: count // 2]}


def _short(path: str) -> str:
    path = re.sub(r"^.*/site-packages/", "", path)
    path = re.sub(r"^.*/lib/python3\.\d+/", "", path)
    with contextlib.suppress(ValueError):
        return str(Path(path).resolve().relative_to(Path.cwd()))
    return path


def print_hot_spots(spots: HotSpots, title: str) -> None:
    headers = ["function", "calls", "own CPU s", "own %", "cum CPU s"]
    formats = [None, ",", ".3f", ".1f", ".3f"]
    print_table(
        headers, spots["own"], title=f"{title}; cProfile, CPU-time clock, by own time", formats=formats
    )
    print_table(
        headers,
        spots["project"],
        title="  same profile: project functions by cumulative time (coroutines: summed over resumptions)",
        formats=formats,
    )
