"""The composition root: the one place that builds and wires every service.

``async with ControlPlane() as plane:`` starts the control plane on its
embedded defaults (bus, parameters, resources, world view, transactions,
triggers and, with the twin, the evaluation service) and stops everything
cleanly on exit (running transactions are aborted and their leases freed).
On top, :meth:`ControlPlane.add_llm` adds the LLM and chat services for a
language model, :meth:`ControlPlane.serve_robots` opens the Thrift robot
port, and :meth:`ControlPlane.add_robot` connects an in-process robot node.
The gateway (:class:`~txrobot.services.gateway.Gateway`) serves what is built
here over HTTP and builds nothing itself.
"""

from __future__ import annotations

import ipaddress
import ssl
from dataclasses import dataclass, field

from txrobot.llm.backends import Backend
from txrobot.services.chat import ChatService
from txrobot.services.evaluation import EvaluationService, PathLengthDistance
from txrobot.services.eventlog import EventLog, EventLogConfig, LoggedBus, StreamEventLog, event_log_for
from txrobot.services.llm import Evaluator, LLMService, LLMServiceConfig
from txrobot.services.parameters import DEFAULT_LOCATIONS, ParameterService, default_parameters
from txrobot.services.resource import Leadership, ResourceConfig, ResourceService
from txrobot.services.robots import RobotBridge, RobotCredentials
from txrobot.services.transaction import (
    AttributeWeight,
    StraightLineDistance,
    TransactionConfig,
    TransactionService,
)
from txrobot.services.trigger import TriggerService
from txrobot.shared.bus import Bus, InProcessBus
from txrobot.shared.catalogue import Catalogue, default_catalogue
from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.models import RobotPose
from txrobot.shared.robot import InProcessLink, RobotNode
from txrobot.shared.store import Store, make_store
from txrobot.shared.world import WorldView

__all__ = ["ControlPlane", "ControlPlaneConfig", "is_loopback"]


@dataclass
class ControlPlaneConfig:
    """Settings of the whole control plane."""

    resource: ResourceConfig = field(default_factory=ResourceConfig)
    """Heartbeat timeout and check interval."""
    transaction: TransactionConfig = field(default_factory=TransactionConfig)
    """Priorities, tick interval, history and search limits."""
    heartbeat_interval: float = 0.5
    """Seconds between heartbeats of in-process robot nodes."""
    twin: bool = True
    """Use the MuJoCo twin: path lengths for the ``distance`` weight and :attr:`ControlPlane.evaluation`
    (off: straight-line distances and no evaluation service)."""
    events: EventLogConfig = field(default_factory=EventLogConfig)
    """Retention and paging of the event log."""


class ControlPlane:
    """Builds the services and wires them together over one bus."""

    def __init__(
        self,
        *,
        config: ControlPlaneConfig | None = None,
        clock: Clock | None = None,
        bus: Bus | None = None,
        catalogue: Catalogue | None = None,
        credentials: RobotCredentials | None = None,
        store: Store | None = None,
        leader: Leadership | None = None,
    ) -> None:
        """``store``: where the state is kept (default: memory, nothing survives the process);
        ``leader``: the leader lease this plane schedules under (``txrobot serve scheduler``): the
        resource service grants leases only while it holds, with epochs above every earlier term's."""
        self._leader = leader
        self.config = config or ControlPlaneConfig()
        self.clock = clock or MonotonicClock()
        self.store = store if store is not None else make_store("memory:")
        inner = bus or InProcessBus(self.clock)
        self.events: EventLog | StreamEventLog | None = event_log_for(self.store, inner, self.config.events)
        """The event log (in-process bus: numbered by this process and kept in the store; NATS: numbered
        and kept by the server's stream, one history for every process on the bus)."""
        self.bus: Bus = LoggedBus(inner, self.events) if self.events is not None else inner
        self.catalogue = catalogue or default_catalogue()
        self.parameters = ParameterService(self.bus, default_parameters(), store=self.store)
        self.resources = ResourceService(
            self.bus,
            catalogue=self.catalogue,
            clock=self.clock,
            config=self.config.resource,
            store=self.store,
            leader=leader,
        )
        self.world = WorldView(self.bus, DEFAULT_LOCATIONS)
        distance: AttributeWeight = (
            PathLengthDistance(self.world) if self.config.twin else StraightLineDistance(self.world)
        )
        self.transactions = TransactionService(
            self.bus,
            self.resources,
            catalogue=self.catalogue,
            clock=self.clock,
            config=self.config.transaction,
            weights={distance.name: distance},
            locations=lambda: self.world.locations,
            positions=self.world.position,
            store=self.store,
        )
        self.triggers = TriggerService(
            self.bus, self.transactions, catalogue=self.catalogue, store=self.store
        )
        self.evaluation: EvaluationService | None = (
            EvaluationService(
                self.world,
                self.resources,
                self.transactions,
                catalogue=self.catalogue,
                triggers=self.triggers,
            )
            if self.config.twin
            else None
        )
        self.links: list[InProcessLink] = []
        self.llm: LLMService | None = None
        """The LLM service, once :meth:`add_llm` gave the plane a language model."""
        self.chat: ChatService | None = None
        """The chat sessions on top of :attr:`llm`."""
        self.bridge: RobotBridge | None = None
        """The Thrift robot port, once :meth:`serve_robots` opened it."""
        self.credentials = credentials if credentials is not None else RobotCredentials.from_environment()
        """The robots' secrets the robot port checks (default: memory, plus ``TXROBOT_ROBOT_SECRETS``)."""

    async def start(self) -> None:
        """Open the store and start every service, each restoring what the store kept."""
        await self.store.open()
        if self.events is not None:
            await self.events.start()
        await self.world.start()
        await self.resources.start(parameters=self.bus)
        await self.resources.restore(term=self._leader.current_term() if self._leader else None)
        await self.parameters.restore()
        if not self.parameters.was_restored("heartbeat.timeout"):  # a value set over the API wins
            await self.parameters.set("heartbeat.timeout", self.config.resource.heartbeat_timeout)
        await self.transactions.start()
        await self.triggers.start()
        if self.llm is not None and self.chat is not None:  # add_llm before start: restored here
            await self.llm.start()
            await self.chat.start()

    def add_llm(
        self,
        backend: Backend,
        config: LLMServiceConfig | None = None,
        *,
        evaluator: Evaluator | None = None,
    ) -> LLMService:
        """Give the plane a language model: the LLM service (evaluating on the twin) and the chat.

        ``evaluator``: what checks a chosen plan on the twin (default: :attr:`evaluation`, in this
        process; a :class:`~txrobot.services.evaluation.RemoteEvaluator` shares the evaluations among
        the ``txrobot serve evaluation`` workers on the bus).
        Call it before :meth:`start`, which restores the stored requests and chat sessions (after
        :meth:`start` they come back on the first request or message instead).
        """
        if self.llm is not None:
            raise RuntimeError("the control plane has a language model already")
        self.llm = LLMService(
            self.bus,
            backend,
            transactions=self.transactions,
            triggers=self.triggers,
            world=self.world,
            evaluator=evaluator if evaluator is not None else self.evaluation,
            clock=self.clock,
            config=config,
            store=self.store,
        )
        self.chat = ChatService(self.llm, store=self.store)
        return self.llm

    async def serve_robots(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        node_timeout: float = 5.0,
        tls: ssl.SSLContext | None = None,
        authenticate: bool = True,
    ) -> RobotBridge:
        """Open the Thrift robot port on ``host:port`` (0: any free port); returns the bridge.

        Robots authenticate with their secrets in :attr:`credentials`;
        ``authenticate=False`` (any secret accepted) is refused unless ``host``
        is a loopback address. ``tls``: the server's TLS context.
        """
        if not authenticate and not is_loopback(host):
            raise ValueError(f"robot authentication may be turned off only on loopback, not on {host!r}")
        if self.bridge is None:
            bridge = RobotBridge(
                self.bus,
                self.resources,
                host=host,
                port=port,
                catalogue=self.catalogue,
                node_timeout=node_timeout,
                credentials=self.credentials,
                authenticate=authenticate,
                tls=tls,
                clock=self.clock,
                store=self.store,
            )
            await bridge.start()
            self.bridge = bridge
        return self.bridge

    async def add_robot(self, node: RobotNode) -> InProcessLink:
        """Connect an in-process robot node and start it."""
        link = InProcessLink(
            node,
            self.bus,
            self.resources,
            clock=self.clock,
            heartbeat_interval=self.config.heartbeat_interval,
        )
        await link.start()
        self.links.append(link)
        return link

    async def map_locations(self) -> dict[str, dict[str, float]]:
        """The map's named locations now (awaitable, as for a plane in another process)."""
        return {name: dict(place) for name, place in self.world.locations.items()}

    async def robot_pose(self, robot: str) -> RobotPose | None:
        """The robot's last reported pose, if any."""
        return self.world.poses.get(robot)

    async def robot_unreachable(self, robot: str) -> str | None:
        """Why the robot is unreachable, or ``None`` while it is reachable (or unknown)."""
        return self.resources.unreachable(robot)

    async def robot_runs(self, robot: str) -> list[str]:
        """The task runs on ``robot`` whose results are awaited (what a robot port it reconnects to
        accepts from it)."""
        return self.transactions.runs_of(robot)

    async def stop(self) -> None:
        """Stop robots and services; idempotent."""
        if self.bridge is not None:
            await self.bridge.stop()
            self.bridge = None
        if self.llm is not None:
            await self.llm.stop()
            await self.llm.backend.aclose()
        await self.triggers.stop()
        await self.transactions.stop()
        for link in self.links:
            await link.stop()
        self.links.clear()
        await self.resources.stop()
        await self.world.stop()
        await self.bus.close()
        if self.events is not None:
            await self.events.stop()
        await self.store.close()

    async def __aenter__(self) -> ControlPlane:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
