"""What every task kind's parameters follow, and how long a task may run.

Each task kind of the catalogue (:class:`~txrobot.shared.catalogue.TaskKind`)
names a :class:`TaskParameters` model: the one schema of its parameters,
checked when a transaction is submitted. The model also knows how long the
task should take (:meth:`TaskParameters.expected_s`); the transaction service
aborts a task that runs past its :meth:`TaskParameters.limit_s` and tells the
robot to cancel it. ``timeout_s`` overrides the derived timeout, up to
:data:`MAX_TASK_TIMEOUT_S`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "MAX_TASK_TIMEOUT_S",
    "TASK_TIMING",
    "OpenParameters",
    "TaskParameters",
    "TaskSite",
    "TaskTiming",
]

MAX_TASK_TIMEOUT_S = 3600.0
"""The longest any one task may run (and the largest ``timeout_s``)."""


@dataclass(frozen=True)
class TaskTiming:
    """How an expected duration becomes a timeout: ``min(expected * factor, max_s) + slack_s``."""

    factor: float = 3.0
    """Headroom for a slow run (acceleration, detours, a busy machine)."""
    slack_s: float = 10.0
    """Added to every derived timeout (start-up, reporting the result)."""
    max_s: float = MAX_TASK_TIMEOUT_S
    """The timeout when the duration cannot be told, and the cap of ``expected * factor``."""


TASK_TIMING = TaskTiming()
"""The timing rules the transaction service and the simulated Loomo use."""


@dataclass(frozen=True)
class TaskSite:
    """What a task's duration depends on besides its parameters."""

    start: tuple[float, float] | None = None
    """The robot's position (map centimetres) when the task starts, if known."""
    locations: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    """The map's named locations: name -> ``{"x_cm", "y_cm"}``."""


class TaskParameters(BaseModel):
    """The parameters of one task kind: strict types, no unknown keys, finite numbers.

    Subclasses declare their fields and :meth:`expected_s`. A field's check
    may need the map: pass ``context={"locations": {...}}`` to
    ``model_validate``.
    """

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)

    exact: ClassVar[bool] = False
    """Whether :meth:`expected_s` is the duration itself (a wait), so no ``factor`` applies."""

    timeout_s: float | None = Field(
        None, gt=0, le=MAX_TASK_TIMEOUT_S, description="Seconds after which the task is aborted."
    )

    def expected_s(self, site: TaskSite) -> float | None:
        """Seconds the task takes when all goes well; ``None`` if that cannot be told here."""
        return None

    def limit_s(self, site: TaskSite, timing: TaskTiming = TASK_TIMING) -> float:
        """Seconds after which the task counts as failed: ``timeout_s``, else derived from the parameters."""
        if self.timeout_s is not None:
            return self.timeout_s
        expected = self.expected_s(site)
        if expected is None:
            return timing.max_s
        bound = expected if self.exact else min(expected * timing.factor, timing.max_s)
        return bound + timing.slack_s


class OpenParameters(TaskParameters):
    """Any parameters: the schema of a task kind that declares none (only ``timeout_s`` is checked)."""

    model_config = ConfigDict(extra="allow")
