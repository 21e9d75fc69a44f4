"""Human-readable sentences for a response (thesis §4.1), e.g.

``If a person was detected: Loomo reaches the kitchen`` and
``Loomo reaches the bedroom → Loomo reaches the kitchen → Loomo awaits a yes from the user``.
"""

from __future__ import annotations

from typing import Any

from .vocabulary import (
    EMERGENCY_STOP,
    LoomoDrivesTo,
    LoomoRotates,
    LoomoSetsHeadRotationPitchYaw,
    LoomoSpeaks,
    LoomoWaitsForUserResponse,
    NamedLocation,
    Response,
    TopicEvent,
)

__all__ = ["describe", "instruction_sentence"]

_EVENTS = {
    "PersonDetected": "If a person was detected",
    "DangerousStateDetected": "If a dangerous state was detected",
    "LoomoBadUserResponseReceived": "If Loomo got a bad or no user response",
}


def instruction_sentence(instruction: Any) -> str:
    """One instruction as a short sentence."""
    if instruction == EMERGENCY_STOP:
        return "Loomo starts an emergency stop"
    if isinstance(instruction, LoomoDrivesTo):
        return _drive(instruction.LoomoDrivesTo)
    if isinstance(instruction, LoomoRotates):
        degrees = instruction.LoomoRotates
        side = "left" if degrees >= 0 else "right"
        return f"Loomo turns {abs(degrees)}° to the {side}"
    if isinstance(instruction, LoomoSetsHeadRotationPitchYaw):
        head = instruction.LoomoSetsHeadRotationPitchYaw
        return f"Loomo turns its head to pitch {head.pitch}°, yaw {head.yaw}°"
    if isinstance(instruction, LoomoSpeaks):
        return f"Loomo says “{instruction.LoomoSpeaks}”"
    if isinstance(instruction, LoomoWaitsForUserResponse):
        return f"Loomo awaits a {instruction.LoomoWaitsForUserResponse} from the user"
    raise TypeError(f"not an instruction: {instruction!r}")


def _drive(target: Any) -> str:
    if isinstance(target, NamedLocation):
        return f"Loomo reaches the {target.NamedLocation}"
    if hasattr(target, "LocalCoordinateInCm"):
        point = target.LocalCoordinateInCm
        return f"Loomo drives {point.x} cm forward and {point.y} cm to the left"
    point = target.GlobalCoordinateInCm
    return f"Loomo reaches ({point.x} cm, {point.y} cm) on the map"


def describe(response: Response) -> list[str]:
    """One sentence per entry of the response."""
    lines = []
    for entry in response.entries:
        body = getattr(entry, "Direct", None) or entry.EventBased
        chain = " → ".join(instruction_sentence(i) for i in body.instructions)
        if hasattr(entry, "EventBased"):
            event = body.event
            condition = (
                f"If the event “{event.Topic}” occurred" if isinstance(event, TopicEvent) else _EVENTS[event]
            )
            chain = f"{condition}: {chain}"
        lines.append(chain)
    return lines
