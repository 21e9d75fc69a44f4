"""The robot-task protocol on the bus: its topics, its payloads and the node-side serve loop.

This is the one home of the protocol between the transaction service (which
sends commands) and whatever stands for a robot on the bus: an in-process
node (:class:`~txrobot.shared.robot.InProcessLink`) or the gateway's session
of a Thrift robot node (:mod:`txrobot.services.robots`).

* ``robot.<robot>.task.start``: a request, :class:`StartTask`, sent by the
  transaction service; the node replies with a :class:`StartReply`;
* ``robot.<robot>.task.cancel``: :class:`CancelTask`, by the transaction service;
* ``robot.<robot>.task.result``: a ``TaskResult``, by the node, once per started run;
* ``robot.<robot>.task.progress``: :class:`TaskProgress`, by the node while a run goes on;
* ``resource.leased``: :class:`LeaseChanged`, by the resource service (the nodes' fence).

A node refuses a start whose lease epoch is older than the newest it has
seen for that resource, and cancels a running task whose lease a newer one
superseded.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Awaitable, Callable
from typing import Protocol

from pydantic import BaseModel, Field, field_validator

from txrobot.shared.bus import Bus, Subscription, SubscriptionClosed
from txrobot.shared.models import Event, Lease, Task, TaskResult, TaskStatus

__all__ = [
    "LEASED_TOPIC",
    "RESULTS_PATTERN",
    "CancelTask",
    "CommandHandler",
    "CommandServer",
    "LeaseChanged",
    "StartReply",
    "StartTask",
    "TaskProgress",
    "cancel_topic",
    "progress_topic",
    "publish_progress",
    "publish_result",
    "result_of",
    "result_topic",
    "start_topic",
]

log = logging.getLogger(__name__)

#: Where the resource service announces every new lease (the nodes' fence).
LEASED_TOPIC = "resource.leased"
#: Every robot's task results.
RESULTS_PATTERN = "robot.*.task.result"
#: Longest progress message kept.
MAX_PROGRESS_MESSAGE = 500


def start_topic(robot: str) -> str:
    """The topic of start requests to ``robot``."""
    return f"robot.{robot}.task.start"


def cancel_topic(robot: str) -> str:
    """The topic of cancel commands to ``robot``."""
    return f"robot.{robot}.task.cancel"


def result_topic(robot: str) -> str:
    """The topic of ``robot``'s task results."""
    return f"robot.{robot}.task.result"


def progress_topic(robot: str) -> str:
    """The topic of ``robot``'s task progress."""
    return f"robot.{robot}.task.progress"


def _commands_pattern(robot: str) -> str:
    return f"robot.{robot}.task.*"


class StartTask(BaseModel):
    """Start ``task`` as run ``run_id`` under ``leases``."""

    run_id: str = Field(min_length=1)
    task: Task
    leases: list[Lease]


class StartReply(BaseModel):
    """A node's answer to :class:`StartTask`."""

    accepted: bool
    reason: str = ""


class CancelTask(BaseModel):
    """Stop run ``run_id``; the node reports it CANCELLED."""

    run_id: str


class TaskProgress(BaseModel):
    """How far a run has come: ``fraction`` within 0..1 and a short message."""

    run_id: str
    fraction: float
    message: str = ""

    @field_validator("fraction")
    @classmethod
    def _clamp(cls, value: float) -> float:
        return max(0.0, min(1.0, value))

    @field_validator("message")
    @classmethod
    def _shorten(cls, value: str) -> str:
        return value[:MAX_PROGRESS_MESSAGE]


class LeaseChanged(BaseModel):
    """The payload of ``resource.leased``."""

    lease: Lease


async def publish_result(bus: Bus, robot: str, result: TaskResult) -> None:
    """Report a run's outcome on ``robot``'s behalf."""
    await bus.publish(result_topic(robot), result.model_dump(mode="json"), source=robot)


async def publish_progress(bus: Bus, robot: str, progress: TaskProgress) -> None:
    """Report a run's progress on ``robot``'s behalf."""
    await bus.publish(progress_topic(robot), progress.model_dump(mode="json"), source=robot)


def result_of(event: Event) -> TaskResult:
    """The result an event carries; a malformed one counts as a FAILED run."""
    try:
        return TaskResult.model_validate(event.payload)
    except ValueError as exc:
        run_id = str(event.payload.get("run_id", ""))
        return TaskResult(run_id=run_id, status=TaskStatus.FAILED, reason=f"bad result: {exc}")


class CommandHandler(Protocol):
    """What serves one robot's commands (a node runtime, or a bridge to a remote node)."""

    async def start_run(self, command: StartTask) -> StartReply:
        """Start a run, or refuse it with a reason."""

    async def cancel_run(self, run_id: str) -> None:
        """Cancel a run (unknown runs are ignored)."""

    async def observe_lease(self, lease: Lease) -> None:
        """A new lease was granted (of any robot's resource: filter by resource id)."""


class CommandServer:
    """Feeds one robot's commands from the bus to a :class:`CommandHandler`.

    :meth:`start` subscribes at once, so no command published after it
    returns is missed; one failing command is logged and does not stop the
    loop.
    """

    def __init__(self, bus: Bus, robot: str, handler: CommandHandler, *, source: str) -> None:
        self._bus = bus
        self.robot = robot
        self._handler = handler
        self._source = source
        self._subscriptions: list[Subscription] = []
        self._loops: list[asyncio.Task[None]] = []

    def start(self) -> None:
        """Subscribe and start serving (idempotent)."""
        if self._loops:
            return
        commands = self._bus.subscribe(_commands_pattern(self.robot), maxsize=4096, owner=None)
        leases = self._bus.subscribe(LEASED_TOPIC, maxsize=65536, owner=None)
        self._subscriptions = [commands, leases]
        self._loops = [
            asyncio.create_task(_serve(commands, self._on_command), name=f"{self.robot}-commands"),
            asyncio.create_task(_serve(leases, self._on_leased), name=f"{self.robot}-fence"),
        ]

    async def close(self) -> None:
        """Stop serving (idempotent)."""
        # Closing the subscriptions ends the loops even if a cancellation is lost
        # (Python 3.11's wait_for can swallow one that races a completing call).
        for subscription in self._subscriptions:
            subscription.close()
        for loop in self._loops:
            loop.cancel()
        if self._loops:
            await asyncio.wait(self._loops, timeout=2)
        self._subscriptions, self._loops = [], []

    async def _on_command(self, event: Event) -> None:
        if event.type == start_topic(self.robot):
            await self._bus.reply(event, (await self._start(event)).model_dump(), source=self._source)
        elif event.type == cancel_topic(self.robot):
            with contextlib.suppress(ValueError):
                await self._handler.cancel_run(CancelTask.model_validate(event.payload).run_id)

    async def _start(self, event: Event) -> StartReply:
        try:
            command = StartTask.model_validate(event.payload)
        except ValueError as exc:
            return StartReply(accepted=False, reason=f"bad command: {exc}")
        return await self._handler.start_run(command)

    async def _on_leased(self, event: Event) -> None:
        with contextlib.suppress(ValueError):
            await self._handler.observe_lease(LeaseChanged.model_validate(event.payload).lease)


async def _serve(subscription: Subscription, handler: Callable[[Event], Awaitable[None]]) -> None:
    with contextlib.suppress(SubscriptionClosed):
        async with subscription:
            async for event in subscription:
                try:
                    await handler(event)
                except Exception:  # one bad command must not stop the robot's commands
                    log.exception("serving %s failed", event.type)
