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

from txrobot.shared.catalogue import EMERGENCY_STOP as EMERGENCY_STOP_TASK
from txrobot.shared.loomo import (
    LOOMO_DRIVE,
    LOOMO_LIMITS,
    LOOMO_ROTATE,
    LOOMO_ROTATE_HEAD,
    LOOMO_TALK,
    LOOMO_WAIT_FOR_USER_RESPONSE,
)
from txrobot.shared.models import Task, TaskList, Transaction, Trigger, TriggerMode

from . import vocabulary as v

__all__ = ["DEFAULT_RESPONSE_TIMEOUT", "TASK_TABLE", "Translation", "tasks_of", "translate"]

#: Seconds a LoomoWaitsForUserResponse waits before it counts as a bad response.
DEFAULT_RESPONSE_TIMEOUT = LOOMO_LIMITS.default_response_timeout


def _drive(instruction: v.LoomoDrivesTo) -> list[Task]:
    target = instruction.LoomoDrivesTo
    if isinstance(target, v.NamedLocation):
        return [Task(kind=LOOMO_DRIVE, parameters={"location": target.NamedLocation})]
    frame, point = (
        ("local", target.LocalCoordinateInCm)
        if hasattr(target, "LocalCoordinateInCm")
        else ("global", target.GlobalCoordinateInCm)
    )
    return [Task(kind=LOOMO_DRIVE, parameters={"x_cm": point.x, "y_cm": point.y, "frame": frame})]


def _head(instruction: v.LoomoSetsHeadRotationPitchYaw) -> list[Task]:
    head = instruction.LoomoSetsHeadRotationPitchYaw
    return [Task(kind=LOOMO_ROTATE_HEAD, parameters={"pitch": head.pitch, "yaw": head.yaw})]


def _wait(instruction: v.LoomoWaitsForUserResponse) -> list[Task]:
    expected = instruction.LoomoWaitsForUserResponse
    parameters = {"expected": expected, "timeout": DEFAULT_RESPONSE_TIMEOUT}
    return [Task(kind=LOOMO_WAIT_FOR_USER_RESPONSE, parameters=parameters)]


#: Instruction type -> the tasks it runs as (the one place the two vocabularies meet).
TASK_TABLE: dict[type, Callable[[Any], list[Task]]] = {
    v.LoomoDrivesTo: _drive,
    v.LoomoRotates: lambda i: [Task(kind=LOOMO_ROTATE, parameters={"degrees": i.LoomoRotates})],
    v.LoomoSetsHeadRotationPitchYaw: _head,
    v.LoomoSpeaks: lambda i: [Task(kind=LOOMO_TALK, parameters={"text": i.LoomoSpeaks})],
    v.LoomoWaitsForUserResponse: _wait,
}


def tasks_of(instructions: list[Any]) -> tuple[list[Task], bool]:
    """The tasks of an instruction list, and whether it asked for an emergency stop."""
    tasks: list[Task] = []
    emergency = False
    for instruction in instructions:
        if instruction == v.EMERGENCY_STOP:
            emergency = True
            continue
        tasks.extend(TASK_TABLE[type(instruction)](instruction))
    return tasks, emergency


@dataclass
class Translation:
    """What one response registers with the control plane."""

    emergency_stop: bool = False
    """Register an emergency stop first."""
    transaction: Transaction | None = None
    """The transaction of the Direct lists (task lists in parallel), if any."""
    triggers: list[Trigger] = field(default_factory=list)
    """One trigger per EventBased entry."""


def translate(
    response: v.Response, *, priority: int = 5, label: str = "llm", trigger_mode: str = "once"
) -> Translation:
    """The transactions and triggers of ``response``."""
    result = Translation()
    task_lists = []
    mode = TriggerMode(trigger_mode)
    for entry in response.entries:
        if hasattr(entry, "Direct"):
            tasks, emergency = tasks_of(entry.Direct.instructions)
            result.emergency_stop |= emergency
            if tasks:
                task_lists.append(TaskList(tasks=tasks))
        else:
            trigger = _trigger(entry, priority, label, mode)
            if trigger is not None:
                result.triggers.append(trigger)
    if task_lists:
        result.transaction = Transaction(priority=priority, label=label, task_lists=task_lists)
    return result


def _trigger(entry: v.Entry, priority: int, label: str, mode: TriggerMode) -> Trigger | None:
    body = entry.EventBased
    tasks, emergency = tasks_of(body.instructions)
    if emergency:
        tasks = [Task(kind=EMERGENCY_STOP_TASK)]  # the stop outranks the rest of the list
    if not tasks:
        return None
    event, filter_ = (
        ("Topic", {"topic": body.event.Topic}) if isinstance(body.event, v.TopicEvent) else (body.event, {})
    )
    transaction = Transaction(priority=priority, label=label, task_lists=[TaskList(tasks=tasks)])
    return Trigger(event_type=event, filter=filter_, mode=mode, label=label, transaction=transaction)
