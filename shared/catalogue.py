"""What the system knows how to lease, run and react to.

The catalogue holds the resource kinds (with their sharing), the task kinds
(with the resource kinds each needs and the schema of its parameters,
:mod:`txrobot.shared.task_parameters`) and the event types. Services validate
requests against it. :func:`default_catalogue` knows the Loomo, whose
resources and tasks come from :mod:`txrobot.shared.loomo`; a deployment with
other robots extends a catalogue with :meth:`Catalogue.add_resource_kind`,
:meth:`Catalogue.add_task_kind` and :meth:`Catalogue.add_event_type`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar

from pydantic import Field

from txrobot.shared.bus import matches, validate_pattern
from txrobot.shared.loomo import LOOMO_BAD_USER_RESPONSE, LOOMO_BASE, LOOMO_RESOURCES, LOOMO_TASKS
from txrobot.shared.models import Sharing
from txrobot.shared.task_parameters import OpenParameters, TaskParameters, TaskSite, TaskTiming

__all__ = [
    "EMERGENCY_STOP",
    "SYSTEM_TOPIC_PREFIXES",
    "INTERNAL_TASKS",
    "SYSTEM_EVENT_TYPES",
    "Catalogue",
    "EmergencyStopParameters",
    "MAX_WAIT_SECONDS",
    "TaskKind",
    "WaitParameters",
    "default_catalogue",
]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")

#: The task that stops all motion; it outranks every priority.
EMERGENCY_STOP = "EmergencyStop"

#: Task kinds the transaction service runs itself, without a robot.
INTERNAL_TASKS = frozenset({"Wait"})

#: Topics the services publish; triggers may react to them.
SYSTEM_EVENT_TYPES = (
    "resource.registered",
    "resource.online",
    "resource.offline",
    "resource.removed",
    "resource.leased",
    "resource.freed",
    "lease.displaced",
    "robot.registered",
    "robot.unregistered",
    "robot.connected",
    "scheduler.leading",
    "robot.pose",
    "transaction.queued",
    "transaction.running",
    "transaction.finished",
    "transaction.aborted",
    "transaction.removed",
    "task.started",
    "task.progress",
    "task.finished",
    "task.failed",
    "trigger.registered",
    "trigger.fired",
    "trigger.failed",
    "trigger.removed",
    "parameter.changed",
    "llm.request.received",
    "llm.choice.ready",
    "llm.choices.ready",
    "llm.failed",
    "llm.choice.selected",
    "llm.verdict",
    "llm.executed",
)


#: Topic prefixes that belong to the services: clients and robots may not publish on them.
SYSTEM_TOPIC_PREFIXES = (
    "resource.",
    "transaction.",
    "task.",
    "trigger.",
    "parameter.",
    "robot.",
    "lease.",
    "llm.",
    "scheduler.",
    "_reply.",
)


MAX_WAIT_SECONDS = 3600.0
"""The longest ``Wait``."""

EMERGENCY_STOP_CONFIRM_S = 5.0
"""Seconds a robot has to confirm an emergency stop."""


class WaitParameters(TaskParameters):
    """``{"seconds"}``: wait that long (run by the transaction service on its clock)."""

    exact: ClassVar[bool] = True

    seconds: Annotated[float, Field(ge=0, le=MAX_WAIT_SECONDS)]

    def expected_s(self, site: TaskSite) -> float:
        return self.seconds


class EmergencyStopParameters(TaskParameters):
    """No parameters; a robot that does not confirm within :data:`EMERGENCY_STOP_CONFIRM_S` is named."""

    def limit_s(self, site: TaskSite, timing: TaskTiming | None = None) -> float:
        return self.timeout_s if self.timeout_s is not None else EMERGENCY_STOP_CONFIRM_S


@dataclass(frozen=True)
class TaskKind:
    """A task the system can run."""

    name: str
    """Task kind, e.g. ``LoomoDrive``."""
    resources: tuple[str, ...]
    """Resource kinds the task needs, e.g. ``("LoomoBase",)``."""
    description: str = ""
    """One line for documentation and the API."""
    parameters: type[TaskParameters] = OpenParameters
    """The schema of its parameters (checked on submission; its timeout is derived from them)."""

    def check(self, parameters: dict[str, Any], *, locations: Any = None) -> TaskParameters:
        """``parameters`` as the schema reads them; pydantic's ``ValidationError`` if it refuses them.

        ``locations`` (the map's named locations), when given, is what a named target must be one of.
        """
        return self.parameters.model_validate(parameters, context={"locations": locations})


@dataclass
class Catalogue:
    """Resource kinds, task kinds and event types known to the system."""

    resource_kinds: dict[str, Sharing] = field(default_factory=dict)
    """Resource kind -> whether it is exclusive or shared."""
    task_kinds: dict[str, TaskKind] = field(default_factory=dict)
    """Task kind name -> its definition."""
    event_types: set[str] = field(default_factory=lambda: set(SYSTEM_EVENT_TYPES))
    """Event types (topics) that triggers may react to."""

    def add_resource_kind(self, kind: str, sharing: Sharing) -> None:
        """Declare a resource kind."""
        _check_name(kind, "resource kind")
        self.resource_kinds[kind] = Sharing(sharing)

    def add_task_kind(
        self,
        name: str,
        resources: Iterable[str],
        description: str = "",
        parameters: type[TaskParameters] = OpenParameters,
    ) -> None:
        """Declare a task kind, the resource kinds it needs and the schema of its parameters."""
        _check_name(name, "task kind")
        needed = tuple(resources)
        unknown = [kind for kind in needed if kind not in self.resource_kinds]
        if unknown:
            raise ValueError(f"task kind {name!r} needs unknown resource kinds {unknown}")
        self.task_kinds[name] = TaskKind(name, needed, description, parameters)

    def add_event_type(self, event_type: str) -> None:
        """Declare an event type (a concrete topic)."""
        validate_pattern(event_type)
        self.event_types.add(event_type)

    def is_publishable(self, event_type: str) -> bool:
        """Whether clients and robots may publish ``event_type`` (a known, non-system type)."""
        return event_type in self.event_types and not event_type.startswith(SYSTEM_TOPIC_PREFIXES)

    def knows_event_pattern(self, pattern: str) -> bool:
        """Whether ``pattern`` matches at least one known event type."""
        return any(matches(pattern, event_type) for event_type in self.event_types)


def _check_name(name: str, what: str) -> None:
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"invalid {what} name {name!r}: letters, digits and '_', starting with a letter")


def default_catalogue() -> Catalogue:
    """The Loomo Segway's resources, tasks and events (thesis 3.2.2)."""
    catalogue = Catalogue()
    for kind, sharing in LOOMO_RESOURCES.values():
        catalogue.add_resource_kind(kind, sharing)
    tasks = {
        **LOOMO_TASKS,
        EMERGENCY_STOP: ((LOOMO_BASE,), "Stop all motion of every robot.", EmergencyStopParameters),
        "Wait": ((), "Wait a number of seconds (run by the transaction service).", WaitParameters),
    }
    for name, (resources, description, parameters) in tasks.items():
        catalogue.add_task_kind(name, resources, description, parameters)
    for event_type in (
        "PersonDetected",
        "PersonFall",
        "DangerousStateDetected",
        LOOMO_BAD_USER_RESPONSE,
        "Topic",
    ):
        catalogue.add_event_type(event_type)
    return catalogue
