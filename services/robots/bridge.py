"""The robot port: the server side of the robot-node protocol (``RobotGateway`` over Thrift).

Robot nodes call ``RobotGateway``; the bridge maps each call onto the
resource service and the bus. For every registered robot it opens a client
to the node's own ``RobotNode`` server and forwards the bus commands of the
transaction service to it: ``robot.<id>.task.start`` requests become
``startTask`` calls (the reply goes back on the bus), ``robot.<id>.task.cancel``
becomes ``cancelTask``, and ``resource.leased`` of the robot's resources
becomes ``leaseChanged`` (fencing; sent before any ``startTask`` that carries
the lease).

Trust boundary: a connection speaks for one robot, the one it registered
(or authenticated) as with that robot's secret (:mod:`.credentials`); every
other call names that robot or is refused (``Unauthenticated``,
``Forbidden``). Results and progress are accepted only for runs this
robot's session started and has not reported yet (``UnknownRun``). Every
value is checked at the boundary (:mod:`._wire`): valid Unicode, finite
numbers, bounded JSON objects, known enum values. Refused calls raise
``ProtocolError`` and change nothing.

Reachability: registration pings the node's ``RobotNode`` server; a node
that does not answer (or answers as another robot) is registered with its
resources OFFLINE and a reason (``GET /robots``), and is pinged again every
``reping_interval`` until it answers. A ``startTask`` that cannot reach the
node marks it unreachable the same way.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import ssl
import uuid
from collections.abc import Awaitable, Callable
from typing import Any

from txrobot.idl import txrobot_thrift as _t
from txrobot.services.durable import TASK_RESULTS, Durable
from txrobot.services.exceptions import InvalidArgument, ServiceError, UnknownEventType, UnknownRobot
from txrobot.shared._thrift import CONNECTION_ERRORS, ThriftClient, ThriftServer, current_connection
from txrobot.shared.bus import Bus, InvalidTopic, Subscription, SubscriptionClosed
from txrobot.shared.catalogue import Catalogue, default_catalogue
from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.models import Lease, Resource, model_to_thrift, thrift_to_model
from txrobot.shared.robot.bus_protocol import (
    CommandServer,
    StartReply,
    StartTask,
    TaskProgress,
    publish_progress,
    publish_result,
)
from txrobot.shared.store import Store

from ._wire import check_struct, finite, text
from .collaborators import RobotRegistry, RunLedger
from .credentials import RobotCredentials
from .exceptions import Forbidden, Unauthenticated, UnknownRun

__all__ = ["CONNECTED_TOPIC", "RobotBridge"]

#: Announced by a robot port once a robot registered with it: ``{"robot": ..., "port": its name}``.
CONNECTED_TOPIC = "robot.connected"

log = logging.getLogger(__name__)


def _refusing(method: Callable[..., Awaitable[Any]]) -> Callable[..., Awaitable[Any]]:
    """Translate every error into the IDL's ProtocolError (an unexpected one as InternalError, logged)."""

    @functools.wraps(method)
    async def wrapper(self: RobotBridge, *args: Any) -> Any:
        try:
            return await method(self, *args)
        except Exception as exc:
            raise _refusal(method.__name__, exc) from exc

    return wrapper


def _refusal(method: str, exc: Exception) -> _t.ProtocolError:
    """The ProtocolError that answers ``exc`` raised by ``RobotGateway.<method>``."""
    if isinstance(exc, ServiceError):
        return _t.ProtocolError(kind=type(exc).__name__, message=str(exc))
    if isinstance(exc, ValueError | TypeError | InvalidTopic):
        return _t.ProtocolError(kind="InvalidArgument", message=str(exc))
    log.exception("RobotGateway.%s failed", method, exc_info=exc)  # a bug must not cut the connection
    return _t.ProtocolError(kind="InternalError", message=f"{type(exc).__name__}")


class _Session:
    """One registered robot: a client to its RobotNode server, fed the robot's bus commands."""

    def __init__(self, bridge: RobotBridge, robot: str, resource_ids: set[str], client: ThriftClient) -> None:
        self.robot = robot
        self.resource_ids = resource_ids
        self.client = client
        self.runs: set[str] = set()
        """Runs started on the node and not reported yet: the only ones it may report."""
        self._bridge = bridge
        self._forwarded: dict[str, tuple[str, int]] = {}
        self._watch: asyncio.Task[None] | None = None
        self._commands = CommandServer(bridge.bus, robot, self, source="gateway")
        self._commands.start()

    async def close(self) -> None:
        if self._watch is not None:
            self._watch.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._watch
        await self._commands.close()
        self.client.close()

    # -- CommandHandler: bus commands become RobotNode calls -------------------

    async def start_run(self, command: StartTask) -> StartReply:
        if command.run_id in self.runs:
            return StartReply(accepted=False, reason=f"run {command.run_id!r} was started already")
        self.runs.add(command.run_id)  # before the call: the node may report before it answers
        try:
            for lease in command.leases:  # leaseChanged precedes the startTask that carries the lease
                await self.observe_lease(lease)
            task = model_to_thrift(command.task)
            leases = [model_to_thrift(lease) for lease in command.leases]
            reply = await self.client.call("startTask", command.run_id, task, leases)
        except (*CONNECTION_ERRORS, TimeoutError) as exc:
            self.runs.discard(command.run_id)
            reason = f"robot {self.robot!r} unreachable: {exc!r}"
            await self.unreachable(reason)
            return StartReply(accepted=False, reason=reason)
        if not reply.accepted:
            self.runs.discard(command.run_id)
        return StartReply(accepted=bool(reply.accepted), reason=reply.reason or "")

    async def cancel_run(self, run_id: str) -> None:
        with contextlib.suppress(*CONNECTION_ERRORS, TimeoutError):
            await self.client.call("cancelTask", run_id)

    async def observe_lease(self, lease: Lease) -> None:
        key = (lease.holder, lease.epoch)
        if lease.resource_id not in self.resource_ids or self._forwarded.get(lease.resource_id) == key:
            return
        # Recorded before the call: the client's lock is FIFO, so a startTask queued after
        # this point goes out after this leaseChanged.
        self._forwarded[lease.resource_id] = key
        with contextlib.suppress(*CONNECTION_ERRORS, TimeoutError):
            await self.client.call("leaseChanged", model_to_thrift(lease))

    # -- reachability ------------------------------------------------------

    async def unreachable(self, reason: str) -> None:
        """Keep the robot out of scheduling and ping it until it answers."""
        await self._tell_reachable(reason)
        if self._watch is None or self._watch.done():
            self._watch = asyncio.create_task(self._reping(), name=f"{self.robot}-reping")

    async def _reping(self) -> None:
        while True:
            await self._bridge.clock.sleep(self._bridge.reping_interval)
            reason = await self._bridge.ping(self.client, self.robot)
            if await self._tell_reachable(reason) and reason is None:
                return

    async def _tell_reachable(self, reason: str | None) -> bool:
        """Whether the resource service took the robot's reachability (it may be in another process,
        unreachable for a moment: the re-ping tells it again)."""
        try:
            await self._bridge.resources.set_reachable(self.robot, reason)
        except UnknownRobot:
            return True  # unregistered meanwhile: nothing to tell
        except ServiceError as exc:
            log.warning("robot %s: reachability not recorded: %s", self.robot, exc)
            return False
        return True


class RobotBridge:
    """Serves ``RobotGateway`` on ``host:port`` for robot nodes.

    ``credentials`` verifies the robots' secrets; ``authenticate=False``
    accepts any secret (loopback development only: a connection then speaks
    for the robot it first names). ``tls`` is the server's TLS context
    (:func:`~txrobot.shared._thrift.server_tls_context`).
    """

    def __init__(
        self,
        bus: Bus,
        resources: RobotRegistry,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        catalogue: Catalogue | None = None,
        node_timeout: float = 5.0,
        credentials: RobotCredentials | None = None,
        authenticate: bool = True,
        tls: ssl.SSLContext | None = None,
        clock: Clock | None = None,
        ping_timeout: float = 1.0,
        reping_interval: float = 1.0,
        store: Store | None = None,
        runs: RunLedger | None = None,
        name: str | None = None,
    ) -> None:
        """``store``: where an accepted task result is kept until the transaction service records it
        (shared by every robot port and the scheduler when they run in separate processes).

        ``runs``: where a robot's unreported runs are learnt when it registers here without a session
        here (it reconnected from another robot port); ``name``: this port's name in the
        ``robot.connected`` events (default: a random one). A robot port closes its session of a robot
        another port announced, so a robot's commands are served by the port it is connected to.
        """
        self.bus = bus
        self.name = name or f"robot-port-{uuid.uuid4().hex[:8]}"
        self._runs = runs
        self._connections: Subscription | None = None
        self._follower: asyncio.Task[None] | None = None
        self._results = Durable(store, TASK_RESULTS)
        self.resources = resources
        self.credentials = credentials if credentials is not None else RobotCredentials()
        self.authenticate_robots = authenticate
        self.clock = clock or MonotonicClock()
        self.ping_timeout = ping_timeout
        self.reping_interval = reping_interval
        self._catalogue = catalogue or default_catalogue()
        self._node_timeout = node_timeout
        self.tls = tls is not None
        """Whether the port speaks TLS."""
        self._server = ThriftServer(_t.RobotGateway, self, host, port, tls=tls)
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
        if self._follower is None:
            self._connections = self.bus.subscribe(CONNECTED_TOPIC, maxsize=4096, owner=None)
            self._follower = asyncio.create_task(self._follow(self._connections), name="robot-port-handover")
        return await self._server.start()

    async def stop(self) -> None:
        """Stop listening and close every session (idempotent)."""
        if self._connections is not None:
            self._connections.close()
        if self._follower is not None:
            self._follower.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._follower
        self._connections = self._follower = None
        await self._server.stop()
        for session in list(self._sessions.values()):
            await session.close()
        self._sessions.clear()

    async def ping(self, client: ThriftClient, robot: str) -> str | None:
        """``None`` if the node behind ``client`` answers as ``robot``, else why not."""
        where = f"{client.host}:{client.port}"
        try:
            async with asyncio.timeout(self.ping_timeout):
                answer = await client.call("ping")
        except (*CONNECTION_ERRORS, TimeoutError) as exc:
            return f"its RobotNode server at {where} does not answer ping: {type(exc).__name__}: {exc}"
        if answer != robot:
            return f"its RobotNode server at {where} answers as {answer!r}, not {robot!r}"
        return None

    # -- RobotGateway ---------------------------------------------------------

    @_refusing
    async def registerRobot(
        self, robot: Any, resources: Any, callback_host: Any, callback_port: Any, secret: Any = ""
    ) -> list:
        robot = self._check_secret(robot, secret)
        host = text(callback_host, "callback_host")
        if not host or not isinstance(callback_port, int) or not 0 < callback_port < 65536:
            raise InvalidArgument(f"invalid callback address {host}:{callback_port}", robot=robot)
        if not isinstance(resources, list):
            raise InvalidArgument("resources must be a list", robot=robot)
        for index, resource in enumerate(resources):
            check_struct(resource, _t.Resource, f"resources[{index}]")
        specs = [thrift_to_model(r) for r in resources]
        client = ThriftClient(_t.RobotNode, host, callback_port, timeout=self._node_timeout)
        early = None
        if robot not in self._sessions:
            # Serve the robot's commands before its resources go online: the tick that starts may send
            # a task at once (a transaction queued for it, e.g. after a restart or a fail-over).
            early = _Session(self, robot, {spec.id for spec in specs}, client)
        try:
            reason = await self.ping(client, robot)
            registered = await self.resources.register_robot(robot, specs, unreachable=reason)
        except BaseException:
            if early is not None:
                await early.close()  # and its client
            else:
                client.close()
            raise
        self._bind(robot)
        await self._open_session(robot, registered, client, reason, early)
        return [model_to_thrift(r) for r in registered]

    @_refusing
    async def authenticate(self, robot: Any, secret: Any) -> None:
        self._bind(self._check_secret(robot, secret))

    async def heartbeat(self, robot: Any) -> None:
        # The hot call: a beat naming the robot its connection is bound to (a name checked as text
        # when it was bound) costs one context-variable read and one compare; the others go the
        # checked way, which refuses them or binds the robot in development mode. The refusal is
        # _refusing's, inline: one coroutine per beat instead of two.
        try:
            if robot.__class__ is not str or robot != current_connection().robot:
                robot = self._caller(robot)
            if robot not in self._sessions:  # known from the store, not registered with this process
                raise UnknownRobot(f"robot {robot!r} is not registered here: register again", robot=robot)
            await self.resources.heartbeat(robot)
        except Exception as exc:
            raise _refusal("heartbeat", exc) from exc

    @_refusing
    async def unregisterRobot(self, robot: Any) -> None:
        await self.resources.unregister_robot(self._caller(robot))
        session = self._sessions.pop(robot, None)
        if session is not None:
            await session.close()

    @_refusing
    async def reportProgress(self, robot: Any, run_id: Any, fraction: Any, message: Any) -> None:
        session = self._session(self._caller(robot))
        run = self._run(session, run_id)
        value = finite(fraction, "fraction")
        if not 0.0 <= value <= 1.0:
            raise InvalidArgument(f"fraction must be within [0, 1], got {value}", field="fraction")
        progress = TaskProgress(run_id=run, fraction=value, message=text(message, "message"))
        await publish_progress(self.bus, session.robot, progress)

    @_refusing
    async def reportResult(self, robot: Any, result: Any) -> None:
        session = self._session(self._caller(robot))
        check_struct(result, _t.TaskResult, "result")
        run = self._run(session, result.run_id)
        parsed = thrift_to_model(result)
        session.runs.discard(run)
        # Kept before the robot is answered; the transaction service drops it once it recorded it.
        self._results.save(parsed.run_id, {"robot": session.robot, "result": parsed.model_dump(mode="json")})
        await publish_result(self.bus, session.robot, parsed)
        await self._results.commit()

    @_refusing
    async def publishEvent(self, robot: Any, event: Any) -> None:
        session = self._session(self._caller(robot))
        check_struct(event, _t.Event, "event")
        parsed = thrift_to_model(event)
        if not self._catalogue.is_publishable(parsed.type):
            raise UnknownEventType(f"robots may not publish {parsed.type!r}", event_type=parsed.type)
        await self.bus.publish(parsed.type, {**parsed.payload, "robot": session.robot}, source=session.robot)

    @_refusing
    async def publishPose(self, pose: Any) -> None:
        check_struct(pose, _t.RobotPose, "pose")
        session = self._session(self._caller(pose.robot))
        parsed = thrift_to_model(pose).model_copy(update={"timestamp": self.clock.now()})
        await self.bus.publish("robot.pose", parsed.model_dump(mode="json"), source=session.robot)

    # -- the trust boundary ------------------------------------------------------

    def _check_secret(self, robot: Any, secret: Any) -> str:
        """``robot`` if ``secret`` is its secret and this connection may speak for it."""
        robot = text(robot, "robot")
        if self.authenticate_robots and not self.credentials.verify(robot, secret):
            raise Unauthenticated(f"no valid secret for robot {robot!r}", robot=robot)
        bound = current_connection().robot
        if bound is not None and bound != robot:
            raise Forbidden(f"this connection speaks for {bound!r}, not {robot!r}", robot=robot)
        return robot

    def _bind(self, robot: str) -> None:
        current_connection().robot = robot

    def _caller(self, robot: Any) -> str:
        """``robot`` if this connection speaks for it."""
        robot = text(robot, "robot")
        connection = current_connection()
        if connection.robot is None and not self.authenticate_robots:
            connection.robot = robot  # development mode: the first robot named
        if connection.robot is None:
            raise Unauthenticated("register or authenticate with the robot's secret first", robot=robot)
        if connection.robot != robot:
            raise Forbidden(f"this connection speaks for {connection.robot!r}, not {robot!r}", robot=robot)
        return robot

    def _session(self, robot: str) -> _Session:
        session = self._sessions.get(robot)
        if session is None:
            raise UnknownRobot(f"robot {robot!r} is not registered", robot=robot)
        return session

    @staticmethod
    def _run(session: _Session, run_id: Any) -> str:
        run = text(run_id, "run_id")
        if run not in session.runs:
            raise UnknownRun(
                f"robot {session.robot!r} has no unreported run {run!r}", robot=session.robot, run_id=run
            )
        return run

    async def _open_session(
        self,
        robot: str,
        registered: list[Resource],
        client: ThriftClient,
        unreachable: str | None,
        early: _Session | None = None,
    ) -> None:
        old = self._sessions.pop(robot, None)
        session = early or _Session(self, robot, {r.id for r in registered}, client)
        session.resource_ids = {r.id for r in registered}
        self._sessions[robot] = session
        if old is not None:
            session.runs |= old.runs  # the node re-registered with runs still going
            await old.close()
        elif self._runs is not None:  # perhaps it was connected to another robot port with runs going
            try:
                session.runs |= set(await self._runs.robot_runs(robot))
            except ServiceError as exc:
                log.warning("robot %s: its unreported runs are unknown: %s", robot, exc)
        await self.bus.publish(CONNECTED_TOPIC, {"robot": robot, "port": self.name}, source=self.name)
        if unreachable is not None:
            await session.unreachable(unreachable)

    async def _follow(self, connections: Subscription) -> None:
        """Close this port's session of a robot that registered with another port."""
        with contextlib.suppress(SubscriptionClosed):
            async for event in connections:
                robot, port = event.payload.get("robot"), event.payload.get("port")
                if port == self.name or robot not in self._sessions:
                    continue
                session = self._sessions.pop(robot)
                log.info("robot %s moved to robot port %s; its session here is closed", robot, port)
                await session.close()
