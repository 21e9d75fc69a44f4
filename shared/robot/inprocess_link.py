"""Connects a :class:`RobotNode` to the control plane in the same process.

Commands arrive on the bus (``robot.<id>.task.start`` requests,
``robot.<id>.task.cancel``, ``resource.leased``; see
:mod:`txrobot.services.transaction.bus_dispatcher`); reports go to the bus and
to the resource service's API.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from txrobot.shared.bus import Bus, Subscription, SubscriptionClosed
from txrobot.shared.clock import Clock
from txrobot.shared.models import Event, Lease, Resource, RobotPose, Task, TaskResult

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
        await self._bus.publish(f"robot.{robot}.task.result", result.model_dump(mode="json"), source=robot)

    async def report_progress(self, robot: str, run_id: str, fraction: float, message: str) -> None:
        payload = {"run_id": run_id, "fraction": fraction, "message": message}
        await self._bus.publish(f"robot.{robot}.task.progress", payload, source=robot)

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
        self._bus = bus
        self._servers: list[asyncio.Task[None]] = []

    async def start(self) -> None:
        """Subscribe to commands, register and start beating (idempotent)."""
        if self._servers:
            return
        commands = self._bus.subscribe(f"robot.{self.robot}.task.*", maxsize=4096, owner=None)
        leases = self._bus.subscribe("resource.leased", maxsize=65536, owner=None)
        await super().start()
        self._servers = [
            asyncio.create_task(_serve(commands, self._on_command), name=f"{self.robot}-commands"),
            asyncio.create_task(_serve(leases, self._on_leased), name=f"{self.robot}-fence"),
        ]

    async def _shutdown(self) -> None:
        for task in self._servers:
            task.cancel()
        for task in self._servers:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._servers = []
        await super()._shutdown()

    async def _on_command(self, event: Event) -> None:
        if event.type.endswith(".task.start"):
            try:
                run_id = str(event.payload["run_id"])
                task = Task.model_validate(event.payload["task"])
                leases = [Lease.model_validate(item) for item in event.payload["leases"]]
            except (KeyError, TypeError, ValueError) as exc:
                await self._bus.reply(
                    event, {"accepted": False, "reason": f"bad command: {exc}"}, source=self.robot
                )
                return
            accepted, reason = self.start_task(run_id, task, leases)
            await self._bus.reply(event, {"accepted": accepted, "reason": reason}, source=self.robot)
        elif event.type.endswith(".task.cancel"):
            self.cancel_task(str(event.payload.get("run_id", "")))

    async def _on_leased(self, event: Event) -> None:
        with contextlib.suppress(KeyError, TypeError, ValueError):
            self.lease_changed(Lease.model_validate(event.payload["lease"]))


async def _serve(subscription: Subscription, handler) -> None:
    with contextlib.suppress(SubscriptionClosed):
        try:
            async for event in subscription:
                await handler(event)
        finally:
            subscription.close()
