"""The few-shot search of thesis §5.2.3: single shots, the 24 multi-shot sets, the recency-bias pairs.

1. Every candidate alone appended to the system prompt (the single-shot
   analysis), against the same prompt without examples.
2. The candidates sorted by that score, best first (ties keep the pool's
   order), and the thesis' 24 sets of indices into that order: lengths 2-5
   at index offsets 0, 1 and 2 between neighbours (strides 1, 2, 3:
   ``[0,1]``, ``[0,2,4]``, ``[0,3,6,9]`` ...), each ascending and reversed
   (``[4,2,0]``, the thesis' example).
3. The best of the 24 is the model's few-shot set; ascending minus
   descending gives the recency bias (figure 5.23).

Every evaluation is an ordinary resumable result file of the runner
(``runs/<key>.json``), so a search that stops resumes where it stopped.
"""

from __future__ import annotations

import json
import statistics
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ..backends import Backend
from ..evalset import EvalItem
from ..runner.aggregate import summarize
from ..runner.config import RunConfig
from ..runner.results import ResultFile
from ..runner.runner import run_evaluation
from .pool import load_pool

__all__ = [
    "BEST_SET_FILE",
    "SEARCH_FILE",
    "SET_LENGTHS",
    "STRIDES",
    "FewShotSet",
    "multi_shot_sets",
    "run_fewshot_search",
    "single_shot_order",
]

#: Set lengths of the multi-shot analysis (two to five examples, the thesis' maximum).
SET_LENGTHS = (2, 3, 4, 5)
#: Distances between neighbouring indices: offset 0, 1 and 2.
STRIDES = (1, 2, 3)
SEARCH_FILE = "search.json"
BEST_SET_FILE = "best-set.json"


@dataclass(frozen=True)
class FewShotSet:
    """One multi-shot set: indices into the single-shot order and the candidate ids they pick."""

    indices: tuple[int, ...]
    """Positions in the single-shot order (0 = the best single example)."""
    ids: tuple[str, ...]
    """The candidates, in prompt order."""
    stride: int
    """Distance between neighbouring indices (1: offset 0)."""

    @property
    def descending(self) -> bool:
        """The reversed variant (the best example last, nearest the request)."""
        return self.indices[0] > self.indices[-1]

    @property
    def key(self) -> str:
        """Name of its result file and table row, e.g. ``set-4-2-0``."""
        return "set-" + "-".join(map(str, self.indices))


def single_shot_order(scores: dict[str, float], baseline_order: Sequence[str]) -> list[str]:
    """Candidate ids by single-shot score, best first; ties keep ``baseline_order`` (the pool's)."""
    position = {cid: i for i, cid in enumerate(baseline_order)}
    return sorted(scores, key=lambda cid: (-scores[cid], position[cid]))


def multi_shot_sets(order: Sequence[str]) -> list[FewShotSet]:
    """The thesis' sets over ``order`` (24 for 16 candidates): ascending, then each reversed."""
    sets = []
    for stride in STRIDES:
        for length in SET_LENGTHS:
            indices = tuple(i * stride for i in range(length))
            if indices[-1] >= len(order):
                continue  # a small pool cannot reach this far
            for chosen in (indices, indices[::-1]):
                sets.append(FewShotSet(chosen, tuple(order[i] for i in chosen), stride))
    return sets


async def run_fewshot_search(
    base: RunConfig,
    out_dir: Path,
    backend: Backend,
    *,
    progress: bool = False,
    items: Sequence[EvalItem] | None = None,
) -> dict[str, Any]:
    """Run (or resume) the search with ``base``'s prompt and items; writes and returns ``search.json``.

    ``base.fewshot`` is ignored: the search chooses the examples. ``items``
    replaces the packaged set (tests).
    """
    pool = [c.id for c in load_pool()]
    runs_dir = out_dir / "runs"
    bar = tqdm(
        total=1 + len(pool) + 24, desc="few-shot search", unit="run", file=sys.stderr, disable=not progress
    )

    async def evaluate(key: str, ids: tuple[str, ...]) -> ResultFile:
        config = replace(base, output=runs_dir / f"{key}.json", fewshot=ids)
        result = await run_evaluation(config, backend, items=items)
        bar.update()
        return result

    try:
        zero = await evaluate("none", ())
        single = {cid: await evaluate(f"single-{cid}", (cid,)) for cid in pool}
        order = single_shot_order({cid: _mean(r) for cid, r in single.items()}, pool)
        sets = multi_shot_sets(order)
        bar.total = 1 + len(pool) + len(sets)
        multi = [(s, await evaluate(s.key, s.ids)) for s in sets]
    finally:
        bar.close()
    record = _record(base, zero, single, order, multi)
    _write(out_dir / SEARCH_FILE, record)
    best = record["best"]
    name = f"{Path(base.model or 'SmolLM2-135M').name}-{base.prompt}-best"
    _write(
        out_dir / BEST_SET_FILE,
        {
            "name": name,
            "examples": best["ids"],
            "score": best["score"],
            "baseline": record["zero_shot"]["score"],
        },
    )
    return record


def _record(
    base: RunConfig,
    zero: ResultFile,
    single: dict[str, ResultFile],
    order: list[str],
    multi: list[tuple[FewShotSet, ResultFile]],
) -> dict[str, Any]:
    sets = [_set_row(s, result) for s, result in multi]
    best = max(sets, key=lambda row: row["score"])  # max keeps the first of equal scores
    by_key = {row["key"]: row for row in sets}
    recency = []
    for row in sets:
        if not row["descending"]:
            reverse = by_key["set-" + "-".join(map(str, row["indices"][::-1]))]
            recency.append(
                {
                    "ascending": row["key"],
                    "descending": reverse["key"],
                    "length": row["length"],
                    "stride": row["stride"],
                    "difference": round(row["score"] - reverse["score"], 6),
                }
            )
    return {
        "format": "txrobot-fewshot-search",
        "config": base.identity(),
        "items": len(zero.results),
        "zero_shot": _summary(zero),
        "single_shot": [{"id": cid, **_summary(single[cid])} for cid in order],
        "order": order,
        "sets": sets,
        "per_length": {
            str(n): statistics.fmean(r["score"] for r in sets if r["length"] == n)
            for n in sorted({r["length"] for r in sets})
        },
        "recency": recency,
        "best": best,
        "helps": best["score"] > _mean(zero),
    }


def _set_row(chosen: FewShotSet, result: ResultFile) -> dict[str, Any]:
    return {
        "key": chosen.key,
        "indices": list(chosen.indices),
        "ids": list(chosen.ids),
        "length": len(chosen.ids),
        "stride": chosen.stride,
        "descending": chosen.descending,
        **_summary(result),
    }


def _summary(result: ResultFile) -> dict[str, Any]:
    summary = summarize(result.results)
    return {
        "score": round(summary.overall.mean_score, 6),
        "parsability": round(summary.overall.parsability, 3),
        "categories": {name: round(g.mean_score, 6) for name, g in summary.categories.items()},
        "file": str(result.path),
    }


def _mean(result: ResultFile) -> float:
    return summarize(result.results).overall.mean_score


def _write(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".tmp")
    temporary.write_text(json.dumps(data, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    temporary.replace(path)
