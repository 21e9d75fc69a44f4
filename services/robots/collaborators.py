"""What the robot port needs of the rest of the control plane (typed collaborators).

In one process the resource service and the control plane satisfy these as they are; a robot port
in a gateway process gets their proxies over the bus (:class:`~txrobot.services.remote.RemoteRobots`
and :class:`~txrobot.services.remote.RemotePlane`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from txrobot.shared.models import Resource

__all__ = ["RobotRegistry", "RunLedger"]


class RobotRegistry(Protocol):
    """The resource service's robot-facing part: registration, heartbeats, reachability."""

    async def register_robot(
        self, robot: str, resources: Sequence[Resource], *, unreachable: str | None = None
    ) -> list[Resource]:
        """Register (or re-register) ``robot``; its resources as registered."""
        ...

    async def heartbeat(self, robot: str) -> None:
        """Record a heartbeat (``UnknownRobot`` if the robot is not registered)."""
        ...

    async def unregister_robot(self, robot: str) -> None:
        """Remove the robot and its resources."""
        ...

    async def set_reachable(self, robot: str, reason: str | None) -> None:
        """Mark the robot unreachable (``reason``) or reachable (``None``)."""
        ...


class RunLedger(Protocol):
    """Which task runs of a robot the scheduler awaits results of."""

    async def robot_runs(self, robot: str) -> list[str]:
        """The robot's runs still to report (a robot port it reconnects to accepts their results)."""
        ...
