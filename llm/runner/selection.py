"""Which items a run evaluates: the set filtered by category, subcategory and id, then limited."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from importlib.resources import files
from pathlib import Path

from ..evalset import CATEGORIES, DATA_FILE, SUBCATEGORIES, EvalItem, load_evaluation_set
from .config import RunConfig
from .exceptions import SelectionError

__all__ = ["evalset_digest", "select_items"]


def select_items(config: RunConfig, items: Sequence[EvalItem] | None = None) -> list[EvalItem]:
    """The items ``config`` selects, in the set's order; an unknown name raises :class:`SelectionError`."""
    items = list(_load(config) if items is None else items)
    _check_known("category", config.categories, CATEGORIES)
    _check_known("subcategory", config.subcategories, tuple(SUBCATEGORIES))
    _check_known("id", config.ids, tuple(item.id for item in items))
    chosen = [
        item
        for item in items
        if (not config.categories or item.category in config.categories)
        and (not config.subcategories or item.subcategory in config.subcategories)
        and (not config.ids or item.id in config.ids)
    ]
    if not chosen:
        raise SelectionError("the filters select no item", categories=config.categories)
    return chosen[: config.limit] if config.limit is not None else chosen


def evalset_digest(path: str | os.PathLike[str] | None = None) -> str:
    """SHA-256 of a set file (default: the packaged one), so results of a changed set are not mixed."""
    try:
        data = (
            files("txrobot.llm.evalset").joinpath(DATA_FILE).read_bytes()
            if path is None
            else Path(path).read_bytes()
        )
    except OSError as exc:
        raise SelectionError(f"cannot read the evaluation set {path}: {exc}", path=str(path)) from exc
    return hashlib.sha256(data).hexdigest()


def _load(config: RunConfig) -> list[EvalItem]:
    if config.evalset is None:
        return load_evaluation_set()
    try:
        return load_evaluation_set(config.evalset)
    except OSError as exc:
        raise SelectionError(
            f"cannot read the evaluation set {config.evalset}: {exc}", path=str(config.evalset)
        ) from exc


def _check_known(kind: str, names: Sequence[str], known: Sequence[str]) -> None:
    unknown = [name for name in names if name not in known]
    if unknown:
        shown = ", ".join(map(repr, known)) if len(known) <= 30 else f"{len(known)} ids, e.g. {known[0]!r}"
        raise SelectionError(
            f"unknown {kind} {', '.join(map(repr, unknown))}; known: {shown}", kind=kind, unknown=unknown
        )
