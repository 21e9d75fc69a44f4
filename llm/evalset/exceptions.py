"""Errors of the evaluation set: loading ``evaluation_set.jsonl`` and validating the whole set.

Every error carries ``line`` (1-based line of the file, or ``None`` where the
item didn't come from a file or the error concerns the whole set) and ``id``
(the item's id, or ``None`` where it is unknown or the error concerns the whole
set) as attributes; further keyword arguments are kept as attributes too.

Hierarchy::

    EvalSetError             base of every error of this package (a ValueError)
    ├── ItemFormatError      a line that is not JSON, not an object, lacks or adds keys, or mistypes a field
    ├── InvalidLabel         a label the vocabulary refuses; ``errors`` holds pydantic's error list
    ├── DuplicateId          an id used twice; ``first_line`` is where it was first used
    ├── UnknownCategory      a category/subcategory not in the table, or a subcategory under another category
    ├── CountMismatch        (validation) subcategories with the wrong number of items; ``counts``
    └── UnknownLocation      (validation) a NamedLocation that is not on the map; ``location``
"""

from __future__ import annotations

from txrobot.shared.exceptions import TxrobotError

__all__ = [
    "CountMismatch",
    "DuplicateId",
    "EvalSetError",
    "InvalidLabel",
    "ItemFormatError",
    "UnknownCategory",
    "UnknownLocation",
]


class EvalSetError(TxrobotError, ValueError):
    """Base of every evaluation-set error; ``line``, ``id`` and further keywords are attributes."""

    def __init__(self, message: str, *, line: int | None = None, id: str | None = None, **context: object):
        super().__init__(message, line=line, id=id, **context)


class ItemFormatError(EvalSetError):
    """A line that is not a JSON object with exactly the item's keys, each of the right type."""


class InvalidLabel(EvalSetError):
    """A label that does not validate as a :class:`~txrobot.llm.vocabulary.Response`."""


class DuplicateId(EvalSetError):
    """An id that an earlier item already uses."""


class UnknownCategory(EvalSetError):
    """A category or subcategory outside the table, or a subcategory under another category."""


class CountMismatch(EvalSetError):
    """Subcategories with the wrong number of items: ``counts`` maps each to (expected, found)."""


class UnknownLocation(EvalSetError):
    """A label drives to a named location that is not on the map."""
