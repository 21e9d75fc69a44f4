"""Connects a :class:`RobotNode` to the control plane in the same process.

Commands arrive on the bus (the robot-task protocol of
:mod:`txrobot.shared.robot.bus_protocol`); reports go to the bus and to the
resource service's API.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from txrobot.shared.bus import Bus
from txrobot.shared.clock import Clock
from txrobot.shared.models import Lease, Resource, RobotPose, TaskResult

from .bus_protocol import CommandServer, StartReply, StartTask, TaskProgress, publish_progress, publish_result
from .node import RobotNode
from .runtime import NodeRuntime
from .uplink import Uplink

__all__ = ["BusUplink", "InProcessLink", "ResourceRegistry"]


class ResourceRegistry(Protocol):
    """The part of the resource service a robot node uses."""

    async def register_robot(self, robot: str, resources: Sequence[Resource]) -> list[Resource]: ...

    async def heartbeat(self, robot: str) -> None: ...

    async def unregister_robot(self, robot: str) -> None: ...


class BusUplink(Uplink):
    """Reports over the in-process bus and the resource service's API."""

    def __init__(self, bus: Bus, registry: ResourceRegistry) -> None:
        self._bus = bus
        self._registry = registry

    async def register(self, robot: str, resources: Sequence[Resource]) -> list[Resource]:
        return await self._registry.register_robot(robot, resources)

    async def heartbeat(self, robot: str) -> None:
        await self._registry.heartbeat(robot)

    async def unregister(self, robot: str) -> None:
        await self._registry.unregister_robot(robot)

    async def report_result(self, robot: str, result: TaskResult) -> None:
        await publish_result(self._bus, robot, result)

    async def report_progress(self, robot: str, run_id: str, fraction: float, message: str) -> None:
        progress = TaskProgress(run_id=run_id, fraction=fraction, message=message)
        await publish_progress(self._bus, robot, progress)

    async def publish_event(self, robot: str, event_type: str, payload: Mapping[str, Any]) -> None:
        await self._bus.publish(event_type, {"robot": robot, **payload}, source=robot)

    async def publish_pose(self, pose: RobotPose) -> None:
        await self._bus.publish("robot.pose", pose.model_dump(mode="json"), source=pose.robot)


class InProcessLink(NodeRuntime):
    """A node runtime fed by bus commands in the same process."""

    def __init__(
        self,
        node: RobotNode,
        bus: Bus,
        resources: ResourceRegistry,
        *,
        clock: Clock | None = None,
        heartbeat_interval: float = 0.5,
    ) -> None:
        super().__init__(node, BusUplink(bus, resources), clock=clock, heartbeat_interval=heartbeat_interval)
        self._commands = CommandServer(bus, self.robot, self, source=self.robot)
        self._serving = False

    async def start(self) -> None:
        """Subscribe to commands, register and start beating (idempotent)."""
        if self._serving:
            return
        self._serving = True
        self._commands.start()
        await super().start()

    async def _shutdown(self) -> None:
        await self._commands.close()
        self._serving = False
        await super()._shutdown()

    # -- CommandHandler -------------------------------------------------------

    async def start_run(self, command: StartTask) -> StartReply:
        accepted, reason = self.start_task(command.run_id, command.task, command.leases)
        return StartReply(accepted=accepted, reason=reason)

    async def cancel_run(self, run_id: str) -> None:
        self.cancel_task(run_id)

    async def observe_lease(self, lease: Lease) -> None:
        self.lease_changed(lease)
