"""Typed proxies: the served methods of a service in another process, called over the bus."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from txrobot.llm.choices import ChoiceSettings
from txrobot.services.chat import ChatSessionView
from txrobot.services.exceptions import ServiceError, UnknownRobot
from txrobot.services.llm import Execution, RequestRecord, RequestState
from txrobot.services.llm.status import LLMStatus
from txrobot.shared.bus import Bus, RequestTimeout, Subscription, SubscriptionClosed
from txrobot.shared.models import Lease, Resource, RobotPose, Transaction, TransactionState, Trigger

from ._wire import methods_of, rpc_topic
from .api import (
    LEADING_TOPIC,
    ChatApi,
    LanguageApi,
    ParametersApi,
    PlaneReadsApi,
    ResourcesApi,
    RobotsApi,
    TransactionsApi,
    TriggersApi,
)
from .error_wire import decode_error
from .exceptions import RemoteFailure, ServiceUnreachable

__all__ = [
    "DEFAULT_TIMEOUT",
    "LONG_TIMEOUT",
    "RemoteChat",
    "RemoteLanguage",
    "RemoteParameters",
    "RemotePlaneReads",
    "RemoteResources",
    "RemoteRobots",
    "RemoteService",
    "RemoteTransactions",
    "RemoteTriggers",
    "SlowRemoteService",
]

#: Seconds a call waits for its answer before it is :class:`ServiceUnreachable`.
DEFAULT_TIMEOUT = 10.0
#: Seconds a call that generates or evaluates on the twin (choose, a chat message) may take.
LONG_TIMEOUT = 300.0


class RemoteService:
    """Calls ``service``'s methods of ``api`` over ``bus``; subclasses give them their typed names.

    A call waits at most ``timeout`` seconds (on NATS, a service nobody serves fails at once); a
    service error of the remote method is raised here as the same class.
    """

    api: type[Any]
    service: str
    within: type[Exception] = ServiceError
    """The errors an answer may raise here as themselves (the server's ``errors``)."""

    def __init__(self, bus: Bus, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        if not timeout > 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self._bus = bus
        self.timeout = timeout
        self._methods = methods_of(self.api)

    async def _call(self, method: str, *args: Any, **kwargs: Any) -> Any:
        return await self._call_within(self.timeout, method, *args, **kwargs)

    async def _call_within(self, timeout: float, method: str, *args: Any, **kwargs: Any) -> Any:
        """:meth:`_call` waiting ``timeout`` seconds instead (a call known to take long)."""
        spec = self._methods[method]
        payload = {"args": spec.dump_arguments(args, kwargs)}
        topic = rpc_topic(self.service, method)
        try:
            reply = await self._bus.request(topic, payload, timeout=timeout, source="rpc")
        except RequestTimeout as exc:
            raise ServiceUnreachable(
                f"the {self.service} service did not answer {method} ({exc})",
                service=self.service,
                method=method,
                timeout=timeout,
            ) from exc
        answer = reply.payload
        if "error" in answer:
            raise decode_error(answer["error"], within=self.within, fallback=RemoteFailure)
        if "result" not in answer:
            raise RemoteFailure(f"a malformed answer to {topic}", service=self.service, method=method)
        return spec.load_result(answer["result"])


class RemoteTransactions(RemoteService):
    """:class:`~.api.TransactionsApi` over the bus."""

    api = TransactionsApi
    service = "transactions"

    async def register(self, data: dict[str, Any]) -> Transaction:
        return await self._call("register", data)

    async def list(self, state: TransactionState | None = None) -> list[Transaction]:
        return await self._call("list", state)

    async def get(self, transaction_id: str) -> Transaction:
        return await self._call("get", transaction_id)

    async def remove(self, transaction_id: str) -> Transaction:
        return await self._call("remove", transaction_id)

    async def abort(self, transaction_id: str, reason: str = "aborted on request") -> Transaction:
        return await self._call("abort", transaction_id, reason)

    async def emergency_stop(self, *, label: str = "emergency stop") -> Transaction:
        return await self._call("emergency_stop", label=label)


class RemoteTriggers(RemoteService):
    """:class:`~.api.TriggersApi` over the bus."""

    api = TriggersApi
    service = "triggers"

    async def register(self, data: dict[str, Any]) -> Trigger:
        return await self._call("register", data)

    async def list(self) -> list[Trigger]:
        return await self._call("list")

    async def get(self, trigger_id: str) -> Trigger:
        return await self._call("get", trigger_id)

    async def remove(self, trigger_id: str) -> Trigger:
        return await self._call("remove", trigger_id)


class RemoteResources(RemoteService):
    """:class:`~.api.ResourcesApi` over the bus."""

    api = ResourcesApi
    service = "resources"

    async def get(self, resource_id: str) -> Resource:
        return await self._call("get", resource_id)

    async def list_resources(self, robot: str | None = None) -> list[Resource]:
        return await self._call("list_resources", robot)

    async def robots(self) -> dict[str, list[str]]:
        return await self._call("robots")

    async def snapshot(self) -> tuple[list[Resource], list[Lease]]:
        return await self._call("snapshot")


class RemoteParameters(RemoteService):
    """:class:`~.api.ParametersApi` over the bus."""

    api = ParametersApi
    service = "parameters"

    async def get(self, name: str) -> Any:
        return await self._call("get", name)

    async def set(self, name: str, value: Any) -> Any:
        return await self._call("set", name, value)

    async def list(self) -> dict[str, Any]:
        return await self._call("list")


class RemotePlaneReads(RemoteService):
    """:class:`~.api.PlaneReadsApi` over the bus: the world view and reachability of the plane."""

    api = PlaneReadsApi
    service = "plane"

    async def map_locations(self) -> dict[str, dict[str, float]]:
        return await self._call("map_locations")

    async def robot_pose(self, robot: str) -> RobotPose | None:
        return await self._call("robot_pose", robot)

    async def robot_unreachable(self, robot: str) -> str | None:
        return await self._call("robot_unreachable", robot)

    async def robot_runs(self, robot: str) -> list[str]:
        return await self._call("robot_runs", robot)


class RemoteRobots(RemoteService):
    """:class:`~.api.RobotsApi` over the bus, for a robot port in another process than the scheduler.

    :meth:`heartbeat` is the hot call (every robot, twice a second): beats that arrive while a call
    is on its way wait and go together in the next ``heartbeats`` call (at most one in flight), so
    the scheduler answers one call per round trip instead of one per beat, and each beat still
    returns only once the scheduler has it (an unknown robot raises :class:`UnknownRobot` to its own
    caller; a failed call raises to every beat it carried). A ``heartbeats`` call waits at most
    ``beat_timeout`` seconds: one lost with a dying scheduler must not hold the next beats back
    until a robot gives its gateway up (its heartbeat timeout, 3 s by default); and a call in flight
    when a scheduler announces that it leads (:data:`LEADING_TOPIC`) is sent again at once, to it
    (a hung leader, still subscribed, would otherwise keep each call for the whole timeout).
    """

    api = RobotsApi
    service = "robots"

    def __init__(self, bus: Bus, *, timeout: float = DEFAULT_TIMEOUT, beat_timeout: float = 1.0) -> None:
        super().__init__(bus, timeout=timeout)
        if not beat_timeout > 0:
            raise ValueError(f"beat_timeout must be positive, got {beat_timeout}")
        self.beat_timeout = min(beat_timeout, timeout)
        self._next: _Beats | None = None  # the beats waiting for the call in flight to end
        self._sender: asyncio.Task[None] | None = None
        self._leaders: Subscription | None = None
        self._follower: asyncio.Task[None] | None = None
        self._new_leader = asyncio.Event()

    async def register_robot(
        self, robot: str, resources: Sequence[Resource], *, unreachable: str | None = None
    ) -> list[Resource]:
        return await self._call("register_robot", robot, list(resources), unreachable=unreachable)

    async def heartbeats(self, robots: list[str]) -> list[str]:
        return await self._call_within(self.beat_timeout, "heartbeats", robots)

    async def heartbeat(self, robot: str) -> None:
        if self._follower is None:
            self._leaders = self._bus.subscribe(LEADING_TOPIC, maxsize=16, owner=None)
            self._follower = asyncio.create_task(self._follow(self._leaders), name="rpc-robots-leaders")
        beats = self._next
        if beats is None:
            beats = self._next = _Beats(asyncio.get_running_loop().create_future())
        beats.robots.add(robot)
        if self._sender is None:
            self._sender = asyncio.create_task(self._send(), name="rpc-robots-heartbeats")
        unknown = await asyncio.shield(beats.answer)
        if robot in unknown:
            raise UnknownRobot(f"no robot {robot!r}", robot=robot)

    async def unregister_robot(self, robot: str) -> None:
        await self._call("unregister_robot", robot)

    async def set_reachable(self, robot: str, reason: str | None) -> None:
        await self._call("set_reachable", robot, reason)

    async def _send(self) -> None:
        try:
            while self._next is not None:
                beats, self._next = self._next, None
                try:
                    beats.answer.set_result(await self._beats(sorted(beats.robots)))
                except BaseException as exc:
                    beats.answer.set_exception(exc)
                    beats.answer.exception()  # retrieved here: every beat may have been cancelled
                    if isinstance(exc, asyncio.CancelledError):
                        raise
        finally:
            self._sender = None

    async def _beats(self, robots: list[str]) -> set[str]:
        """One ``heartbeats`` call, sent again once to a scheduler that starts leading meanwhile."""
        self._new_leader.clear()
        call = asyncio.ensure_future(self.heartbeats(robots))
        led = asyncio.ensure_future(self._new_leader.wait())
        try:
            await asyncio.wait({call, led}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            led.cancel()
        if not call.done():
            call.cancel()
            await asyncio.wait({call})
            return set(await self.heartbeats(robots))
        return set(call.result())

    async def _follow(self, leaders: Subscription) -> None:
        with contextlib.suppress(SubscriptionClosed):
            async for _ in leaders:
                self._new_leader.set()

    async def aclose(self) -> None:
        """Stop following the schedulers' announcements (idempotent); beats in flight end as they do."""
        if self._leaders is not None:
            self._leaders.close()
        if self._follower is not None:
            self._follower.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._follower
        self._leaders = self._follower = None


@dataclass
class _Beats:
    """The robots of one ``heartbeats`` call and its answer (the unknown ones)."""

    answer: asyncio.Future[set[str]]
    robots: set[str] = field(default_factory=set)


class SlowRemoteService(RemoteService):
    """A proxy some of whose calls may take ``long_timeout`` seconds (a generation, a twin evaluation)."""

    def __init__(
        self, bus: Bus, *, timeout: float = DEFAULT_TIMEOUT, long_timeout: float = LONG_TIMEOUT
    ) -> None:
        super().__init__(bus, timeout=timeout)
        if not long_timeout > 0:
            raise ValueError(f"long_timeout must be positive, got {long_timeout}")
        self.long_timeout = long_timeout


class RemoteLanguage(SlowRemoteService):
    """:class:`~.api.LanguageApi` over the bus: the LLM service of the leading scheduler.

    ``choose`` (a twin evaluation) may take ``long_timeout`` seconds; ``wait`` waits in calls of at
    most half ``timeout`` each, so an answer never waits on the bus for a generation.
    """

    api = LanguageApi
    service = "llm"

    async def submit(
        self, text: str, *, settings: ChoiceSettings | None = None, fewshot: str | None = None
    ) -> RequestRecord:
        return await self._call("submit", text, settings=settings, fewshot=fewshot)

    async def wait(
        self, request_id: str, timeout: float | None = None, *, first: bool = False
    ) -> RequestRecord:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            step = self.timeout / 2 if left is None else min(left, self.timeout / 2)
            record: RequestRecord = await self._call_within(
                step + self.timeout, "wait", request_id, step, first=first
            )
            waiting = record.state is RequestState.GENERATING and not (first and record.choices)
            if not waiting or (left is not None and left <= step):
                return record

    async def choose(self, request_id: str, index: int) -> Execution:
        return await self._call_within(self.long_timeout, "choose", request_id, index)

    async def record(self, request_id: str) -> RequestRecord:
        return await self._call("record", request_id)

    async def records(self, limit: int = 100) -> list[RequestRecord]:
        return await self._call("records", limit)

    async def defaults(self) -> ChoiceSettings:
        return await self._call("defaults")

    async def status(self) -> LLMStatus:
        return await self._call("status")


class RemoteChat(SlowRemoteService):
    """:class:`~.api.ChatApi` over the bus: the chat of the leading scheduler.

    A message (``say``, ``choose``) waits for the bot's reply, a generation or a twin evaluation:
    at most ``long_timeout`` seconds.
    """

    api = ChatApi
    service = "chat"

    async def open(self) -> ChatSessionView:
        return await self._call("open")

    async def read(self, session_id: str) -> ChatSessionView:
        return await self._call("read", session_id)

    async def say(self, session_id: str, text: str) -> ChatSessionView:
        return await self._call_within(self.long_timeout, "say", session_id, text)

    async def choose(self, session_id: str, number: int) -> ChatSessionView:
        return await self._call_within(self.long_timeout, "choose", session_id, number)

    async def end(self, session_id: str) -> None:
        await self._call("end", session_id)
