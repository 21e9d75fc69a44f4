"""Errors of robot nodes.

Hierarchy::

    RobotError
    └── TaskFailed        a task could not be completed (reason in the message)
        └── TaskRefused   a task the node will not start (unknown kind, bad arguments, stale lease)
"""

from __future__ import annotations

__all__ = ["RobotError", "TaskFailed", "TaskRefused"]


class RobotError(Exception):
    """Base of robot-node errors; keyword arguments are kept as attributes."""

    def __init__(self, message: str, **context: object) -> None:
        super().__init__(message)
        self.context = context
        for key, value in context.items():
            setattr(self, key, value)


class TaskFailed(RobotError):
    """The task did not complete."""


class TaskRefused(TaskFailed):
    """The node refuses to start the task."""
