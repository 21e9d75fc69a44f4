"""The transport-independent half of a robot node.

:class:`NodeRuntime` runs a :class:`RobotNode` against an :class:`Uplink`:
it registers, beats, starts tasks after checking their leases against the
epoch fence, cancels them, cancels tasks whose lease a newer holder
superseded, and reports every outcome exactly once. When no heartbeat got
through for ``gateway_timeout`` seconds, the server has given the robot's
leases up: the runtime cancels its running tasks itself, so that nothing
keeps moving that nobody holds. Links add the inbound half (commands from
the bus or from a Thrift server) and call :meth:`start_task`,
:meth:`cancel_task` and :meth:`lease_changed`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Mapping
from typing import Any

from txrobot.shared.catalogue import EMERGENCY_STOP
from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.models import Lease, Task, TaskResult, TaskStatus

from ._fence import EpochFence
from .exceptions import TaskFailed, TaskRefused
from .node import RobotNode, TaskContext
from .uplink import Uplink

__all__ = ["DEFAULT_GATEWAY_TIMEOUT", "NodeRuntime"]

log = logging.getLogger(__name__)

DEFAULT_GATEWAY_TIMEOUT = 3.0
"""The server's default heartbeat timeout (the parameter ``heartbeat.timeout``)."""


class NodeRuntime:
    """Registration, heartbeats, fencing and task execution for one node."""

    def __init__(
        self,
        node: RobotNode,
        uplink: Uplink,
        *,
        clock: Clock | None = None,
        heartbeat_interval: float = 0.5,
        gateway_timeout: float = DEFAULT_GATEWAY_TIMEOUT,
    ) -> None:
        """``gateway_timeout``: seconds without a heartbeat getting through after which running tasks
        are cancelled (the server's heartbeat timeout: it has given the leases up by then)."""
        if heartbeat_interval <= 0 or gateway_timeout <= 0:
            raise ValueError(
                f"heartbeat_interval and gateway_timeout must be positive, got {heartbeat_interval}, "
                f"{gateway_timeout}"
            )
        self.node = node
        self.uplink = uplink
        self._clock = clock or MonotonicClock()
        self.heartbeat_interval = heartbeat_interval
        self.gateway_timeout = gateway_timeout
        self._last_contact = self._clock.now()
        self._why: dict[str, str] = {}
        self.fence = EpochFence()
        self.refused = 0
        self._own: set[str] = set()
        self._running: dict[str, tuple[asyncio.Task[None], list[Lease]]] = {}
        self._beater: asyncio.Task[None] | None = None
        self._watchdog: asyncio.Task[None] | None = None
        self._silent = False

    @property
    def robot(self) -> str:
        """The robot id."""
        return self.node.robot_id

    async def start(self) -> None:
        """Register, then beat until stopped (idempotent)."""
        if self._beater is not None:
            return
        await self._register()
        self._beater = asyncio.create_task(self._heartbeats(), name=f"{self.robot}-heartbeat")
        self._watchdog = asyncio.create_task(self._watch_gateway(), name=f"{self.robot}-gateway-watchdog")

    async def _register(self) -> None:
        registered = await self.uplink.register(self.robot, self.node.resources())
        self._last_contact = self._clock.now()
        self._own = {r.id for r in registered}
        for resource in registered:
            self.fence.observe(resource.id, resource.epoch)
        await self.publish_pose()

    async def stop(self, *, unregister: bool = False) -> None:
        """Stop (idempotent): running tasks report CANCELLED, heartbeats stop."""
        await self._shutdown()
        if unregister:
            with contextlib.suppress(Exception):
                await self.uplink.unregister(self.robot)
        await self.uplink.close()

    async def crash(self) -> None:
        """Die like a killed process: no more results, heartbeats or calls."""
        self._silent = True
        await self._shutdown()
        await self.uplink.close()

    async def publish(self, event_type: str, payload: Mapping[str, Any]) -> None:
        """Publish a sensor event on the robot's behalf."""
        await self.uplink.publish_event(self.robot, event_type, payload)

    async def publish_pose(self) -> None:
        """Publish the node's pose, if it has one."""
        pose = self.node.pose()
        if pose is not None:
            await self.uplink.publish_pose(pose)

    # -- commands ---------------------------------------------------------

    def start_task(self, run_id: str, task: Task, leases: list[Lease]) -> tuple[bool, str]:
        """Start ``task`` unless a lease is stale or foreign; ``(accepted, reason)``."""
        try:
            self._check_start(run_id, leases)
        except TaskRefused as exc:
            self.refused += 1
            return False, str(exc)
        for lease in leases:
            self.fence.observe(lease.resource_id, lease.epoch)
        runner = asyncio.create_task(self._run(run_id, task, leases), name=f"{self.robot}-{run_id}")
        self._running[run_id] = (runner, leases)
        runner.add_done_callback(lambda done: self._never_ran(run_id, done))
        return True, ""

    def _never_ran(self, run_id: str, runner: asyncio.Task[None]) -> None:
        # A task cancelled before its first step skips _run entirely; report it here.
        entry = self._running.get(run_id)
        if entry is None or entry[0] is not runner:
            return
        del self._running[run_id]
        if not self._silent:
            result = TaskResult(
                run_id=run_id, status=TaskStatus.CANCELLED, reason="cancelled before it started"
            )
            asyncio.get_running_loop().create_task(self._report(result))

    def cancel_task(self, run_id: str) -> None:
        """Cancel a running task (unknown runs are ignored)."""
        entry = self._running.get(run_id)
        if entry is not None:
            entry[0].cancel()

    def lease_changed(self, lease: Lease) -> None:
        """Raise the fence; cancel tasks holding an older lease of the resource."""
        if lease.resource_id not in self._own or not self.fence.observe(lease.resource_id, lease.epoch):
            return
        for runner, leases in list(self._running.values()):
            if any(held.resource_id == lease.resource_id and held.epoch < lease.epoch for held in leases):
                runner.cancel()

    def _check_start(self, run_id: str, leases: list[Lease]) -> None:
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

    async def _run(self, run_id: str, task: Task, leases: list[Lease]) -> None:
        status, reason, output = TaskStatus.SUCCEEDED, "", {}
        try:
            if task.kind == EMERGENCY_STOP:
                await self.node.stop_motion()
            else:
                output = dict(await self.node.execute(task, self._context(run_id, leases)))
        except asyncio.CancelledError:
            status, reason = TaskStatus.CANCELLED, self._why.pop(run_id, "cancelled")
        except TaskFailed as exc:
            status, reason = TaskStatus.FAILED, str(exc)
        except Exception as exc:  # a node bug must still produce a result
            log.exception("task %s crashed on %s", run_id, self.robot)
            status, reason = TaskStatus.FAILED, f"node error: {exc}"
        finally:
            self._running.pop(run_id, None)
            self._why.pop(run_id, None)
        if not self._silent:
            await self._report(TaskResult(run_id=run_id, status=status, reason=reason, output=output))

    async def _report(self, result: TaskResult) -> None:
        with contextlib.suppress(Exception):
            await self.uplink.report_result(self.robot, result)
            await self.publish_pose()

    def _context(self, run_id: str, leases: list[Lease]) -> TaskContext:
        async def progress(fraction: float, message: str) -> None:
            with contextlib.suppress(Exception):
                await self.uplink.report_progress(self.robot, run_id, max(0.0, min(1.0, fraction)), message)

        return TaskContext(run_id=run_id, leases=leases, publish=self.publish, progress=progress)

    async def _shutdown(self) -> None:
        tasks = [runner for runner, _ in self._running.values()]
        for helper in (self._beater, self._watchdog):
            if helper is not None:
                tasks.append(helper)
        self._beater = self._watchdog = None
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def _heartbeats(self) -> None:
        while True:
            await self._clock.sleep(self.heartbeat_interval)
            try:
                await self.uplink.heartbeat(self.robot)
                self._last_contact = self._clock.now()
            except Exception as exc:  # keep beating: the server may come back
                if not _forgotten(exc):
                    log.warning("heartbeat of %s failed: %s", self.robot, exc)
                    continue
                log.warning("the server forgot %s (it restarted?); registering again", self.robot)
                with contextlib.suppress(Exception):
                    await self._register()

    async def _watch_gateway(self) -> None:
        """Cancel the running tasks once no heartbeat got through for ``gateway_timeout``."""
        while True:
            await self._clock.sleep(min(self.heartbeat_interval, self.gateway_timeout / 2))
            silent_s = self._clock.now() - self._last_contact
            if self._running and silent_s > self.gateway_timeout:
                reason = f"cancelled: the gateway was unreachable for {silent_s:.1f} s"
                log.warning("%s: %s; stopping %d task(s)", self.robot, reason, len(self._running))
                for run_id, (runner, _) in list(self._running.items()):
                    self._why.setdefault(run_id, reason)
                    runner.cancel()


def _forgotten(exc: Exception) -> bool:
    """Whether a heartbeat failed because the server does not know the robot."""
    return type(exc).__name__ == "UnknownRobot" or getattr(exc, "kind", None) == "UnknownRobot"
