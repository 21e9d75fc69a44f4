"""How a robot node reaches the control plane: the calls of RobotGateway.

One implementation per transport: :class:`~txrobot.shared.robot.inprocess_link.BusUplink`
(same process) and :class:`~txrobot.shared.robot.thrift_link.ThriftUplink`
(the Thrift robot-node protocol).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

from txrobot.shared.models import Resource, RobotPose, TaskResult

__all__ = ["Uplink"]


class Uplink(ABC):
    """The node-to-server half of the robot-node protocol."""

    @abstractmethod
    async def register(self, robot: str, resources: Sequence[Resource]) -> list[Resource]:
        """Register the robot; returns the resources as registered (with epochs)."""

    @abstractmethod
    async def heartbeat(self, robot: str) -> None:
        """Keep the robot's resources online."""

    @abstractmethod
    async def unregister(self, robot: str) -> None:
        """Remove the robot and its resources."""

    @abstractmethod
    async def report_result(self, robot: str, result: TaskResult) -> None:
        """Report a task's outcome."""

    @abstractmethod
    async def report_progress(self, robot: str, run_id: str, fraction: float, message: str) -> None:
        """Report a running task's progress."""

    @abstractmethod
    async def publish_event(self, robot: str, event_type: str, payload: Mapping[str, Any]) -> None:
        """Publish a sensor event on the robot's behalf."""

    @abstractmethod
    async def publish_pose(self, pose: RobotPose) -> None:
        """Publish the robot's pose."""

    async def close(self) -> None:  # noqa: B027 - optional hook
        """Release connections (idempotent)."""
