"""Wall-clock timestamps: epoch seconds in Python and on the Thrift wire, RFC 3339 in JSON.

The services schedule on a :class:`~txrobot.shared.clock.Clock` (monotonic, or manual in tests),
whose readings mean nothing outside the process; what they *report* as a moment (a transaction's
``created_at`` and ``ended_at``, a language request's ``created_at``) is :func:`wall_time`. A
:data:`Timestamp` field holds those seconds as a float and writes them as an RFC 3339 string in
UTC (``"2026-05-04T12:00:00.250Z"``) in JSON mode, ``null`` for 0.0 (not yet, e.g. ``ended_at``
of a running transaction); it reads back a float, an RFC 3339 string or ``null``. REST answers
and websocket payloads (``model_dump(mode="json")``) therefore agree.
"""

from __future__ import annotations

import time
from datetime import UTC, datetime
from typing import Annotated, Any

from pydantic import BeforeValidator, PlainSerializer, WithJsonSchema

__all__ = ["Timestamp", "format_timestamp", "parse_timestamp", "wall_time"]


def wall_time() -> float:
    """Seconds since the epoch, now."""
    return time.time()


def format_timestamp(seconds: float) -> str | None:
    """RFC 3339 in UTC with milliseconds; None for 0.0 (no moment yet)."""
    if not seconds:
        return None
    moment = datetime.fromtimestamp(seconds, UTC)
    return moment.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def parse_timestamp(value: Any) -> Any:
    """Epoch seconds from an RFC 3339 string (or None: 0.0); anything else is left to float."""
    if value is None:
        return 0.0
    if isinstance(value, str):
        try:
            moment = datetime.fromisoformat(value.replace("Z", "+00:00"))
        except ValueError:
            return value  # float() then refuses it with pydantic's message
        if moment.tzinfo is None:
            raise ValueError("a timestamp needs a time zone (e.g. Z)")
        return moment.timestamp()
    return value


Timestamp = Annotated[
    float,
    BeforeValidator(parse_timestamp),
    PlainSerializer(format_timestamp, return_type=str | None, when_used="json"),
    WithJsonSchema(
        {"anyOf": [{"type": "string", "format": "date-time"}, {"type": "null"}]}, mode="serialization"
    ),
]
"""Epoch seconds (float) in Python; RFC 3339 (UTC) or null in JSON."""
