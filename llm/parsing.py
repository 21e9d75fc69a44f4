"""Parsing an LLM answer and checking it against the current environment (thesis §4.1).

Only a bare JSON document in the vocabulary is accepted: prose around it,
markdown fences and truncated output are rejected with the reason, never
repaired, so what runs is exactly what the user chose.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from pydantic import ValidationError

from txrobot.shared.loomo import LOOMO_LIMITS, LoomoLimits

from .exceptions import NotJSON, OutOfRange, SchemaViolation, UnknownLocation
from .vocabulary import (
    LoomoDrivesTo,
    LoomoRotates,
    LoomoSetsHeadRotationPitchYaw,
    LoomoSpeaks,
    NamedLocation,
    Response,
)

__all__ = ["Environment", "check_response", "parse_response"]

MAX_ANSWER_CHARS = 20_000


@dataclass(frozen=True)
class Environment:
    """What an answer is checked against."""

    locations: frozenset[str]
    """Named locations of the map."""
    limits: LoomoLimits = field(default_factory=LoomoLimits)
    """Head joint limits of the robot."""
    max_coordinate_cm: int = LOOMO_LIMITS.max_coordinate_cm
    """Largest |x| or |y| of a coordinate (the transaction service's task schemas check the same)."""
    max_rotation_deg: int = LOOMO_LIMITS.max_rotation_deg
    """Largest |degrees| of one rotation."""
    max_speech_chars: int = LOOMO_LIMITS.max_speech_chars
    """Longest text to speak."""

    @classmethod
    def of(cls, locations: Iterable[str] | Mapping[str, object]) -> Environment:
        """An environment with these named locations and the default limits."""
        return cls(frozenset(locations))


def parse_response(text: str) -> Response:
    """The answer as a :class:`Response`, or :class:`NotJSON` / :class:`SchemaViolation`."""
    if not isinstance(text, str):
        raise NotJSON(f"the answer must be text, got {type(text).__name__}")
    if len(text) > MAX_ANSWER_CHARS:
        raise NotJSON(f"the answer is longer than {MAX_ANSWER_CHARS} characters")
    stripped = text.strip()
    if stripped.startswith("```"):
        raise NotJSON("the answer is wrapped in a markdown code fence")
    try:
        data = json.loads(stripped)
    except json.JSONDecodeError as exc:
        raise NotJSON(f"not JSON ({exc.msg} at character {exc.pos})", position=exc.pos) from exc
    try:
        return Response.model_validate(data)
    except ValidationError as exc:
        error = _closest(exc.errors())
        where = ".".join(str(part) for part in error["loc"]) or "answer"
        raise SchemaViolation(f"not the vocabulary: {where}: {error['msg']}", errors=exc.errors()) from exc


def _closest(errors: list[dict]) -> dict:
    """A union reports every branch; skip wrong-branch noise and take the deepest error."""
    relevant = [e for e in errors if e["type"] not in ("missing", "extra_forbidden")] or errors
    return max(relevant, key=lambda e: len(e["loc"]))


def check_response(response: Response, environment: Environment) -> None:
    """Raise :class:`UnknownLocation` or :class:`OutOfRange` for what cannot run here."""
    for entry_index, entry in enumerate(response.entries):
        body = getattr(entry, "Direct", None) or entry.EventBased
        for position, instruction in enumerate(body.instructions):
            _check_instruction(instruction, environment, where=f"{entry_index}.{position}")


def _check_instruction(instruction: object, env: Environment, *, where: str) -> None:
    if isinstance(instruction, LoomoDrivesTo):
        _check_target(instruction.LoomoDrivesTo, env, where)
    elif isinstance(instruction, LoomoRotates):
        _within(instruction.LoomoRotates, -env.max_rotation_deg, env.max_rotation_deg, "rotation", where)
    elif isinstance(instruction, LoomoSetsHeadRotationPitchYaw):
        head = instruction.LoomoSetsHeadRotationPitchYaw
        _within(head.pitch, *env.limits.head_pitch_deg, "head pitch", where)
        _within(head.yaw, *env.limits.head_yaw_deg, "head yaw", where)
    elif isinstance(instruction, LoomoSpeaks) and len(instruction.LoomoSpeaks) > env.max_speech_chars:
        raise OutOfRange(
            f"instruction {where}: speech longer than {env.max_speech_chars} characters", where=where
        )


def _check_target(target: object, env: Environment, where: str) -> None:
    if isinstance(target, NamedLocation):
        if target.NamedLocation not in env.locations:
            known = ", ".join(sorted(env.locations))
            raise UnknownLocation(
                f"instruction {where}: unknown location {target.NamedLocation!r} (known: {known})",
                where=where,
            )
        return
    point = getattr(target, "LocalCoordinateInCm", None) or target.GlobalCoordinateInCm
    for axis in ("x", "y"):
        limit = env.max_coordinate_cm
        _within(getattr(point, axis), -limit, limit, f"coordinate {axis}", where)


def _within(value: float, low: float, high: float, what: str, where: str) -> None:
    if not low <= value <= high:
        raise OutOfRange(f"instruction {where}: {what} {value} is outside {low:g}..{high:g}", where=where)
