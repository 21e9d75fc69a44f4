"""From the LLM vocabulary to the control plane (thesis §4.1).

The Direct lists of a response become one transaction whose task lists run
in parallel; each EventBased entry becomes a trigger whose transaction runs
its instructions. Instructions map to tasks through :data:`TASK_TABLE` only,
so an instruction may expand to several tasks and tasks can change without
touching the LLM side. ``StartingEmergencyStop`` becomes an emergency-stop
transaction of its own (the transaction service runs it above every
priority); the rest of its list still runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .vocabulary import (
    EMERGENCY_STOP,
    Entry,
    LoomoDrivesTo,
    LoomoRotates,
    LoomoSetsHeadRotationPitchYaw,
    LoomoSpeaks,
    LoomoWaitsForUserResponse,
    NamedLocation,
    Response,
    TopicEvent,
)

__all__ = ["DEFAULT_RESPONSE_TIMEOUT", "TASK_TABLE", "Translation", "tasks_of", "translate"]

#: Seconds a LoomoWaitsForUserResponse waits before it counts as a bad response.
DEFAULT_RESPONSE_TIMEOUT = 10.0

Tasks = list[dict[str, Any]]


def _task(kind: str, **parameters: Any) -> dict[str, Any]:
    return {"kind": kind, "parameters": parameters}


def _drive(instruction: LoomoDrivesTo) -> Tasks:
    target = instruction.LoomoDrivesTo
    if isinstance(target, NamedLocation):
        return [_task("LoomoDrive", location=target.NamedLocation)]
    frame, point = (
        ("local", target.LocalCoordinateInCm)
        if hasattr(target, "LocalCoordinateInCm")
        else (
            "global",
            target.GlobalCoordinateInCm,
        )
    )
    return [_task("LoomoDrive", x_cm=point.x, y_cm=point.y, frame=frame)]


def _head(instruction: LoomoSetsHeadRotationPitchYaw) -> Tasks:
    head = instruction.LoomoSetsHeadRotationPitchYaw
    return [_task("LoomoRotateHead", pitch=head.pitch, yaw=head.yaw)]


def _wait(instruction: LoomoWaitsForUserResponse) -> Tasks:
    expected = instruction.LoomoWaitsForUserResponse
    return [_task("LoomoWaitForUserResponse", expected=expected, timeout=DEFAULT_RESPONSE_TIMEOUT)]


#: Instruction type -> the tasks it runs as (the one place the two vocabularies meet).
TASK_TABLE: dict[type, Callable[[Any], Tasks]] = {
    LoomoDrivesTo: _drive,
    LoomoRotates: lambda i: [_task("LoomoRotate", degrees=i.LoomoRotates)],
    LoomoSetsHeadRotationPitchYaw: _head,
    LoomoSpeaks: lambda i: [_task("LoomoTalk", text=i.LoomoSpeaks)],
    LoomoWaitsForUserResponse: _wait,
}


def tasks_of(instructions: list[Any]) -> tuple[Tasks, bool]:
    """The tasks of an instruction list, and whether it asked for an emergency stop."""
    tasks: Tasks = []
    emergency = False
    for instruction in instructions:
        if instruction == EMERGENCY_STOP:
            emergency = True
            continue
        tasks.extend(TASK_TABLE[type(instruction)](instruction))
    return tasks, emergency


@dataclass
class Translation:
    """What one response registers with the control plane."""

    emergency_stop: bool = False
    """Register an emergency stop first."""
    transaction: dict[str, Any] | None = None
    """The transaction of the Direct lists (task lists in parallel), if any."""
    triggers: list[dict[str, Any]] = field(default_factory=list)
    """One trigger per EventBased entry."""


def translate(
    response: Response, *, priority: int = 5, label: str = "llm", trigger_mode: str = "once"
) -> Translation:
    """The transactions and triggers of ``response``."""
    result = Translation()
    task_lists = []
    for entry in response.entries:
        if hasattr(entry, "Direct"):
            tasks, emergency = tasks_of(entry.Direct.instructions)
            result.emergency_stop |= emergency
            if tasks:
                task_lists.append({"tasks": tasks})
        else:
            trigger = _trigger(entry, priority, label, trigger_mode)
            if trigger is not None:
                result.triggers.append(trigger)
    if task_lists:
        result.transaction = {"priority": priority, "label": label, "task_lists": task_lists}
    return result


def _trigger(entry: Entry, priority: int, label: str, mode: str) -> dict[str, Any] | None:
    body = entry.EventBased
    tasks, emergency = tasks_of(body.instructions)
    if emergency:
        tasks = [_task("EmergencyStop")]  # the stop outranks the rest of the list
    if not tasks:
        return None
    event, filter_ = (
        ("Topic", {"topic": body.event.Topic}) if isinstance(body.event, TopicEvent) else (body.event, {})
    )
    return {
        "event_type": event,
        "filter": filter_,
        "mode": mode,
        "label": label,
        "transaction": {"priority": priority, "label": label, "task_lists": [{"tasks": tasks}]},
    }
