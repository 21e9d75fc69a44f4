"""Payload filters and ``$event.`` substitution for triggers."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from txrobot.services.exceptions import InvalidTemplate

__all__ = ["EVENT_PREFIX", "check_filter", "check_references", "lookup", "matches_filter", "substitute"]

EVENT_PREFIX = "$event."
_MISSING = object()
_SCALARS = (str, int, float, bool, type(None))


def check_filter(filter_: Mapping[str, Any]) -> None:
    """Raise :class:`InvalidTemplate` unless ``filter_`` maps paths to scalars or lists of them."""
    for path, expected in filter_.items():
        if not path or any(not part for part in path.split(".")):
            raise InvalidTemplate(f"invalid filter path {path!r}", field="filter", path=path)
        values = expected if isinstance(expected, list) else [expected]
        if not all(isinstance(v, _SCALARS) for v in values):
            raise InvalidTemplate(
                f"filter {path!r} must be a scalar or a list of scalars", field="filter", path=path
            )


def check_references(value: Any, where: str = "parameters") -> None:
    """Raise :class:`InvalidTemplate` for a ``"$event.PATH"`` whose path is empty or has an empty segment."""
    if isinstance(value, str) and value.startswith(EVENT_PREFIX):
        path = value[len(EVENT_PREFIX) :]
        if not path or any(not part for part in path.split(".")):
            raise InvalidTemplate(
                f"invalid event reference {value!r} in {where}", field=where, reference=value
            )
    elif isinstance(value, dict):
        for key, item in value.items():
            check_references(item, f"{where}.{key}")
    elif isinstance(value, list):
        for index, item in enumerate(value):
            check_references(item, f"{where}.{index}")


def lookup(payload: Mapping[str, Any], path: str) -> Any:
    """The value at dotted ``path`` in ``payload``, or ``_MISSING``."""
    value: Any = payload
    for part in path.split("."):
        if not isinstance(value, Mapping) or part not in value:
            return _MISSING
        value = value[part]
    return value


def matches_filter(filter_: Mapping[str, Any], payload: Mapping[str, Any]) -> bool:
    """Whether every filter path holds its value (or one of its listed values)."""
    for path, expected in filter_.items():
        value = lookup(payload, path)
        if value is _MISSING:
            return False
        if isinstance(expected, list) and not isinstance(value, list):
            if value not in expected:
                return False
        elif value != expected:
            return False
    return True


def substitute(value: Any, payload: Mapping[str, Any]) -> Any:
    """``value`` with every string ``"$event.PATH"`` replaced by that payload value."""
    if isinstance(value, str) and value.startswith(EVENT_PREFIX):
        found = lookup(payload, value[len(EVENT_PREFIX) :])
        if found is _MISSING:
            raise InvalidTemplate(f"the event has no {value[len(EVENT_PREFIX) :]!r}", reference=value)
        return found
    if isinstance(value, dict):
        return {key: substitute(item, payload) for key, item in value.items()}
    if isinstance(value, list):
        return [substitute(item, payload) for item in value]
    return value
