"""Errors of robot nodes.

Hierarchy::

    RobotError
    └── TaskFailed        a task could not be completed (reason in the message)
        └── TaskRefused   a task the node will not start (unknown kind, bad arguments, stale lease)
"""

from __future__ import annotations

from txrobot.shared.exceptions import TxrobotError

__all__ = ["RobotError", "TaskFailed", "TaskRefused"]


class RobotError(TxrobotError):
    """Base of robot-node errors; keyword arguments are kept as attributes."""


class TaskFailed(RobotError):
    """The task did not complete."""


class TaskRefused(TaskFailed):
    """The node refuses to start the task."""
