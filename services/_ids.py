"""Identifier syntax shared by every service and the IDL."""

from __future__ import annotations

import re

from .exceptions import InvalidArgument

__all__ = ["ID_PATTERN", "TOPIC_SAFE_ID", "check_id"]

ID_PATTERN = re.compile(r"^[A-Za-z0-9_.:\-]{1,128}$")
#: Robot ids appear as a topic segment (robot.<id>.task.start), so no '.' or ':'.
TOPIC_SAFE_ID = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


def check_id(value: object, what: str = "id", *, field: str | None = None, topic_safe: bool = False) -> str:
    """``value`` if it is a valid identifier, else :class:`InvalidArgument` naming ``field``."""
    pattern = TOPIC_SAFE_ID if topic_safe else ID_PATTERN
    if not isinstance(value, str) or not pattern.match(value):
        allowed = (
            "1-64 letters, digits, '_' and '-'" if topic_safe else "1-128 letters, digits, '_', '.', ':', '-'"
        )
        raise InvalidArgument(
            f"invalid {what} {value!r}: {allowed}",
            field=field or what,
            value=value,
        )
    return value
