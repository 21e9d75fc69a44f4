"""Topic syntax and wildcard matching.

A topic is dot-separated segments of ``[A-Za-z0-9_-]``, e.g. ``resource.offline``.
A pattern may use ``*`` for exactly one segment and ``**`` as its last segment
for any number of segments (zero included): ``resource.*`` matches
``resource.offline`` but not ``resource`` or ``resource.a.b``; ``robot.**``
matches ``robot``, ``robot.loomo-1`` and ``robot.loomo-1.task.start``.
"""

from __future__ import annotations

import re

from .exceptions import InvalidTopic

_SEGMENT = re.compile(r"^[A-Za-z0-9_\-]+$")
MAX_TOPIC_LENGTH = 256


def validate_topic(topic: str) -> str:
    """``topic`` if it is a concrete topic, else :class:`InvalidTopic`."""
    for segment in _segments(topic, "topic"):
        if not _SEGMENT.match(segment):
            raise InvalidTopic(f"invalid topic segment {segment!r} in {topic!r}", topic=topic)
    return topic


def validate_pattern(pattern: str) -> str:
    """``pattern`` if it is a valid subscription pattern, else :class:`InvalidTopic`."""
    segments = _segments(pattern, "pattern")
    for index, segment in enumerate(segments):
        if segment == "**" and index != len(segments) - 1:
            raise InvalidTopic(f"'**' must be the last segment of {pattern!r}", topic=pattern)
        if segment not in ("*", "**") and not _SEGMENT.match(segment):
            raise InvalidTopic(f"invalid pattern segment {segment!r} in {pattern!r}", topic=pattern)
    return pattern


def validate_group(group: str | None) -> str | None:
    """``group`` if it is ``None`` or a valid queue group name (one segment), else :class:`ValueError`."""
    if group is not None and (not isinstance(group, str) or len(group) > 64 or not _SEGMENT.match(group)):
        raise ValueError(f"a queue group name is up to 64 letters, digits, '_' and '-', got {group!r}")
    return group


def _segments(text: str, what: str) -> list[str]:
    if not isinstance(text, str) or not text:
        raise InvalidTopic(f"a {what} must be a non-empty string, got {text!r}", topic=text)
    if len(text) > MAX_TOPIC_LENGTH:
        raise InvalidTopic(f"{what} longer than {MAX_TOPIC_LENGTH} characters", topic=text[:64])
    return text.split(".")


def matches(pattern: str, topic: str) -> bool:
    """Whether ``topic`` matches ``pattern`` (both assumed valid)."""
    p_segments = pattern.split(".")
    t_segments = topic.split(".")
    for index, p in enumerate(p_segments):
        if p == "**":
            return True
        if index >= len(t_segments) or (p != "*" and p != t_segments[index]):
            return False
    return len(p_segments) == len(t_segments)


def is_wildcard(pattern: str) -> bool:
    """Whether ``pattern`` contains a wildcard segment."""
    return any(segment in ("*", "**") for segment in pattern.split("."))
