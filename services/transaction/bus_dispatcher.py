"""Task commands over the bus: the server side of :mod:`txrobot.shared.robot.bus_protocol`.

Every run is a :class:`StartTask` request to the robot; a refusal or no
answer in time is a FAILED result at once; otherwise the run's result
arrives on the robot's result topic (a result on another robot's topic is
ignored). Cancelling sends a :class:`CancelTask` and waits a while for the
node's CANCELLED result. A robot that went offline gets a :class:`CancelTask`
for each of its runs too (it may still hear commands), and its runs end at
once.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Sequence

from txrobot.shared.bus import Bus, RequestTimeout, Subscription, SubscriptionClosed
from txrobot.shared.catalogue import EMERGENCY_STOP
from txrobot.shared.models import Lease, Task, TaskResult, TaskStatus
from txrobot.shared.robot.bus_protocol import (
    RESULTS_PATTERN,
    CancelTask,
    StartReply,
    StartTask,
    cancel_topic,
    result_of,
    result_topic,
    start_topic,
)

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
        self._stops: set[str] = set()
        self._reader: asyncio.Task[None] | None = None

    async def start(self) -> None:
        if self._reader is None:
            results = self._bus.subscribe(RESULTS_PATTERN, maxsize=65536, owner=None)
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
        if task.kind == EMERGENCY_STOP:
            self._stops.add(run_id)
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
            self._stops.discard(run_id)

    def runs_of(self, robot: str) -> list[str]:
        return sorted(
            run_id
            for run_id, owner in self._robot_of.items()
            if owner == robot and run_id in self._pending and not self._pending[run_id].done()
        )

    async def robot_lost(self, robot: str) -> None:
        lost = [
            run_id
            for run_id, owner in self._robot_of.items()
            if owner == robot and run_id in self._pending and not self._pending[run_id].done()
        ]
        for run_id in lost:
            reason = f"robot {robot!r} went offline"
            self._pending[run_id].set_result(
                TaskResult(run_id=run_id, status=TaskStatus.FAILED, reason=reason)
            )
        for run_id in lost:
            if run_id not in self._stops:  # cancelling a stop would not stop anything
                await self._send_cancel(robot, run_id)

    async def _send_start(
        self, robot: str, task: Task, leases: Sequence[Lease], run_id: str
    ) -> TaskResult | None:
        command = StartTask(run_id=run_id, task=task, leases=list(leases))
        try:
            reply = await self._bus.request(
                start_topic(robot),
                command.model_dump(mode="json"),
                timeout=self.start_timeout,
                source="transaction",
            )
        except RequestTimeout:
            return TaskResult(
                run_id=run_id, status=TaskStatus.FAILED, reason=f"robot {robot!r} did not answer"
            )
        answer = _reply_of(reply.payload)
        if not answer.accepted:
            return TaskResult(
                run_id=run_id, status=TaskStatus.FAILED, reason=f"robot {robot!r} refused: {answer.reason}"
            )
        return None

    async def _cancel(self, robot: str, run_id: str, future: asyncio.Future[TaskResult]) -> None:
        if future.done():
            return
        await self._send_cancel(robot, run_id)
        with contextlib.suppress(TimeoutError, asyncio.CancelledError):
            await asyncio.wait_for(asyncio.shield(future), self.cancel_timeout)

    async def _send_cancel(self, robot: str, run_id: str) -> None:
        with contextlib.suppress(Exception):
            payload = CancelTask(run_id=run_id).model_dump()
            await self._bus.publish(cancel_topic(robot), payload, source="transaction")

    async def _read(self, results: Subscription) -> None:
        with contextlib.suppress(SubscriptionClosed):
            async for event in results:
                result = result_of(event)
                future = self._pending.get(result.run_id)
                if future is None or future.done():
                    continue
                if event.type == result_topic(self._robot_of[result.run_id]):  # only the run's robot
                    future.set_result(result)


def _reply_of(payload: dict) -> StartReply:
    """A node's reply; one that does not parse is a refusal."""
    try:
        return StartReply.model_validate(payload)
    except ValueError:
        return StartReply(accepted=False, reason=str(payload.get("reason", "refused")))
