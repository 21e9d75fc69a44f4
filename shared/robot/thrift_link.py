"""Connects a :class:`RobotNode` to a gateway over the Thrift robot-node protocol.

The node serves ``RobotNode`` (commands) on ``listen_host:listen_port`` and
calls ``RobotGateway`` at ``gateway_host:gateway_port`` (see
``idl/txrobot.thrift`` and docs/robot-protocol.md), with the robot's
``secret`` and, with ``tls``, over TLS. Every new connection to the gateway
after the first registration authenticates first (``authenticate``), so a
reconnect keeps speaking for the robot.
"""

from __future__ import annotations

import ssl
from collections.abc import Mapping, Sequence
from typing import Any

from txrobot.idl import txrobot_thrift as _t
from txrobot.shared._thrift import CONNECTION_ERRORS, ThriftClient, ThriftServer
from txrobot.shared.clock import Clock
from txrobot.shared.models import (
    Event,
    Lease,
    Resource,
    RobotPose,
    Task,
    TaskResult,
    model_to_thrift,
    thrift_to_model,
)

from .exceptions import RobotError
from .node import RobotNode
from .runtime import NodeRuntime
from .uplink import Uplink

__all__ = ["ThriftLink", "ThriftUplink"]


class ThriftUplink(Uplink):
    """RobotGateway calls over Thrift; a refused call raises :class:`RobotError`.

    ``fallbacks``: other robot ports (gateways) of the same control plane. A call whose connection
    fails moves the link on to the next address, round robin, for the calls after it; there the
    first heartbeat is refused (the robot is not registered with that port) and the runtime
    registers again.
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        callback_host: str,
        callback_port: int,
        timeout: float = 5.0,
        secret: str = "",
        tls: ssl.SSLContext | None = None,
        fallbacks: Sequence[tuple[str, int]] = (),
    ):
        self._client = ThriftClient(
            _t.RobotGateway, host, port, timeout=timeout, tls=tls, on_connect=self._authenticate
        )
        self.addresses = [(host, port), *fallbacks]
        """The robot ports this link may use, the one in use first after each move."""
        self.callback_host = callback_host
        self.callback_port = callback_port
        self._secret = secret
        self._robot: str | None = None

    async def _authenticate(self, client: Any) -> None:
        if self._robot is not None:
            await client.authenticate(self._robot, self._secret)

    async def _call(self, method: str, *args: Any) -> Any:
        try:
            return await self._client.call(method, *args)
        except _t.ProtocolError as exc:
            raise RobotError(f"gateway refused {method}: {exc.kind}: {exc.message}", kind=exc.kind) from exc
        except CONNECTION_ERRORS:
            self._move_on()
            raise

    def _move_on(self) -> None:
        """Use the next robot port from the next call on (the connection is closed already)."""
        if len(self.addresses) > 1:
            self.addresses.append(self.addresses.pop(0))
            self._client.host, self._client.port = self.addresses[0]

    async def register(self, robot: str, resources: Sequence[Resource]) -> list[Resource]:
        wire = [model_to_thrift(r) for r in resources]
        registered = await self._call(
            "registerRobot", robot, wire, self.callback_host, self.callback_port, self._secret
        )
        self._robot = robot
        return [thrift_to_model(r) for r in registered]

    async def heartbeat(self, robot: str) -> None:
        await self._call("heartbeat", robot)

    async def unregister(self, robot: str) -> None:
        await self._call("unregisterRobot", robot)

    async def report_result(self, robot: str, result: TaskResult) -> None:
        await self._call("reportResult", robot, model_to_thrift(result))

    async def report_progress(self, robot: str, run_id: str, fraction: float, message: str) -> None:
        await self._call("reportProgress", robot, run_id, fraction, message)

    async def publish_event(self, robot: str, event_type: str, payload: Mapping[str, Any]) -> None:
        await self._call(
            "publishEvent", robot, model_to_thrift(Event(type=event_type, payload=dict(payload)))
        )

    async def publish_pose(self, pose: RobotPose) -> None:
        await self._call("publishPose", model_to_thrift(pose))

    async def close(self) -> None:
        self._client.close()


class _CommandHandler:
    """The RobotNode Thrift service, delegating to the runtime."""

    def __init__(self, runtime: NodeRuntime) -> None:
        self._runtime = runtime

    async def startTask(self, run_id: str, task: Any, leases: list[Any]) -> Any:
        try:
            parsed = thrift_to_model(task)
            held = [thrift_to_model(lease) for lease in leases]
        except ValueError as exc:
            return _t.StartReply(accepted=False, reason=f"bad command: {exc}")
        assert isinstance(parsed, Task) and all(isinstance(lease, Lease) for lease in held)
        accepted, reason = self._runtime.start_task(run_id, parsed, held)
        return _t.StartReply(accepted=accepted, reason=reason)

    async def cancelTask(self, run_id: str) -> None:
        self._runtime.cancel_task(run_id)

    async def leaseChanged(self, lease: Any) -> None:
        try:
            self._runtime.lease_changed(thrift_to_model(lease))
        except ValueError:
            return

    async def ping(self) -> str:
        return self._runtime.robot


class ThriftLink(NodeRuntime):
    """A node runtime that serves RobotNode and reports to a RobotGateway as the robot with ``secret``."""

    def __init__(
        self,
        node: RobotNode,
        gateway_host: str,
        gateway_port: int,
        *,
        listen_host: str = "127.0.0.1",
        listen_port: int = 0,
        advertise_host: str | None = None,
        clock: Clock | None = None,
        heartbeat_interval: float = 0.5,
        timeout: float = 5.0,
        secret: str = "",
        tls: ssl.SSLContext | None = None,
        fallbacks: Sequence[tuple[str, int]] = (),
    ) -> None:
        """``fallbacks``: the other gateways' robot ports, moved on to when a connection fails."""
        uplink = ThriftUplink(
            gateway_host,
            gateway_port,
            callback_host=advertise_host or listen_host,
            callback_port=0,
            timeout=timeout,
            secret=secret,
            tls=tls,
            fallbacks=fallbacks,
        )
        super().__init__(node, uplink, clock=clock, heartbeat_interval=heartbeat_interval)
        self._thrift_uplink = uplink
        self._server = ThriftServer(_t.RobotNode, _CommandHandler(self), listen_host, listen_port)
        self._serving = False

    @property
    def port(self) -> int:
        """The port this node's RobotNode server listens on."""
        return self._server.port

    async def start(self) -> None:
        """Serve commands, then register and beat (idempotent)."""
        if not self._serving:
            self._thrift_uplink.callback_port = await self._server.start()
            self._serving = True
        await super().start()

    async def _shutdown(self) -> None:
        await super()._shutdown()
        if self._serving:
            await self._server.stop()
            self._serving = False
