"""The server side of the robot-node protocol (``RobotGateway`` over Thrift).

Robot nodes call ``RobotGateway``; the bridge maps each call onto the
resource service and the bus. For every registered robot it opens a client
to the node's own ``RobotNode`` server and forwards the bus commands of the
transaction service to it: ``robot.<id>.task.start`` requests become
``startTask`` calls (the reply goes back on the bus), ``robot.<id>.task.cancel``
becomes ``cancelTask``, and ``resource.leased`` of the robot's resources
becomes ``leaseChanged`` (fencing). Refused calls raise ``ProtocolError`` and
change nothing.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
from collections.abc import Awaitable, Callable
from typing import Any

from txrobot.idl import txrobot_thrift as _t
from txrobot.services.exceptions import InvalidArgument, ServiceError, UnknownEventType, UnknownRobot
from txrobot.services.resource import ResourceService
from txrobot.shared._thrift import CONNECTION_ERRORS, ThriftClient, ThriftServer
from txrobot.shared.bus import Bus, InvalidTopic, Subscription, SubscriptionClosed
from txrobot.shared.catalogue import Catalogue, default_catalogue
from txrobot.shared.models import Event, Lease, Task, model_to_thrift, thrift_to_model

__all__ = ["RobotBridge"]

log = logging.getLogger(__name__)


def _refusing(method: Callable[..., Awaitable[Any]]) -> Callable[..., Awaitable[Any]]:
    """Translate service and validation errors into the IDL's ProtocolError."""

    @functools.wraps(method)
    async def wrapper(self: RobotBridge, *args: Any) -> Any:
        try:
            return await method(self, *args)
        except ServiceError as exc:
            raise _t.ProtocolError(kind=type(exc).__name__, message=str(exc)) from exc
        except (ValueError, TypeError, InvalidTopic) as exc:
            raise _t.ProtocolError(kind="InvalidArgument", message=str(exc)) from exc

    return wrapper


class _Session:
    """One registered robot: a client to its RobotNode server and the command forwarders."""

    def __init__(self, bus: Bus, robot: str, resource_ids: set[str], client: ThriftClient) -> None:
        self.robot = robot
        self.resource_ids = resource_ids
        self.client = client
        self._bus = bus
        commands = bus.subscribe(f"robot.{robot}.task.*", maxsize=4096, owner=None)
        leases = bus.subscribe("resource.leased", maxsize=65536, owner=None)
        self._subscriptions = (commands, leases)
        self._tasks = [
            asyncio.create_task(self._serve(commands, self._on_command), name=f"bridge-{robot}-commands"),
            asyncio.create_task(self._serve(leases, self._on_leased), name=f"bridge-{robot}-fence"),
        ]

    async def close(self) -> None:
        # Closing the subscriptions ends the loops even if a cancellation is lost
        # (Python 3.11's wait_for can swallow one that races a completing call).
        for subscription in self._subscriptions:
            subscription.close()
        for task in self._tasks:
            task.cancel()
        await asyncio.wait(self._tasks, timeout=2)
        self.client.close()

    async def _on_command(self, event: Event) -> None:
        if event.type.endswith(".task.start"):
            await self._bus.reply(event, await self._start(event.payload), source="gateway")
        elif event.type.endswith(".task.cancel"):
            with contextlib.suppress(*CONNECTION_ERRORS, TimeoutError):
                await self.client.call("cancelTask", str(event.payload.get("run_id", "")))

    async def _start(self, payload: dict[str, Any]) -> dict[str, Any]:
        try:
            task = model_to_thrift(Task.model_validate(payload["task"]))
            leases = [model_to_thrift(Lease.model_validate(item)) for item in payload["leases"]]
            reply = await self.client.call("startTask", str(payload["run_id"]), task, leases)
        except (*CONNECTION_ERRORS, TimeoutError) as exc:
            return {"accepted": False, "reason": f"robot {self.robot!r} unreachable: {exc!r}"}
        except (KeyError, TypeError, ValueError) as exc:
            return {"accepted": False, "reason": f"bad command: {exc}"}
        return {"accepted": bool(reply.accepted), "reason": reply.reason or ""}

    async def _on_leased(self, event: Event) -> None:
        lease = event.payload.get("lease", {})
        if lease.get("resource_id") in self.resource_ids:
            with contextlib.suppress(*CONNECTION_ERRORS, TimeoutError, ValueError):
                await self.client.call("leaseChanged", model_to_thrift(Lease.model_validate(lease)))

    @staticmethod
    async def _serve(subscription: Subscription, handler: Callable[[Event], Awaitable[None]]) -> None:
        with contextlib.suppress(SubscriptionClosed):
            async with subscription:
                async for event in subscription:
                    try:
                        await handler(event)
                    except Exception:  # one bad command must not stop the robot's session
                        log.exception("forwarding %s failed", event.type)


class RobotBridge:
    """Serves ``RobotGateway`` on ``host:port`` for robot nodes."""

    def __init__(
        self,
        bus: Bus,
        resources: ResourceService,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        catalogue: Catalogue | None = None,
        node_timeout: float = 5.0,
    ) -> None:
        self._bus = bus
        self._resources = resources
        self._catalogue = catalogue or default_catalogue()
        self._node_timeout = node_timeout
        self._server = ThriftServer(_t.RobotGateway, self, host, port)
        self._sessions: dict[str, _Session] = {}

    @property
    def port(self) -> int:
        """The bound port (after :meth:`start`)."""
        return self._server.port

    @property
    def robots(self) -> list[str]:
        """Robots with an open session."""
        return sorted(self._sessions)

    async def start(self) -> int:
        """Listen; returns the bound port."""
        return await self._server.start()

    async def stop(self) -> None:
        """Stop listening and close every session (idempotent)."""
        await self._server.stop()
        for session in list(self._sessions.values()):
            await session.close()
        self._sessions.clear()

    # -- RobotGateway ---------------------------------------------------------

    @_refusing
    async def registerRobot(
        self, robot: str, resources: list[Any], callback_host: str, callback_port: int
    ) -> list:
        if not callback_host or not 0 < callback_port < 65536:
            raise InvalidArgument(f"invalid callback address {callback_host}:{callback_port}", robot=robot)
        specs = [thrift_to_model(r) for r in resources]
        registered = await self._resources.register_robot(robot, specs)
        old = self._sessions.pop(robot, None)
        if old is not None:
            await old.close()
        client = ThriftClient(_t.RobotNode, callback_host, callback_port, timeout=self._node_timeout)
        self._sessions[robot] = _Session(self._bus, robot, {r.id for r in registered}, client)
        return [model_to_thrift(r) for r in registered]

    @_refusing
    async def heartbeat(self, robot: str) -> None:
        await self._resources.heartbeat(robot)

    @_refusing
    async def unregisterRobot(self, robot: str) -> None:
        await self._resources.unregister_robot(robot)
        session = self._sessions.pop(robot, None)
        if session is not None:
            await session.close()

    @_refusing
    async def reportProgress(self, robot: str, run_id: str, fraction: float, message: str) -> None:
        self._session(robot)
        payload = {"run_id": run_id, "fraction": max(0.0, min(1.0, fraction)), "message": message[:500]}
        await self._bus.publish(f"robot.{robot}.task.progress", payload, source=robot)

    @_refusing
    async def reportResult(self, robot: str, result: Any) -> None:
        self._session(robot)
        parsed = thrift_to_model(result)
        await self._bus.publish(f"robot.{robot}.task.result", parsed.model_dump(mode="json"), source=robot)

    @_refusing
    async def publishEvent(self, robot: str, event: Any) -> None:
        self._session(robot)
        parsed = thrift_to_model(event)
        if not self._catalogue.is_publishable(parsed.type):
            raise UnknownEventType(f"robots may not publish {parsed.type!r}", event_type=parsed.type)
        json.dumps(parsed.payload, allow_nan=False)  # ValueError (refused) for NaN or Infinity
        await self._bus.publish(parsed.type, {**parsed.payload, "robot": robot}, source=robot)

    @_refusing
    async def publishPose(self, pose: Any) -> None:
        parsed = thrift_to_model(pose)
        self._session(parsed.robot)
        await self._bus.publish("robot.pose", parsed.model_dump(mode="json"), source=parsed.robot)

    def _session(self, robot: str) -> _Session:
        session = self._sessions.get(robot)
        if session is None:
            raise UnknownRobot(f"robot {robot!r} is not registered", robot=robot)
        return session
