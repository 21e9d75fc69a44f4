"""Strict JSON at the boundary: bounded nesting and valid Unicode, checked once before any service.

Both the HTTP bodies (:class:`~txrobot.services.gateway._limits.BodyGuard`) and the websocket's
messages go through :func:`strict_loads`. The depth is measured iteratively on the text before
parsing (no recursion, so a message nested 10,000 deep costs one pass); a ``\\ud800`` escape
parses to a lone surrogate, which is no character and cannot be written back out, so it is refused.
"""

from __future__ import annotations

import json
import re
from itertools import accumulate
from typing import Any

__all__ = ["MAX_JSON_DEPTH", "JsonRefused", "json_depth", "strict_loads"]

MAX_JSON_DEPTH = 64
"""Most nested arrays and objects in a body or a websocket message."""

_STRINGS = re.compile(r'"(?:[^"\\]++|\\.)*+"', re.DOTALL)
_NOT_BRACKETS = re.compile(r"[^\[\]{}]++")
_STEP = {"[": 1, "{": 1, "]": -1, "}": -1}


class JsonRefused(ValueError):
    """Not strict JSON: unparsable, nested too deep, or holding text that is not valid Unicode."""


def json_depth(text: str) -> int:
    """How deep arrays and objects nest in ``text`` (brackets inside strings do not count)."""
    brackets = _NOT_BRACKETS.sub("", _STRINGS.sub("", text))
    return max(accumulate(_STEP[ch] for ch in brackets), default=0)


def strict_loads(text: str, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """Parse ``text``; :class:`JsonRefused` if it is nested over ``max_depth`` or not valid Unicode."""
    if json_depth(text) > max_depth:
        raise JsonRefused(f"JSON nested deeper than {max_depth} levels")
    try:
        value = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise JsonRefused(f"invalid JSON: {exc}") from None
    if "\\u" in text:  # only an escape can make a lone surrogate out of valid UTF-8
        try:
            json.dumps(value, ensure_ascii=False).encode("utf-8")
        except UnicodeEncodeError as exc:
            bad = exc.object[exc.start : exc.end].encode("unicode_escape").decode()
            message = f"text must be valid Unicode: a lone surrogate ({bad}) is not a character"
            raise JsonRefused(message) from None
    return value
