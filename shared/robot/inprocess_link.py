"""Connects a :class:`RobotNode` to the control plane in the same process.

It registers the node's resources, sends heartbeats, answers task commands
on ``robot.<id>.task.*`` (see :mod:`txrobot.services.transaction.bus_dispatcher`
for the protocol), checks lease epochs, publishes results and the pose.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from txrobot.shared.bus import Bus, SubscriptionClosed
from txrobot.shared.catalogue import EMERGENCY_STOP
from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.models import Event, Lease, Resource, Task, TaskStatus

from ._fence import EpochFence
from .exceptions import TaskFailed, TaskRefused
from .node import RobotNode, TaskContext

__all__ = ["InProcessLink", "ResourceRegistry"]

log = logging.getLogger(__name__)


class ResourceRegistry(Protocol):
    """The part of the resource service a robot node uses."""

    async def register_robot(self, robot: str, resources: Sequence[Resource]) -> list[Resource]: ...

    async def heartbeat(self, robot: str) -> None: ...

    async def unregister_robot(self, robot: str) -> None: ...


class InProcessLink:
    """Runs a node against an in-process bus and resource service."""

    def __init__(
        self,
        node: RobotNode,
        bus: Bus,
        resources: ResourceRegistry,
        *,
        clock: Clock | None = None,
        heartbeat_interval: float = 0.5,
    ) -> None:
        if heartbeat_interval <= 0:
            raise ValueError(f"heartbeat_interval must be positive, got {heartbeat_interval}")
        self.node = node
        self._bus = bus
        self._resources = resources
        self._clock = clock or MonotonicClock()
        self.heartbeat_interval = heartbeat_interval
        self.fence = EpochFence()
        self._own: set[str] = set()
        self._running: dict[str, tuple[asyncio.Task[None], list[Lease]]] = {}
        self._tasks: list[asyncio.Task[None]] = []
        self.refused = 0
        self._silent = False

    @property
    def robot(self) -> str:
        return self.node.robot_id

    async def start(self) -> None:
        """Register and start serving (idempotent)."""
        if self._tasks:
            return
        commands = self._bus.subscribe(f"robot.{self.robot}.task.*", maxsize=4096, owner=None)
        leases = self._bus.subscribe("resource.leased", maxsize=65536, owner=None)
        registered = await self._resources.register_robot(self.robot, self.node.resources())
        self._own = {r.id for r in registered}
        for resource in registered:
            self.fence.observe(resource.id, resource.epoch)
        self._tasks = [
            asyncio.create_task(self._serve(commands, self._on_command), name=f"{self.robot}-commands"),
            asyncio.create_task(self._serve(leases, self._on_leased), name=f"{self.robot}-fence"),
            asyncio.create_task(self._heartbeats(), name=f"{self.robot}-heartbeat"),
        ]
        await self.publish_pose()

    async def stop(self, *, unregister: bool = False) -> None:
        """Stop serving (idempotent); running tasks report CANCELLED, heartbeats stop."""
        await self._shutdown()
        if unregister:
            with contextlib.suppress(Exception):
                await self._resources.unregister_robot(self.robot)

    async def crash(self) -> None:
        """Die like a node whose process is killed: no results, no heartbeats, nothing more."""
        self._silent = True
        await self._shutdown()

    async def _shutdown(self) -> None:
        for task, _ in list(self._running.values()):
            task.cancel()
        for task in self._tasks:
            task.cancel()
        for task in [*self._tasks, *(t for t, _ in self._running.values())]:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks = []

    async def publish(self, topic: str, payload: Mapping[str, Any]) -> None:
        """Publish an event on behalf of the robot."""
        await self._bus.publish(topic, {"robot": self.robot, **payload}, source=self.robot)

    async def publish_pose(self) -> None:
        """Publish ``robot.pose`` if the node has a pose."""
        pose = self.node.pose()
        if pose is not None:
            await self._bus.publish("robot.pose", pose.model_dump(mode="json"), source=self.robot)

    # -- commands ---------------------------------------------------------

    async def _on_command(self, event: Event) -> None:
        if event.type.endswith(".task.start"):
            await self._on_start(event)
        elif event.type.endswith(".task.cancel"):
            entry = self._running.get(str(event.payload.get("run_id", "")))
            if entry is not None:
                entry[0].cancel()

    async def _on_start(self, event: Event) -> None:
        try:
            run_id, task, leases = self._parse_start(event.payload)
        except (TaskRefused, ValueError, KeyError, TypeError) as exc:
            self.refused += 1
            await self._bus.reply(event, {"accepted": False, "reason": str(exc)}, source=self.robot)
            return
        await self._bus.reply(event, {"accepted": True}, source=self.robot)
        runner = asyncio.create_task(self._run(run_id, task, leases), name=f"{self.robot}-{run_id}")
        self._running[run_id] = (runner, leases)

    def _parse_start(self, payload: Mapping[str, Any]) -> tuple[str, Task, list[Lease]]:
        run_id = str(payload["run_id"])
        task = Task.model_validate(payload["task"])
        leases = [Lease.model_validate(item) for item in payload["leases"]]
        if run_id in self._running:
            raise TaskRefused(f"run {run_id!r} is already running", run_id=run_id)
        for lease in leases:
            if lease.resource_id not in self._own:
                raise TaskRefused(f"resource {lease.resource_id!r} is not {self.robot}'s", run_id=run_id)
            if not self.fence.is_current(lease.resource_id, lease.epoch):
                raise TaskRefused(
                    f"stale lease of {lease.resource_id!r}: epoch {lease.epoch} < "
                    f"{self.fence.newest(lease.resource_id)}",
                    run_id=run_id,
                )
        for lease in leases:
            self.fence.observe(lease.resource_id, lease.epoch)
        return run_id, task, leases

    async def _run(self, run_id: str, task: Task, leases: list[Lease]) -> None:
        status, reason, output = TaskStatus.SUCCEEDED, "", {}
        try:
            if task.kind == EMERGENCY_STOP:
                await self.node.stop_motion()
            else:
                output = dict(await self.node.execute(task, self._context(run_id, leases)))
        except asyncio.CancelledError:
            status, reason = TaskStatus.CANCELLED, "cancelled"
        except TaskFailed as exc:
            status, reason = TaskStatus.FAILED, str(exc)
        except Exception as exc:  # a node bug must still produce a result
            log.exception("task %s crashed on %s", run_id, self.robot)
            status, reason = TaskStatus.FAILED, f"node error: {exc}"
        finally:
            self._running.pop(run_id, None)
        if self._silent:
            return
        await self._bus.publish(
            f"robot.{self.robot}.task.result",
            {"run_id": run_id, "status": status.value, "reason": reason, "output": output},
            source=self.robot,
        )
        await self.publish_pose()

    def _context(self, run_id: str, leases: list[Lease]) -> TaskContext:
        async def progress(fraction: float, message: str) -> None:
            await self._bus.publish(
                f"robot.{self.robot}.task.progress",
                {"run_id": run_id, "fraction": max(0.0, min(1.0, fraction)), "message": message},
                source=self.robot,
            )

        return TaskContext(run_id=run_id, leases=leases, publish=self.publish, progress=progress)

    async def _on_leased(self, event: Event) -> None:
        lease = event.payload.get("lease", {})
        rid, epoch = lease.get("resource_id"), int(lease.get("epoch", 0))
        if rid not in self._own or not self.fence.observe(rid, epoch):
            return
        for task, leases in list(self._running.values()):
            if any(held.resource_id == rid and held.epoch < epoch for held in leases):
                task.cancel()  # fenced off: a newer holder owns the resource

    # -- loops -----------------------------------------------------------

    async def _serve(self, subscription, handler) -> None:
        with contextlib.suppress(SubscriptionClosed):
            try:
                async for event in subscription:
                    await handler(event)
            finally:
                subscription.close()

    async def _heartbeats(self) -> None:
        while True:
            await self._clock.sleep(self.heartbeat_interval)
            try:
                await self._resources.heartbeat(self.robot)
            except Exception as exc:  # keep beating: the server may come back
                log.warning("heartbeat of %s failed: %s", self.robot, exc)
