"""The intermediate vocabulary the LLM writes (thesis §4.1, default system prompt §5.2.1).

A response is a JSON list of entries::

    [{"Direct": {"instructions": [INSTRUCTION, ...]}},
     {"EventBased": {"event": EVENT, "instructions": [INSTRUCTION, ...]}}]

Instructions::

    "StartingEmergencyStop"
    {"LoomoDrivesTo": {"LocalCoordinateInCm": {"x": INT, "y": INT}}}
    {"LoomoDrivesTo": {"GlobalCoordinateInCm": {"x": INT, "y": INT}}}
    {"LoomoDrivesTo": {"NamedLocation": STRING}}
    {"LoomoRotates": INT}                                   (degrees, positive = left)
    {"LoomoSetsHeadRotationPitchYaw": {"pitch": INT, "yaw": INT}}
    {"LoomoSpeaks": STRING}
    {"LoomoWaitsForUserResponse": "yes" | "no"}

Events: ``"DangerousStateDetected"``, ``"LoomoBadUserResponseReceived"``,
``"PersonDetected"``, ``{"Topic": STRING}``.

These pydantic models are the one definition: the JSON schema given to the
LLM (and to guided generation) is generated from them (:func:`response_schema`),
and the evaluation set, the metric and the translation to tasks all use them.
Every list is non-empty (an untuned model otherwise answers ``[]``).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, RootModel, field_validator

__all__ = [
    "EMERGENCY_STOP",
    "SIMPLE_EVENTS",
    "Coordinate",
    "Direct",
    "DirectBody",
    "Entry",
    "Event",
    "EventBased",
    "EventBasedBody",
    "GlobalCoordinateInCm",
    "HeadRotation",
    "Instruction",
    "LocalCoordinateInCm",
    "LoomoDrivesTo",
    "LoomoRotates",
    "LoomoSetsHeadRotationPitchYaw",
    "LoomoSpeaks",
    "LoomoWaitsForUserResponse",
    "NamedLocation",
    "Response",
    "TopicEvent",
    "response_schema",
]

EMERGENCY_STOP = "StartingEmergencyStop"
SIMPLE_EVENTS = ("DangerousStateDetected", "LoomoBadUserResponseReceived", "PersonDetected")

Text = Annotated[str, Field(min_length=1)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Coordinate(_Strict):
    """Centimetres: local (x forward, y left of the robot) or global (map frame)."""

    x: int
    y: int


class LocalCoordinateInCm(_Strict):
    """A point relative to the robot."""

    LocalCoordinateInCm: Coordinate


class GlobalCoordinateInCm(_Strict):
    """A point in the map frame."""

    GlobalCoordinateInCm: Coordinate


class NamedLocation(_Strict):
    """A named location of the map (parameter ``map.locations``)."""

    NamedLocation: Text


DriveTarget = LocalCoordinateInCm | GlobalCoordinateInCm | NamedLocation


class LoomoDrivesTo(_Strict):
    """Drive to a target."""

    LoomoDrivesTo: DriveTarget


class LoomoRotates(_Strict):
    """Rotate the base by degrees; positive turns left, negative right."""

    LoomoRotates: int


class HeadRotation(_Strict):
    """Head angles in degrees: pitch up positive, yaw left positive."""

    pitch: int
    yaw: int


class LoomoSetsHeadRotationPitchYaw(_Strict):
    """Turn the head to a pitch and yaw."""

    LoomoSetsHeadRotationPitchYaw: HeadRotation


class LoomoSpeaks(_Strict):
    """Say a text."""

    LoomoSpeaks: Text


class LoomoWaitsForUserResponse(_Strict):
    """Wait for the user's answer; another answer or none raises LoomoBadUserResponseReceived."""

    LoomoWaitsForUserResponse: Literal["yes", "no"]

    @field_validator("LoomoWaitsForUserResponse", mode="before")
    @classmethod
    def _normalise_case(cls, value: object) -> object:
        # The thesis' own labels write "Yes" (§5.1.2): case and surrounding blanks carry no meaning,
        # so "Yes", " NO " are read as yes / no. Anything else ("maybe", "y") is still refused.
        return value.strip().lower() if isinstance(value, str) else value


Instruction = (
    Literal["StartingEmergencyStop"]
    | LoomoDrivesTo
    | LoomoRotates
    | LoomoSetsHeadRotationPitchYaw
    | LoomoSpeaks
    | LoomoWaitsForUserResponse
)


class TopicEvent(_Strict):
    """An event on a named topic."""

    Topic: Text


Event = Literal["DangerousStateDetected", "LoomoBadUserResponseReceived", "PersonDetected"] | TopicEvent

Instructions = Annotated[list[Instruction], Field(min_length=1)]


class DirectBody(_Strict):
    """Instructions to run now, in sequence."""

    instructions: Instructions


class Direct(_Strict):
    """A direct instruction list (all Direct lists of a response run in parallel)."""

    Direct: DirectBody


class EventBasedBody(_Strict):
    """Instructions to run when the event happens."""

    event: Event
    instructions: Instructions


class EventBased(_Strict):
    """An instruction list triggered by an event."""

    EventBased: EventBasedBody


Entry = Direct | EventBased


class Response(RootModel[Annotated[list[Entry], Field(min_length=1)]]):
    """One LLM answer: a non-empty list of Direct and EventBased entries."""

    model_config = ConfigDict(frozen=True)

    @property
    def entries(self) -> list[Entry]:
        """The entries, in order."""
        return self.root


#: Bounds the guided-generation schema adds, so a looping model must close the JSON
#: (the evaluation set's labels need at most 3 entries and 12 instructions per list).
GENERATION_BOUNDS = {"entries": 3, "instructions": 12, "text": 160}


def response_schema(*, bounded: bool = False, locations: Iterable[str] = ()) -> dict[str, Any]:
    """The JSON schema of a response, for the system prompt and guided generation.

    ``bounded`` adds ``maxItems`` / ``maxLength`` (:data:`GENERATION_BOUNDS`)
    for guided decoding; ``locations`` turns a NamedLocation into an enum of
    the map's names, so guided generation cannot invent a place. The
    vocabulary itself stays unbounded.
    """
    schema = Response.model_json_schema()
    if bounded:
        _bound(schema)
    names = sorted(set(locations))
    if names:
        schema["$defs"]["NamedLocation"]["properties"]["NamedLocation"] = {"enum": names, "type": "string"}
    return schema


def _bound(node: Any, key: str = "") -> None:
    if isinstance(node, dict):
        if node.get("type") == "array":
            node["maxItems"] = GENERATION_BOUNDS["instructions" if key == "instructions" else "entries"]
        if node.get("type") == "string" and "enum" not in node and "const" not in node:
            node["maxLength"] = GENERATION_BOUNDS["text"]
        for child_key, child in node.items():
            _bound(child, child_key if child_key not in ("items", "anyOf", "oneOf", "properties") else key)
    elif isinstance(node, list):
        for child in node:
            _bound(child, key)
