"""The control plane across processes: its services served on the bus, and a plane of proxies.

:class:`PlaneServers` serves a control plane's transaction, trigger, resource and parameter
services, its awaitable reads and, where it has them, its LLM and chat services (the scheduler
process); :class:`RemotePlane` is what a gateway in
another process serves over HTTP instead of a :class:`~txrobot.system.ControlPlane`: the same
attributes, each a proxy, and the reads awaited over the bus.
"""

from __future__ import annotations

from typing import Protocol

from txrobot.services.eventlog import EventHistory
from txrobot.shared.bus import Bus
from txrobot.shared.catalogue import Catalogue, default_catalogue
from txrobot.shared.models import RobotPose

from .api import (
    SERVICES,
    ChatApi,
    LanguageApi,
    ParametersApi,
    PlaneReadsApi,
    ResourcesApi,
    TransactionsApi,
    TriggersApi,
)
from .proxy import (
    DEFAULT_TIMEOUT,
    LONG_TIMEOUT,
    RemoteChat,
    RemoteLanguage,
    RemoteParameters,
    RemotePlaneReads,
    RemoteResources,
    RemoteTransactions,
    RemoteTriggers,
)
from .server import RpcServer

__all__ = ["PlaneServers", "RemotePlane", "ServedPlane"]


class ServedPlane(PlaneReadsApi, Protocol):
    """What :class:`PlaneServers` serves: the services and the plane's reads."""

    @property
    def transactions(self) -> TransactionsApi: ...

    @property
    def triggers(self) -> TriggersApi: ...

    @property
    def resources(self) -> ResourcesApi: ...

    @property
    def parameters(self) -> ParametersApi: ...

    @property
    def llm(self) -> LanguageApi | None:
        """The LLM service (None: no language model; ``/llm`` answers 503)."""
        ...

    @property
    def chat(self) -> ChatApi | None:
        """The chat over it (None with no language model; ``/chat`` answers 503)."""
        ...


class PlaneServers:
    """One :class:`RpcServer` per service of ``plane`` (names and APIs of :data:`~.api.SERVICES`).

    ``llm`` and ``chat`` are served only where the plane has them (a caller of an unserved one finds
    it unavailable).
    """

    def __init__(self, bus: Bus, plane: ServedPlane) -> None:
        targets: dict[str, object] = {
            "transactions": plane.transactions,
            "triggers": plane.triggers,
            "resources": plane.resources,
            "parameters": plane.parameters,
            "plane": plane,
            "robots": plane.resources,
            "llm": plane.llm,
            "chat": plane.chat,
        }
        self._bus = bus
        self.servers = [
            RpcServer(bus, name, targets[name], api)
            for name, api in SERVICES.items()
            if targets[name] is not None
        ]

    async def start(self) -> None:
        """Serve; on NATS, returns once the server has every subscription (a call then finds one)."""
        for server in self.servers:
            await server.start()
        flush = getattr(getattr(self._bus, "inner", self._bus), "flush", None)
        if flush is not None:
            await flush()

    async def close(self) -> None:
        for server in self.servers:
            await server.close()

    async def __aenter__(self) -> PlaneServers:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


class RemotePlane:
    """A control plane in another process, as the gateway sees one (``PlaneView``).

    Its services are proxies. ``events``: the event log the gateway pages and resumes from (on NATS
    the shared stream's, a :class:`~txrobot.services.eventlog.StreamEventLog`; ``None``: the websocket
    forwards live events only and ``GET /events`` is refused). ``llm`` and ``chat`` are the leading
    scheduler's (its calls that generate or evaluate may take ``long_timeout`` seconds); with none
    serving them, their calls are unavailable (503). The robot port is not here (``None``).
    ``bus`` (and ``events``) stay the caller's to close.
    """

    def __init__(
        self,
        bus: Bus,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        catalogue: Catalogue | None = None,
        events: EventHistory | None = None,
        long_timeout: float = LONG_TIMEOUT,
    ) -> None:
        self.bus = bus
        self.catalogue = catalogue or default_catalogue()
        self.transactions = RemoteTransactions(bus, timeout=timeout)
        self.triggers = RemoteTriggers(bus, timeout=timeout)
        self.resources = RemoteResources(bus, timeout=timeout)
        self.parameters = RemoteParameters(bus, timeout=timeout)
        self._reads = RemotePlaneReads(bus, timeout=timeout)
        self.events = events
        self.llm: RemoteLanguage | None = RemoteLanguage(bus, timeout=timeout, long_timeout=long_timeout)
        self.chat: RemoteChat | None = RemoteChat(bus, timeout=timeout, long_timeout=long_timeout)
        self.bridge = None

    async def map_locations(self) -> dict[str, dict[str, float]]:
        return await self._reads.map_locations()

    async def robot_pose(self, robot: str) -> RobotPose | None:
        return await self._reads.robot_pose(robot)

    async def robot_unreachable(self, robot: str) -> str | None:
        return await self._reads.robot_unreachable(robot)

    async def robot_runs(self, robot: str) -> list[str]:
        return await self._reads.robot_runs(robot)
