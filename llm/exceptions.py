"""Errors of the LLM interface.

Hierarchy::

    LLMError
    ├── BackendError           a generation backend failed (``kind``: timeout, connection, status, body)
    └── InvalidResponse        an LLM answer that must not run (the message says why)
        ├── NotJSON            not a JSON document (prose, markdown fences, truncated)
        ├── SchemaViolation    JSON, but not the vocabulary
        ├── UnknownLocation    a NamedLocation the map does not have
        └── OutOfRange         a value outside what the robot can do
"""

from __future__ import annotations

from txrobot.shared.exceptions import TxrobotError

__all__ = [
    "BackendError",
    "InvalidResponse",
    "LLMError",
    "NotJSON",
    "OutOfRange",
    "SchemaViolation",
    "UnknownLocation",
]


class LLMError(TxrobotError):
    """Base of LLM-interface errors; keyword arguments are kept as attributes."""


class BackendError(LLMError):
    """A backend could not produce an answer."""


class InvalidResponse(LLMError):
    """The answer is rejected; it is never executed."""


class NotJSON(InvalidResponse):
    """The answer is not a JSON document."""


class SchemaViolation(InvalidResponse):
    """The answer is JSON but not the vocabulary."""


class UnknownLocation(InvalidResponse):
    """A named location the map does not have."""


class OutOfRange(InvalidResponse):
    """A value the robot cannot carry out."""
