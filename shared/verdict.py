"""What an evaluation on the twin returns: pass / fail, the reasons, and a trace of the simulated run.

Shared by the evaluation service (which makes verdicts), the LLM service
(which keeps them with each execution) and the gateway (which serves them).
"""

from __future__ import annotations

from pydantic import BaseModel, Field

from .failures import FailureCode

__all__ = ["Failure", "FailureCode", "TraceEntry", "Verdict"]


class Failure(BaseModel):
    """One reason a plan fails."""

    code: FailureCode
    """Machine-readable reason (``unknown_location``, ``unreachable``, ``collision``, ...)."""
    message: str
    """What happened, for people (and for an LLM asked to repair its plan)."""
    task_list: int | None = None
    """Index of the task list in its transaction, if the failure belongs to one."""
    task: int | None = None
    """Index of the task in its task list, if the failure belongs to one."""
    trigger: int | None = None
    """Index of the trigger whose transaction failed; ``None`` for the direct transaction."""


class TraceEntry(BaseModel):
    """One task as it ran on the twin."""

    kind: str
    """Task kind."""
    robot: str | None
    """The simulated robot it ran on (``None`` for tasks the transaction service runs itself)."""
    task_list: int
    """Index of the task list."""
    task: int
    """Index of the task in its list."""
    trigger: int | None = None
    """Index of the trigger, for a trigger's transaction."""
    start_s: float
    """Simulated start time, seconds from the evaluation's start."""
    end_s: float
    """Simulated end time."""
    ok: bool
    """Whether the task completed."""
    path_length_cm: float | None = None
    """Length of the planned path, for drives."""
    path: list[tuple[float, float]] = Field(default_factory=list)
    """Planned path (map centimetres), for drives."""
    note: str = ""
    """Why a task was not fully checked (e.g. its target comes from the triggering event)."""


class Verdict(BaseModel):
    """The outcome of evaluating a transaction and triggers on the twin."""

    passed: bool
    """True when every task ran to completion on the twin."""
    reasons: list[Failure] = Field(default_factory=list)
    """Every failure found; empty when passed."""
    trace: list[TraceEntry] = Field(default_factory=list)
    """Each task that ran, in start order."""
    duration_s: float = 0.0
    """Simulated seconds the transaction took (the longest of the runs for triggers)."""
    assignment: dict[str, str | None] = Field(default_factory=dict)
    """``"<trigger or tx>.<task list>"`` -> the robot chosen for it (closest by path length)."""
