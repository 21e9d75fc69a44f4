"""Task commands over the bus.

Protocol (topics, payloads):

* ``robot.<robot>.task.start`` (request): ``{run_id, task, leases}``; the node
  replies ``{accepted: bool, reason}``; it refuses a lease whose epoch is older
  than the newest it has seen for that resource.
* ``robot.<robot>.task.cancel``: ``{run_id}``; the node stops the task and
  reports it CANCELLED.
* ``robot.<robot>.task.result``: ``{run_id, status, reason, output}`` (a
  :class:`~txrobot.shared.models.TaskResult`), published by the node.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Sequence

from txrobot.shared.bus import Bus, RequestTimeout, SubscriptionClosed
from txrobot.shared.models import Lease, Task, TaskResult, TaskStatus

from .dispatcher import TaskDispatcher

__all__ = ["BusTaskDispatcher"]


class BusTaskDispatcher(TaskDispatcher):
    """Sends task commands to robot nodes over the bus and awaits their results."""

    def __init__(self, bus: Bus, *, start_timeout: float = 5.0, cancel_timeout: float = 2.0) -> None:
        if start_timeout <= 0 or cancel_timeout <= 0:
            raise ValueError("start_timeout and cancel_timeout must be positive")
        self._bus = bus
        self.start_timeout = start_timeout
        self.cancel_timeout = cancel_timeout
        self._pending: dict[str, asyncio.Future[TaskResult]] = {}
        self._robot_of: dict[str, str] = {}
        self._reader: asyncio.Task[None] | None = None

    async def start(self) -> None:
        if self._reader is None:
            results = self._bus.subscribe("robot.*.task.result", maxsize=65536, owner=None)
            self._reader = asyncio.create_task(self._read(results), name="task-results")

    async def stop(self) -> None:
        if self._reader is not None:
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
            self._reader = None

    async def run(self, robot: str, task: Task, leases: Sequence[Lease], run_id: str) -> TaskResult:
        await self.start()
        future = self._pending[run_id] = asyncio.get_running_loop().create_future()
        self._robot_of[run_id] = robot
        try:
            accepted = await self._send_start(robot, task, leases, run_id)
            if accepted is not None:
                return accepted
            return await asyncio.shield(future)
        except asyncio.CancelledError:
            await self._cancel(robot, run_id, future)
            raise
        finally:
            self._pending.pop(run_id, None)
            self._robot_of.pop(run_id, None)

    def robot_lost(self, robot: str) -> None:
        for run_id, owner in list(self._robot_of.items()):
            future = self._pending.get(run_id)
            if owner == robot and future is not None and not future.done():
                reason = f"robot {robot!r} went offline"
                future.set_result(TaskResult(run_id=run_id, status=TaskStatus.FAILED, reason=reason))

    async def _send_start(
        self, robot: str, task: Task, leases: Sequence[Lease], run_id: str
    ) -> TaskResult | None:
        payload = {
            "run_id": run_id,
            "task": task.model_dump(mode="json"),
            "leases": [lease.model_dump(mode="json") for lease in leases],
        }
        try:
            reply = await self._bus.request(
                f"robot.{robot}.task.start", payload, timeout=self.start_timeout, source="transaction"
            )
        except RequestTimeout:
            return TaskResult(
                run_id=run_id, status=TaskStatus.FAILED, reason=f"robot {robot!r} did not answer"
            )
        if not reply.payload.get("accepted"):
            reason = str(reply.payload.get("reason", "refused"))
            return TaskResult(
                run_id=run_id, status=TaskStatus.FAILED, reason=f"robot {robot!r} refused: {reason}"
            )
        return None

    async def _cancel(self, robot: str, run_id: str, future: asyncio.Future[TaskResult]) -> None:
        if future.done():
            return
        with contextlib.suppress(Exception):
            await self._bus.publish(f"robot.{robot}.task.cancel", {"run_id": run_id}, source="transaction")
        with contextlib.suppress(TimeoutError, asyncio.CancelledError):
            await asyncio.wait_for(asyncio.shield(future), self.cancel_timeout)

    async def _read(self, results) -> None:
        with contextlib.suppress(SubscriptionClosed):
            async for event in results:
                future = self._pending.get(str(event.payload.get("run_id", "")))
                if future is None or future.done():
                    continue
                try:
                    future.set_result(TaskResult.model_validate(event.payload))
                except ValueError as exc:
                    future.set_result(
                        TaskResult(
                            run_id=event.payload["run_id"],
                            status=TaskStatus.FAILED,
                            reason=f"bad result: {exc}",
                        )
                    )
