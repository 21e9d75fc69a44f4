"""The robot-node base class: what a robot offers and how it runs tasks.

A concrete node lists its resources and implements :meth:`RobotNode.execute`;
a link (:class:`~txrobot.shared.robot.InProcessLink` in this process, the
gateway's Thrift protocol across processes) connects it to the control plane:
registration, heartbeats, task commands, fencing and results.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from txrobot.shared.models import Lease, Resource, RobotPose, Task

__all__ = ["RobotNode", "TaskContext"]

Publisher = Callable[[str, Mapping[str, Any]], Awaitable[None]]


@dataclass
class TaskContext:
    """What a running task may use besides its arguments."""

    run_id: str
    """Identifies this run in progress and result reports."""
    leases: Sequence[Lease]
    """The leases the command was sent under."""
    publish: Publisher
    """Publish an event (e.g. ``PersonDetected``) on behalf of the robot."""
    progress: Callable[[float, str], Awaitable[None]]
    """Report progress: a fraction in [0, 1] and a short message."""


class RobotNode(ABC):
    """One robot: its resources and its tasks."""

    def __init__(self, robot_id: str) -> None:
        self.robot_id = robot_id

    @abstractmethod
    def resources(self) -> list[Resource]:
        """The resources this robot registers."""

    @abstractmethod
    async def execute(self, task: Task, context: TaskContext) -> Mapping[str, Any]:
        """Run ``task`` to completion and return its output.

        Raise :class:`~txrobot.shared.robot.TaskFailed` if it cannot complete;
        the coroutine is cancelled when the task is cancelled or fenced off.
        """

    async def stop_motion(self) -> None:  # noqa: B027 - optional hook
        """Stop every motion at once (emergency stop)."""

    def pose(self) -> RobotPose | None:
        """The robot's current pose, if it has one."""
        return None
