"""Load and validate the evaluation set (thesis §5.1.2): 133 handwritten prompts with labels.

The data is ``evaluation_set.jsonl`` next to this module, one JSON object a line::

    {"id": "basic-01", "category": "Basic Evaluation", "subcategory": "Basic Evaluation",
     "prompt": "...", "label": [RESPONSE ENTRY, ...]}

:func:`load_evaluation_set` checks each line on its own (JSON, keys, types, a
known category/subcategory pair, a label the vocabulary accepts, unique ids);
:func:`validate_evaluation_set` checks the set as a whole (the number of items
per subcategory in :data:`SUBCATEGORIES`, named locations on the map). What
each subcategory tests and how labels were chosen: docs/evaluation-set.md.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from txrobot.shared.locations import DEFAULT_LOCATIONS

from ..vocabulary import Direct, LoomoDrivesTo, NamedLocation, Response
from .exceptions import (
    CountMismatch,
    DuplicateId,
    InvalidLabel,
    ItemFormatError,
    UnknownCategory,
    UnknownLocation,
)

__all__ = [
    "CATEGORIES",
    "DATA_FILE",
    "FIELDS",
    "SUBCATEGORIES",
    "EvalItem",
    "load_evaluation_set",
    "named_locations",
    "parse_evaluation_set",
    "subset",
    "validate_evaluation_set",
]

#: The packaged data file (package data of ``txrobot.llm.evalset``).
DATA_FILE = "evaluation_set.jsonl"

#: The keys of every line, in the order they are written.
FIELDS = ("id", "category", "subcategory", "prompt", "label")

#: Subcategory -> (its top-level category, the number of items), in the order of §5.1.2.
SUBCATEGORIES: dict[str, tuple[str, int]] = {
    "Basic Evaluation": ("Basic Evaluation", 25),
    "Values for Event Topics": ("Basic Evaluation", 6),
    "German Basic Evaluation": ("Multilingual Test", 6),
    "Event Sequencing": ("Transaction System Logic", 6),
    "Multiple Events": ("Transaction System Logic", 6),
    "Parallel Instructions": ("Transaction System Logic", 6),
    "Referring to and Repeating": ("Inferring and Pattern Recognition", 6),
    "Inferring tasks after calling them out": ("Inferring and Pattern Recognition", 6),
    "User Interaction Logic": ("Inferring and Pattern Recognition", 6),
    "Inferring User Responses": ("Inferring Instructions and Events", 6),
    "Inferring Danger Events": ("Inferring Instructions and Events", 6),
    "Environment Deduction": ("Logical Deduction", 6),
    "Navigation Deduction": ("Logical Deduction", 6),
    "Include Keywords": ("Text Based Patterns", 6),
    "Keyword Frequency": ("Text Based Patterns", 6),
    "Two Responses": ("Text Based Patterns", 6),
    "Word Sorting": ("Text Based Patterns", 6),
    "Geometrics": ("Abstraction of Movement", 6),
    "Head Movements": ("Abstraction of Movement", 6),
}

#: The top-level categories, in order.
CATEGORIES: tuple[str, ...] = tuple(dict.fromkeys(category for category, _ in SUBCATEGORIES.values()))

_STRING_FIELDS = ("id", "category", "subcategory", "prompt")
_MAX_REPORTED_ERRORS = 5


@dataclass(frozen=True)
class EvalItem:
    """One prompt and its label (the ideal response); ``line`` is where it was read (not compared)."""

    id: str
    category: str
    subcategory: str
    prompt: str
    label: Response
    line: int | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.label, Response):
            raise TypeError(f"label must be a Response, not {type(self.label).__name__}")

    def to_json(self) -> dict[str, Any]:
        """The item as the JSON object of its line (without ``line``)."""
        return {
            "id": self.id,
            "category": self.category,
            "subcategory": self.subcategory,
            "prompt": self.prompt,
            "label": self.label.model_dump(mode="json"),
        }


def load_evaluation_set(path: str | os.PathLike[str] | None = None) -> list[EvalItem]:
    """Read the items of a JSONL file (default: the packaged set), checking every line.

    Raises :class:`~.exceptions.ItemFormatError`, :class:`~.exceptions.InvalidLabel`,
    :class:`~.exceptions.DuplicateId` or :class:`~.exceptions.UnknownCategory`
    for the first bad line. The counts per subcategory and the named locations
    are checked by :func:`validate_evaluation_set`, so that a partial file loads.
    """
    if path is None:
        return parse_evaluation_set(
            files(__package__).joinpath(DATA_FILE).read_text(encoding="utf-8"), DATA_FILE
        )
    return parse_evaluation_set(Path(path).read_text(encoding="utf-8"), os.fspath(path))


def parse_evaluation_set(text: str, source: str = "<string>") -> list[EvalItem]:
    """The items of JSONL text; blank lines are skipped, ``source`` names the text in errors."""
    items: list[EvalItem] = []
    first_lines: dict[str, int] = {}
    for number, raw in enumerate(text.splitlines(), 1):
        if not raw.strip():
            continue
        item = _parse_line(raw, number, source)
        if item.id in first_lines:
            raise DuplicateId(
                f"{source}:{number}: duplicate id {item.id!r} (first used on line {first_lines[item.id]})",
                line=number,
                id=item.id,
                first_line=first_lines[item.id],
            )
        first_lines[item.id] = number
        items.append(item)
    return items


def validate_evaluation_set(
    items: Iterable[EvalItem], *, locations: Mapping[str, object] = DEFAULT_LOCATIONS
) -> None:
    """Check the set as a whole: unique ids, known categories, the counts of :data:`SUBCATEGORIES`, and
    that every ``NamedLocation`` is a name of ``locations`` (exactly, as the map spells it).

    Raises :class:`~.exceptions.DuplicateId`, :class:`~.exceptions.UnknownCategory`,
    :class:`~.exceptions.UnknownLocation` (for the first offending item) or
    :class:`~.exceptions.CountMismatch` (naming every subcategory that is off).
    """
    items = list(items)
    seen: dict[str, EvalItem] = {}
    for item in items:
        if item.id in seen:
            first = seen[item.id]
            raise DuplicateId(
                f"duplicate id {item.id!r}{_at(item.line)} (first used{_at(first.line)})",
                line=item.line,
                id=item.id,
                first_line=first.line,
            )
        seen[item.id] = item
        _check_category(
            item.category, item.subcategory, f"item {item.id!r}{_at(item.line)}", item.line, item.id
        )
        for name in named_locations(item.label):
            if name not in locations:
                hint = [known for known in locations if known.casefold() == name.casefold()]
                suggestion = f" (did you mean {hint[0]!r}?)" if hint else ""
                raise UnknownLocation(
                    f"item {item.id!r}{_at(item.line)}: named location {name!r} is not on the map"
                    f"{suggestion}; known: {', '.join(map(repr, locations))}",
                    line=item.line,
                    id=item.id,
                    location=name,
                )
    found = Counter(item.subcategory for item in items)
    counts = {
        subcategory: (expected, found[subcategory])
        for subcategory, (_, expected) in SUBCATEGORIES.items()
        if found[subcategory] != expected
    }
    if counts:
        details = "; ".join(
            f"{sub!r}: {got} instead of {expected}" for sub, (expected, got) in counts.items()
        )
        raise CountMismatch(f"wrong number of items per subcategory: {details}", counts=counts)


def subset(
    items: Iterable[EvalItem], category: str | None = None, subcategory: str | None = None
) -> list[EvalItem]:
    """The items of a category and/or subcategory, in order; an unknown name raises UnknownCategory."""
    if category is not None and category not in CATEGORIES:
        raise UnknownCategory(f"unknown category {category!r}; known: {', '.join(map(repr, CATEGORIES))}")
    if subcategory is not None and subcategory not in SUBCATEGORIES:
        raise UnknownCategory(
            f"unknown subcategory {subcategory!r}; known: {', '.join(map(repr, SUBCATEGORIES))}"
        )
    return [
        item
        for item in items
        if (category is None or item.category == category)
        and (subcategory is None or item.subcategory == subcategory)
    ]


def named_locations(label: Response) -> Iterator[str]:
    """The names of every ``NamedLocation`` drive target of a response, in order."""
    for entry in label.root:
        body = entry.Direct if isinstance(entry, Direct) else entry.EventBased
        for instruction in body.instructions:
            if isinstance(instruction, LoomoDrivesTo) and isinstance(
                instruction.LoomoDrivesTo, NamedLocation
            ):
                yield instruction.LoomoDrivesTo.NamedLocation


# --- one line -----------------------------------------------------------------


def _parse_line(raw: str, number: int, source: str) -> EvalItem:
    where = f"{source}:{number}"
    try:
        data = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ItemFormatError(
            f"{where}: not valid JSON: {exc.msg} (column {exc.colno})", line=number
        ) from exc
    if not isinstance(data, dict):
        raise ItemFormatError(f"{where}: expected a JSON object, got {type(data).__name__}", line=number)
    item_id = data.get("id") if isinstance(data.get("id"), str) else None
    missing = [key for key in FIELDS if key not in data]
    extra = sorted(key for key in data if key not in FIELDS)
    if missing or extra:
        problems = ([f"missing {', '.join(missing)}"] if missing else []) + (
            [f"unexpected {', '.join(extra)}"] if extra else []
        )
        raise ItemFormatError(
            f"{where}: item {item_id!r}: {'; '.join(problems)} (keys are {', '.join(FIELDS)})",
            line=number,
            id=item_id,
            missing=missing,
            extra=extra,
        )
    for key in _STRING_FIELDS:
        value = data[key]
        if not isinstance(value, str) or not value.strip():
            raise ItemFormatError(
                f"{where}: item {item_id!r}: {key} must be a non-empty string, got {value!r}",
                line=number,
                id=item_id,
            )
    _check_category(data["category"], data["subcategory"], f"{where}: item {item_id!r}", number, item_id)
    try:
        label = Response.model_validate(data["label"])
    except ValidationError as exc:
        raise InvalidLabel(
            f"{where}: item {item_id!r}: invalid label: {_summary(exc)}",
            line=number,
            id=item_id,
            errors=exc.errors(include_url=False),
        ) from exc
    return EvalItem(data["id"], data["category"], data["subcategory"], data["prompt"], label, line=number)


def _check_category(
    category: str, subcategory: str, where: str, line: int | None, item_id: str | None
) -> None:
    if subcategory not in SUBCATEGORIES:
        raise UnknownCategory(
            f"{where}: unknown subcategory {subcategory!r}; known: {', '.join(map(repr, SUBCATEGORIES))}",
            line=line,
            id=item_id,
        )
    expected = SUBCATEGORIES[subcategory][0]
    if category != expected:
        known = "" if category in CATEGORIES else " (not a category at all)"
        raise UnknownCategory(
            f"{where}: subcategory {subcategory!r} belongs to category {expected!r}, not {category!r}{known}",
            line=line,
            id=item_id,
        )


def _summary(exc: ValidationError) -> str:
    """Pydantic's errors, one per location, at most a few (a union reports every alternative)."""
    errors = exc.errors(include_url=False)
    parts = [
        f"at {'.'.join(map(str, e['loc'])) or '(root)'}: {e['msg']}" for e in errors[:_MAX_REPORTED_ERRORS]
    ]
    more = len(errors) - _MAX_REPORTED_ERRORS
    return "; ".join(parts) + (f"; ... and {more} more" if more > 0 else "")


def _at(line: int | None) -> str:
    return f" on line {line}" if line is not None else ""
