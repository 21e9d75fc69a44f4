"""Errors of the few-shot examples.

Hierarchy::

    FewShotError        base (a ValueError); keyword arguments are kept as attributes
    ├── PoolError       the packaged pool is malformed: a bad line, an invalid label, a repeated id
    └── UnknownSet      ``--fewshot NAME`` names no packaged set, set file or pool example
"""

from __future__ import annotations

from txrobot.shared.exceptions import TxrobotError

__all__ = ["FewShotError", "PoolError", "UnknownSet"]


class FewShotError(TxrobotError, ValueError):
    """Base of the few-shot errors; keyword arguments are kept as attributes."""


class PoolError(FewShotError):
    """A line of the candidate pool cannot be used (``line``, ``id``)."""


class UnknownSet(FewShotError):
    """A few-shot set name that resolves to nothing (``name``, ``known``)."""
