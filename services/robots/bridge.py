"""The robot port: the server side of the robot-node protocol (``RobotGateway`` over Thrift).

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

import contextlib
import functools
import json
from collections.abc import Awaitable, Callable
from typing import Any

from txrobot.idl import txrobot_thrift as _t
from txrobot.services.exceptions import InvalidArgument, ServiceError, UnknownEventType, UnknownRobot
from txrobot.services.resource import ResourceService
from txrobot.shared._thrift import CONNECTION_ERRORS, ThriftClient, ThriftServer
from txrobot.shared.bus import Bus, InvalidTopic
from txrobot.shared.catalogue import Catalogue, default_catalogue
from txrobot.shared.models import Lease, model_to_thrift, thrift_to_model
from txrobot.shared.robot.bus_protocol import (
    CommandServer,
    StartReply,
    StartTask,
    TaskProgress,
    publish_progress,
    publish_result,
)

__all__ = ["RobotBridge"]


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
    """One registered robot: a client to its RobotNode server, fed the robot's bus commands."""

    def __init__(self, bus: Bus, robot: str, resource_ids: set[str], client: ThriftClient) -> None:
        self.robot = robot
        self.resource_ids = resource_ids
        self.client = client
        self._commands = CommandServer(bus, robot, self, source="gateway")
        self._commands.start()

    async def close(self) -> None:
        await self._commands.close()
        self.client.close()

    # -- CommandHandler: bus commands become RobotNode calls -------------------

    async def start_run(self, command: StartTask) -> StartReply:
        try:
            task = model_to_thrift(command.task)
            leases = [model_to_thrift(lease) for lease in command.leases]
            reply = await self.client.call("startTask", command.run_id, task, leases)
        except (*CONNECTION_ERRORS, TimeoutError) as exc:
            return StartReply(accepted=False, reason=f"robot {self.robot!r} unreachable: {exc!r}")
        return StartReply(accepted=bool(reply.accepted), reason=reply.reason or "")

    async def cancel_run(self, run_id: str) -> None:
        with contextlib.suppress(*CONNECTION_ERRORS, TimeoutError):
            await self.client.call("cancelTask", run_id)

    async def observe_lease(self, lease: Lease) -> None:
        if lease.resource_id in self.resource_ids:
            with contextlib.suppress(*CONNECTION_ERRORS, TimeoutError):
                await self.client.call("leaseChanged", model_to_thrift(lease))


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
        progress = TaskProgress(run_id=run_id, fraction=fraction, message=message)
        await publish_progress(self._bus, robot, progress)

    @_refusing
    async def reportResult(self, robot: str, result: Any) -> None:
        self._session(robot)
        await publish_result(self._bus, robot, thrift_to_model(result))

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
