"""``txrobot serve evaluation``: twin evaluations in a worker process of their own, on the scheduler's world.

:class:`~txrobot.services.evaluation.EvaluationService` needs four things of the process it runs in:

* the robots' poses and the map's locations (a :class:`~txrobot.shared.world.WorldView`): bus-fed
  here too (``robot.pose``, ``parameter.changed``); what happened before the worker subscribed
  (locations set earlier, a robot that has not moved since) is read from the scheduler over RPC
  before each evaluation (:class:`CurrentWorld`);
* the resources (``snapshot()``, awaited): :class:`~txrobot.services.remote.RemoteResources`;
* the transaction service's ``check()`` (synchronous, but it reads only the catalogue, the attribute
  weights, the priority limit and the map): a local :class:`TransactionService` that is never
  started and schedules nothing (it stands on an idle local resource service, since its
  constructor watches one);
* the trigger service, only for values it sealed itself: none arrive over the bus.

A request's transaction and triggers arrive as JSON and are checked here again, as in one process.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence

from txrobot.services.evaluation import EvaluationService, PathLengthDistance, serve_evaluations
from txrobot.services.evaluation.worker import Evaluations, WorkerConfig
from txrobot.services.parameters import DEFAULT_LOCATIONS
from txrobot.services.remote import RemotePlaneReads, RemoteResources
from txrobot.services.resource import ResourceService
from txrobot.services.transaction import TransactionInput, TransactionService
from txrobot.services.trigger import TriggerInput
from txrobot.shared.bus import Bus
from txrobot.shared.catalogue import default_catalogue
from txrobot.shared.verdict import Verdict
from txrobot.shared.world import WorldView

__all__ = ["CurrentWorld", "evaluation_worker"]


class CurrentWorld:
    """``service``'s evaluations, each after bringing ``world`` up to what the scheduler knows.

    The locations are read every time (one call); a robot's pose only while ``world`` has none of
    it yet: from then on its ``robot.pose`` events keep it current.
    """

    def __init__(
        self, service: Evaluations, world: WorldView, resources: RemoteResources, reads: RemotePlaneReads
    ) -> None:
        self._service = service
        self._world = world
        self._resources = resources
        self._reads = reads

    async def evaluate(
        self, transaction: TransactionInput | None = None, triggers: Sequence[TriggerInput] = ()
    ) -> Verdict:
        await self.refresh()
        return await self._service.evaluate(transaction, triggers)

    async def refresh(self) -> None:
        """Read the locations, and the poses this worker has not seen, from the scheduler."""
        self._world.locations = await self._reads.map_locations()
        for robot in await self._resources.robots():
            if robot not in self._world.poses and (pose := await self._reads.robot_pose(robot)) is not None:
                self._world.poses.setdefault(robot, pose)  # a live event that came meanwhile wins


async def evaluation_worker(
    bus: Bus,
    *,
    timeout: float,
    config: WorkerConfig | None = None,
    started: asyncio.Event | None = None,
    source: str = "evaluation",
) -> None:
    """Serve twin evaluations on ``bus`` (queue group ``evaluation``) until cancelled.

    ``timeout``: seconds each read from the scheduler may take; ``source``: the worker's name in its
    answers.
    """
    catalogue = default_catalogue()
    world = WorldView(bus, DEFAULT_LOCATIONS)
    resources = RemoteResources(bus, timeout=timeout)
    distance = PathLengthDistance(world)
    checker = TransactionService(
        bus,
        ResourceService(bus, catalogue=catalogue),
        catalogue=catalogue,
        weights={distance.name: distance},
        locations=lambda: world.locations,
        positions=world.position,
    )
    service = EvaluationService(
        world,
        resources,  # it awaits snapshot() only, which the proxy serves
        checker,
        catalogue=catalogue,
    )
    await world.start()
    try:
        current = CurrentWorld(service, world, resources, RemotePlaneReads(bus, timeout=timeout))
        await serve_evaluations(bus, current, config=config, started=started, source=source)
    finally:
        await world.stop()
