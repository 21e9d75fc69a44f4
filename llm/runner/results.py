"""The result file of a run: one JSON document, rewritten atomically as results arrive.

Layout (``format`` ``txrobot-eval-results``, ``version`` 1)::

    {"format": "txrobot-eval-results", "version": 1,
     "label": "SmolLM2-135M default outlines_core",
     "config": {...every RunConfig field...},
     "evalset_sha256": "...",           # of the packaged set, so a changed set is noticed
     "schema_sha256": "..." | null,     # of the guide's JSON schema (null: unguided); absent in old files
     "planned": 133,                    # items selected when the run last started (after --limit)
     "available": 133,                  # items the filters select before --limit
     "started": "...", "updated": "...", "complete": false,
     "generation_seconds": 12.3,        # backend time summed over the batches
     "results": [{"id", "category", "subcategory", "output", "parsed", "error", "score",
                  "seconds"}, ...]}

The file is written to a temporary sibling and renamed over the old one
(``os.replace``), so after a crash it is the last complete state, never half a
document: every result in it stays valid.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from .exceptions import ResultFileError

__all__ = ["FORMAT", "VERSION", "ItemResult", "ResultFile", "load_results"]

FORMAT = "txrobot-eval-results"
VERSION = 1

_MODE = 0o644

_RESULT_KEYS = ("id", "category", "subcategory", "output", "parsed", "error", "score", "seconds")


@dataclass(frozen=True)
class ItemResult:
    """The outcome for one item."""

    id: str
    """The evaluation item's id."""
    category: str
    """Its top-level category."""
    subcategory: str
    """Its subcategory."""
    output: str
    """What the model wrote, verbatim."""
    parsed: bool
    """Whether the output parses as a response of the vocabulary."""
    error: str | None
    """Why it does not parse (the parser's reason), or None."""
    score: float
    """The metric against the label (0 when it does not parse)."""
    seconds: float
    """The backend time of its batch divided by the batch's size (plus its correction turns' share)."""
    attempts: int = 1
    """Answers generated for it: 1, or more where self-correction asked again (absent in older files)."""


@dataclass
class ResultFile:
    """A run's header and its results so far."""

    path: Path
    """Where the file lives."""
    config: dict[str, Any]
    """The run configuration (:meth:`RunConfig.to_json`)."""
    label: str
    """Short name of the run for reports."""
    evalset_sha256: str
    """Digest of the evaluation set the run used."""
    schema_sha256: str | None = None
    """Digest of the guide's JSON schema (None: unguided, or a file from before it was recorded)."""
    planned: int = 0
    """Items selected when the run last started (after ``--limit``)."""
    available: int = 0
    """Items the filters select before ``--limit`` (the whole set: 133)."""
    started: str = field(default_factory=lambda: _now())
    """When the run first started (UTC, ISO 8601)."""
    updated: str = field(default_factory=lambda: _now())
    """When the file was last written."""
    complete: bool = False
    """Whether every planned item has a result."""
    generation_seconds: float = 0.0
    """Backend time summed over all batches (all sessions of a resumed run)."""
    results: list[ItemResult] = field(default_factory=list)
    """One per finished item, in the order they finished."""

    @property
    def done_ids(self) -> set[str]:
        """The ids that have a result."""
        return {result.id for result in self.results}

    def save(self) -> None:
        """Write the whole file atomically (temporary sibling, then rename)."""
        self.updated = _now()
        document = {"format": FORMAT, "version": VERSION, **_header(self)}
        document["results"] = [asdict(result) for result in self.results]
        text = json.dumps(document, ensure_ascii=False, indent=1)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
        try:
            os.fchmod(handle, _MODE)  # mkstemp makes it private; a result file is a normal file
            with os.fdopen(handle, "w", encoding="utf-8") as out:
                out.write(text + "\n")
                out.flush()
                os.fsync(out.fileno())
            os.replace(temporary, self.path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise


def load_results(path: str | os.PathLike[str]) -> ResultFile:
    """Read a result file; raises :class:`ResultFileError` saying what is wrong with it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ResultFileError(f"{path}: no such result file", path=str(path)) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultFileError(f"{path}: cannot read: {exc}", path=str(path)) from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ResultFileError(
            f"{path}: not JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})", path=str(path)
        ) from exc
    return _from_json(data, path)


def _from_json(data: Any, path: Path) -> ResultFile:
    where = str(path)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ResultFileError(
            f"{path}: not a txrobot evaluation result file (no format {FORMAT!r})", path=where
        )
    if data.get("version") != VERSION:
        raise ResultFileError(
            f"{path}: result format version {data.get('version')!r}, this txrobot reads {VERSION}",
            path=where,
        )
    try:
        results = [_result(entry) for entry in data["results"]]
        return ResultFile(
            path=path,
            config=dict(data["config"]),
            label=str(data["label"]),
            evalset_sha256=str(data["evalset_sha256"]),
            schema_sha256=None if data.get("schema_sha256") is None else str(data["schema_sha256"]),
            planned=int(data["planned"]),
            available=int(data.get("available", data["planned"])),  # absent in the first files
            started=str(data["started"]),
            updated=str(data["updated"]),
            complete=bool(data["complete"]),
            generation_seconds=float(data["generation_seconds"]),
            results=results,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ResultFileError(f"{path}: malformed result file: {exc!r}", path=where) from exc


def _result(entry: Any) -> ItemResult:
    if not isinstance(entry, dict) or set(entry) - {"attempts"} != set(_RESULT_KEYS):
        raise ValueError(f"a result needs exactly the keys {', '.join(_RESULT_KEYS)}: {entry!r:.200}")
    return ItemResult(
        id=str(entry["id"]),
        category=str(entry["category"]),
        subcategory=str(entry["subcategory"]),
        output=str(entry["output"]),
        parsed=bool(entry["parsed"]),
        error=None if entry["error"] is None else str(entry["error"]),
        score=float(entry["score"]),
        seconds=float(entry["seconds"]),
        attempts=int(entry.get("attempts", 1)),
    )


def _header(result_file: ResultFile) -> dict[str, Any]:
    return {
        "label": result_file.label,
        "config": result_file.config,
        "evalset_sha256": result_file.evalset_sha256,
        "schema_sha256": result_file.schema_sha256,
        "planned": result_file.planned,
        "available": result_file.available,
        "started": result_file.started,
        "updated": result_file.updated,
        "complete": result_file.complete,
        "generation_seconds": round(result_file.generation_seconds, 3),
    }


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
