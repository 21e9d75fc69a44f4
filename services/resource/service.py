"""The resource service: registration, heartbeats, and leases (thesis 3.2.1).

Robot nodes register their resources grouped by robot and send heartbeats; a
resource is ONLINE while they arrive and goes OFFLINE once ``heartbeat_timeout``
has passed since the last one (checked every ``check_interval``; a check that
wakes late because this process stalled waits one more interval, so the
robots' unread heartbeats count). A robot
marked unreachable (the robot port cannot call its node back) keeps its
resources OFFLINE, heartbeats or not, until it is marked reachable again.

Leases are taken for a *set* of resources at once, all or nothing: every call
checks the whole set before it changes anything, and no call waits while it
holds anything, so there is no partial lease and no deadlock. An exclusive
resource has at most one holder, a shared one any number. Each exclusive
lease carries the resource's new epoch (fencing token); robot nodes refuse
commands with an older one, so a displaced holder's late command is refused.

With a leader lease (``leader``, several resource services of which one leads), leases are granted
only while it holds, and epochs start at ``term << 32``: a deposed leader grants nothing, and what
the next leader grants is above everything an earlier term handed out.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from pydantic import ValidationError

from txrobot.services._ids import check_id
from txrobot.services.durable import Durable
from txrobot.services.exceptions import (
    DuplicateId,
    InvalidArgument,
    LeaseNotHeld,
    PriorityTooLow,
    ResourceUnavailable,
    StaleLease,
    UnknownResource,
    UnknownResourceKind,
    UnknownRobot,
)
from txrobot.services.leadership.exceptions import NotLeader
from txrobot.shared.bus import Bus, Subscription, SubscriptionClosed
from txrobot.shared.catalogue import Catalogue, default_catalogue
from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.models import Lease, Resource, ResourceState, Sharing
from txrobot.shared.store import Store

__all__ = ["Leadership", "ResourceConfig", "ResourceService"]


class Leadership(Protocol):
    """What the resource service asks a leader lease (:class:`~txrobot.services.leadership.LeaderLease`)."""

    def current_term(self) -> int | None:
        """The term this process leads in, or ``None``."""

    def is_leader(self) -> bool:
        """Whether this process holds the lease now."""


@dataclass
class ResourceConfig:
    """Settings of the resource service."""

    heartbeat_timeout: float = 3.0
    """Seconds without a heartbeat after which a robot's resources go offline."""
    check_interval: float = 0.25
    """Seconds between two heartbeat checks (the detection delay is at most this)."""


@dataclass
class _Entry:
    resource: Resource
    leases: dict[str, Lease] = field(default_factory=dict)


class ResourceService:
    """Owns every resource's state and lease; publishes ``resource.*`` events."""

    def __init__(
        self,
        bus: Bus,
        *,
        catalogue: Catalogue | None = None,
        clock: Clock | None = None,
        config: ResourceConfig | None = None,
        store: Store | None = None,
        leader: Leadership | None = None,
    ) -> None:
        """``store``: where robot registrations and the epoch generation are kept (:meth:`restore`);
        ``leader``: grant leases only while it holds (epochs then follow its term)."""
        self._bus = bus
        self._catalogue = catalogue or default_catalogue()
        self._clock = clock or MonotonicClock()
        self.config = config or ResourceConfig()
        self._validate_config(self.config.heartbeat_timeout, self.config.check_interval)
        self._entries: dict[str, _Entry] = {}
        self._robots: dict[str, list[str]] = {}
        self._last_heartbeat: dict[str, float] = {}
        self._tasks: list[asyncio.Task[None]] = []
        self._retired_epochs: dict[str, int] = {}
        self._unreachable: dict[str, str] = {}
        self._durable = Durable(store, "robots")
        self.epoch_floor = 0
        """Where a resource new to this process starts its epochs: above every epoch of earlier runs."""
        self._leader = leader
        self._term: int | None = None
        self._listeners: list[Callable[[str], None]] = []

    # -- lifecycle -------------------------------------------------------

    async def start(self, *, parameters: Bus | None = None) -> None:
        """Start the heartbeat checker (idempotent).

        With ``parameters`` (a bus carrying the parameter server's events), a
        change of ``heartbeat.timeout`` is applied as it is published.
        """
        if self._tasks:
            return
        self._tasks.append(asyncio.create_task(self._check_loop(), name="resource-heartbeats"))
        if parameters is not None:
            changes = parameters.subscribe("parameter.changed", owner=None)
            self._tasks.append(asyncio.create_task(self._follow(changes), name="resource-parameters"))

    async def stop(self) -> None:
        """Stop the heartbeat checker (idempotent)."""
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks = []

    async def _follow(self, changes: Subscription) -> None:
        with contextlib.suppress(SubscriptionClosed):
            async with changes:
                async for event in changes:
                    if event.payload.get("name") == "heartbeat.timeout":
                        with contextlib.suppress(InvalidArgument, TypeError, ValueError):
                            await self.set_heartbeat_timeout(float(event.payload["value"]))

    async def set_heartbeat_timeout(self, seconds: float) -> None:
        """Change the heartbeat timeout (e.g. from the parameter server)."""
        self._validate_config(seconds, self.config.check_interval)
        self.config.heartbeat_timeout = float(seconds)

    def watch(self, listener: Callable[[str], None]) -> None:
        """Call ``listener(resource_id)`` whenever a resource is added, removed, changes state, or
        gains or loses a lease.

        It is called synchronously, before the change's event is published, so a scheduler that
        keeps its own view learns of every change even when it reads no events; it must be cheap
        and must not raise.
        """
        self._listeners.append(listener)

    # -- registration and heartbeats -------------------------------------

    async def register_robot(
        self, robot: str, resources: Sequence[Resource | Mapping[str, Any]], *, unreachable: str | None = None
    ) -> list[Resource]:
        """Register (or re-register) ``robot`` with ``resources``; all go online.

        Re-registering keeps the epochs and leases of resources that stay and
        drops (and frees) the ones no longer listed. With ``unreachable`` (the
        reason), the robot is registered but its resources stay offline (see
        :meth:`set_reachable`).
        """
        check_id(robot, "robot", topic_safe=True)
        specs = self._validate_resources(robot, resources)
        if unreachable is None:
            self._unreachable.pop(robot, None)
        else:
            self._unreachable[robot] = unreachable
        state = ResourceState.ONLINE if unreachable is None else ResourceState.OFFLINE
        now = self._clock.now()
        previous = set(self._robots.get(robot, ()))
        dropped = previous - {spec.id for spec in specs}
        registered = []
        for spec in specs:
            entry = self._entries.get(spec.id)
            if entry is None:
                # A returning resource continues its epochs, so old leases stay fenced off.
                epoch = max(self._retired_epochs.pop(spec.id, 0), self.epoch_floor)
                entry = self._entries[spec.id] = _Entry(
                    spec.model_copy(update={"holders": [], "epoch": epoch})
                )
            entry.resource.state = state
            entry.resource.last_heartbeat = now
            self._changed(spec.id)
            registered.append(entry.resource.model_copy(deep=True))
        removed = [self._retire(rid) for rid in sorted(dropped)]
        self._robots[robot] = [spec.id for spec in specs]
        self._last_heartbeat[robot] = now
        self._durable.save(robot, {"resources": [_spec_doc(r) for r in registered]})
        await self._publish("robot.registered", robot=robot, resources=[r.id for r in registered])
        for resource in removed:
            await self._publish("resource.removed", resource=self._dump(resource))
        for resource in registered:
            await self._publish("resource.registered", resource=self._dump(resource))
            await self._publish(f"resource.{state.value}", resource=self._dump(resource))
        await self._durable.commit()  # the robot's reply waits for the registration to be kept
        return registered

    async def restore(self, *, term: int | None = None) -> None:
        """Start a new epoch generation and bring back the registered robots (offline until they
        register again).

        Each start of the service is a generation; epochs of resources new to it start at
        ``generation << 32``, so they are above every epoch any earlier run handed out and robot
        nodes that kept their fences accept the new leases. ``term`` (the leader lease's term, which
        rises across fail-overs) is the generation when given, unless the store's count is higher.
        """
        generation = await self._durable.counter("generation")
        if term is not None:
            generation = max(generation, term)
            self._term = term
        self._durable.count(generation + 1, "generation")
        self.epoch_floor = generation << 32
        for robot, doc in (await self._durable.load()).items():
            if robot in self._robots:
                continue
            specs = [Resource.model_validate(r) for r in doc.get("resources", [])]
            for spec in specs:
                update = {"holders": [], "epoch": self.epoch_floor, "state": ResourceState.OFFLINE}
                self._entries[spec.id] = _Entry(spec.model_copy(update=update))
                self._changed(spec.id)
            self._robots[robot] = [spec.id for spec in specs]
        await self._durable.commit()

    async def unregister_robot(self, robot: str) -> None:
        """Remove ``robot`` and its resources; their leases end."""
        ids = self._robot_ids(robot)
        del self._robots[robot]
        self._last_heartbeat.pop(robot, None)
        self._unreachable.pop(robot, None)
        removed = [self._retire(rid) for rid in ids]
        self._durable.drop(robot)
        for resource in removed:
            await self._publish("resource.removed", resource=self._dump(resource))
        await self._publish("robot.unregistered", robot=robot)
        await self._durable.commit()

    async def heartbeat(self, robot: str) -> None:
        """Record a heartbeat of ``robot``; offline resources come back online."""
        ids = self._robot_ids(robot)
        now = self._clock.now()
        self._last_heartbeat[robot] = now
        if robot in self._unreachable:
            return
        # last_heartbeat is filled in on reads, so a beat stays cheap; the enum member is read once
        # (an attribute of an Enum class costs about three local reads on Python 3.11)
        entries, offline = self._entries, ResourceState.OFFLINE
        revived = []
        for rid in ids:
            resource = entries[rid].resource
            if resource.state is offline:
                resource.state = ResourceState.ONLINE
                self._changed(rid)
                revived.append(self._dump(resource))
        for payload in revived:
            await self._publish("resource.online", resource=payload)

    async def heartbeats(self, robots: Sequence[str]) -> list[str]:
        """Record one heartbeat of each of ``robots`` (a gateway's beats of one moment, in one call);
        the robots it does not know (each would have been :class:`UnknownRobot`), in order."""
        unknown = []
        for robot in robots:
            if robot in self._robots:
                await self.heartbeat(robot)
            else:
                unknown.append(robot)
        return unknown

    async def set_reachable(self, robot: str, reason: str | None) -> None:
        """Mark ``robot`` unreachable (``reason``: its resources go offline) or reachable (``None``).

        A robot marked reachable again comes back online if its last heartbeat
        is within the timeout (else with its next heartbeat).
        """
        ids = self._robot_ids(robot)
        if reason is None:
            if self._unreachable.pop(robot, None) is None:
                return
            age = self._clock.now() - self._last_heartbeat.get(robot, -math.inf)
            if age <= self.config.heartbeat_timeout:
                await self._set_states(ids, ResourceState.ONLINE)
        else:
            self._unreachable[robot] = reason
            await self._set_states(ids, ResourceState.OFFLINE)

    def unreachable(self, robot: str) -> str | None:
        """Why ``robot`` is unreachable, or ``None`` while it is reachable (or unknown)."""
        return self._unreachable.get(robot)

    async def _set_states(self, ids: list[str], state: ResourceState) -> None:
        changed = []
        for rid in ids:
            resource = self._entries[rid].resource
            if resource.state is not state:
                resource.state = state
                self._changed(rid)
                changed.append(self._dump(resource))
        for payload in changed:
            await self._publish(f"resource.{state.value}", resource=payload)

    async def check_heartbeats(self) -> list[str]:
        """Take resources offline whose robot's heartbeat is older than the timeout.

        Returns the ids that went offline. The checker task calls this every
        ``check_interval``; tests with a manual clock may call it directly.
        """
        now = self._clock.now()
        timeout = self.config.heartbeat_timeout
        gone: list[Resource] = []
        for robot, last in self._last_heartbeat.items():
            if now - last <= timeout:
                continue
            for rid in self._robots[robot]:
                resource = self._entries[rid].resource
                if resource.state is ResourceState.ONLINE:
                    resource.state = ResourceState.OFFLINE
                    self._changed(rid)
                    gone.append(resource)
        for resource in gone:
            await self._publish("resource.offline", resource=self._dump(resource))
        return [r.id for r in gone]

    # -- queries ---------------------------------------------------------

    async def list_resources(self, robot: str | None = None) -> list[Resource]:
        """Every resource (of ``robot`` if given), as copies."""
        ids = self._robot_ids(robot) if robot is not None else list(self._entries)
        return [self._copy(self._entries[rid].resource, deep=True) for rid in ids]

    async def states(self, resource_ids: Iterable[str]) -> dict[str, ResourceState | None]:
        """The state of each resource (``None`` for one that no longer exists)."""
        return {rid: e.resource.state if (e := self._entries.get(rid)) else None for rid in resource_ids}

    async def snapshot(self) -> tuple[list[Resource], list[Lease]]:
        """Every resource and lease as shallow copies: a cheap read for schedulers.

        The copies' list fields are shared with the service; treat them as
        read-only (assign new lists instead of changing them in place).
        """
        resources = [self._copy(entry.resource) for entry in self._entries.values()]
        leases = [lease.model_copy() for entry in self._entries.values() for lease in entry.leases.values()]
        return resources, leases

    async def snapshot_of(self, resource_ids: Iterable[str]) -> tuple[list[Resource], list[Lease]]:
        """:meth:`snapshot` of ``resource_ids`` only (ids that no longer exist are left out)."""
        entries = [entry for rid in resource_ids if (entry := self._entries.get(rid)) is not None]
        resources = [self._copy(entry.resource) for entry in entries]
        leases = [lease.model_copy() for entry in entries for lease in entry.leases.values()]
        return resources, leases

    async def get(self, resource_id: str) -> Resource:
        """One resource, as a copy."""
        return self._copy(self._entry(resource_id).resource, deep=True)

    async def robots(self) -> dict[str, list[str]]:
        """Robot id -> its resource ids."""
        return {robot: list(ids) for robot, ids in self._robots.items()}

    async def leases(self, holder: str | None = None) -> list[Lease]:
        """Current leases (of ``holder`` if given)."""
        return [
            lease.model_copy()
            for entry in self._entries.values()
            for lease in entry.leases.values()
            if holder is None or lease.holder == holder
        ]

    # -- leases ----------------------------------------------------------

    async def acquire(self, holder: str, resource_ids: Iterable[str], priority: int) -> list[Lease]:
        """Lease every resource in ``resource_ids`` if all are online and free."""
        entries = self._lease_request(holder, resource_ids)
        for entry in entries:
            if _blocking_holders(entry, holder):
                raise ResourceUnavailable(
                    f"resource {entry.resource.id!r} is leased by {entry.resource.holders}",
                    resource_id=entry.resource.id,
                    holders=list(entry.resource.holders),
                )
        return await self._grant(holder, entries, priority)

    async def take(
        self, holder: str, resource_ids: Iterable[str], priority: int
    ) -> tuple[list[Lease], list[Lease]]:
        """Lease every resource, displacing lower-priority holders.

        Returns ``(granted, displaced)``. Each displaced holder is told with a
        ``lease.displaced`` event. Nothing changes if any holder's priority is
        equal or higher than ``priority``.
        """
        entries = self._lease_request(holder, resource_ids)
        victims: list[Lease] = []
        for entry in entries:
            for other in _blocking_holders(entry, holder):
                lease = entry.leases[other]
                if lease.priority >= priority:
                    raise PriorityTooLow(
                        f"resource {entry.resource.id!r} is held by {other!r} at priority "
                        f"{lease.priority}, not below {priority}",
                        resource_id=entry.resource.id,
                        holder=other,
                        priority=lease.priority,
                    )
                victims.append(lease)
        for lease in victims:
            self._release(self._entries[lease.resource_id], lease.holder)
        granted = await self._grant(holder, entries, priority)
        for lease in victims:
            await self._publish("lease.displaced", lease=lease.model_dump(mode="json"), by=holder)
            await self._publish("resource.freed", resource_id=lease.resource_id, holder=lease.holder)
        return granted, victims

    async def free(self, holder: str, resource_ids: Iterable[str]) -> None:
        """End ``holder``'s leases of ``resource_ids``; all must be held."""
        check_id(holder, "holder")
        ids = _unique(resource_ids)
        for rid in ids:
            entry = self._entries.get(rid)
            if entry is None or holder not in entry.leases:
                raise LeaseNotHeld(f"{holder!r} holds no lease of {rid!r}", holder=holder, resource_id=rid)
        for rid in ids:
            self._release(self._entries[rid], holder)
        for rid in ids:
            await self._publish("resource.freed", resource_id=rid, holder=holder)

    async def free_all(self, holder: str) -> list[str]:
        """End every lease of ``holder`` (idempotent); returns the freed ids."""
        ids = [rid for rid, entry in self._entries.items() if holder in entry.leases]
        if ids:
            await self.free(holder, ids)
        return ids

    async def reclaim(self, alive: Collection[str], *, scope: Collection[str] | None = None) -> list[Lease]:
        """Free leases whose holder is not in ``alive`` (e.g. after a lost free).

        With ``scope``, only holders in ``scope`` are considered, so a service
        reclaims its own holders and leaves other programs' leases alone.
        """
        orphans = [
            lease
            for entry in self._entries.values()
            for lease in entry.leases.values()
            if lease.holder not in alive and (scope is None or lease.holder in scope)
        ]
        for lease in orphans:
            self._release(self._entries[lease.resource_id], lease.holder)
        for lease in orphans:
            await self._publish(
                "resource.freed", resource_id=lease.resource_id, holder=lease.holder, reclaimed=True
            )
        return orphans

    async def check_lease(self, lease: Lease) -> None:
        """Raise :class:`StaleLease` unless ``lease`` is current."""
        entry = self._entries.get(lease.resource_id)
        current = entry.leases.get(lease.holder) if entry else None
        if current is None or current.epoch != lease.epoch:
            raise StaleLease(
                f"lease of {lease.resource_id!r} by {lease.holder!r} at epoch {lease.epoch} is not current",
                resource_id=lease.resource_id,
                holder=lease.holder,
                epoch=lease.epoch,
            )

    # -- internals -------------------------------------------------------

    def _copy(self, resource: Resource, *, deep: bool = False) -> Resource:
        beat = self._last_heartbeat.get(resource.robot, resource.last_heartbeat)
        return resource.model_copy(deep=deep, update={"last_heartbeat": beat})

    def _dump(self, resource: Resource) -> dict[str, Any]:
        return self._copy(resource).model_dump(mode="json")

    def _retire(self, resource_id: str) -> Resource:
        resource = self._entries.pop(resource_id).resource
        self._retired_epochs[resource_id] = resource.epoch
        self._changed(resource_id)
        return resource

    def _lease_request(self, holder: str, resource_ids: Iterable[str]) -> list[_Entry]:
        check_id(holder, "holder")
        if self._leader is not None:
            self._check_leader()
        ids = _unique(resource_ids)
        if not ids:
            raise InvalidArgument("a lease needs at least one resource id", holder=holder)
        entries = [self._entry(rid) for rid in ids]
        for entry in entries:
            if entry.resource.state is not ResourceState.ONLINE:
                raise ResourceUnavailable(
                    f"resource {entry.resource.id!r} is offline", resource_id=entry.resource.id
                )
        return entries

    async def _grant(self, holder: str, entries: list[_Entry], priority: int) -> list[Lease]:
        granted = []
        for entry in entries:
            resource = entry.resource
            self._changed(resource.id)
            if holder in entry.leases:
                entry.leases[holder].priority = priority
                granted.append(entry.leases[holder].model_copy())
                continue
            if resource.sharing is Sharing.EXCLUSIVE:
                resource.assign_trusted(epoch=resource.epoch + 1)
            lease = Lease(resource_id=resource.id, holder=holder, epoch=resource.epoch, priority=priority)
            entry.leases[holder] = lease
            resource.assign_trusted(holders=[*resource.holders, holder])
            granted.append(lease.model_copy())
        for lease in granted:
            await self._publish("resource.leased", lease=lease.model_dump(mode="json"))
        return granted

    def _check_leader(self) -> None:
        """Fencing: refuse to grant unless this process leads; a new term raises the epochs above it."""
        assert self._leader is not None
        term = self._leader.current_term()
        if term is None or not self._leader.is_leader() or (self._term is not None and term < self._term):
            raise NotLeader(f"this resource service does not lead (term {term})", name="resources", term=term)
        if term != self._term:
            self._term = term
            self.epoch_floor = max(self.epoch_floor, term << 32)
            for entry in self._entries.values():
                if entry.resource.epoch < self.epoch_floor:
                    entry.resource.epoch = self.epoch_floor
                    self._changed(entry.resource.id)

    def _release(self, entry: _Entry, holder: str) -> None:
        del entry.leases[holder]
        entry.resource.assign_trusted(holders=[h for h in entry.resource.holders if h != holder])
        self._changed(entry.resource.id)

    def _changed(self, resource_id: str) -> None:
        for listener in self._listeners:
            listener(resource_id)

    def _entry(self, resource_id: str) -> _Entry:
        entry = self._entries.get(resource_id)
        if entry is None:
            raise UnknownResource(f"no resource {resource_id!r}", resource_id=resource_id)
        return entry

    def _robot_ids(self, robot: str) -> list[str]:
        ids = self._robots.get(robot)
        if ids is None:
            raise UnknownRobot(f"no robot {robot!r}", robot=robot)
        return ids

    def _validate_resources(
        self, robot: str, resources: Sequence[Resource | Mapping[str, Any]]
    ) -> list[Resource]:
        if not resources:
            raise InvalidArgument(f"robot {robot!r} registers no resources", robot=robot)
        specs = [r if isinstance(r, Resource) else _parse_resource(robot, r) for r in resources]
        seen: set[str] = set()
        for spec in specs:
            check_id(spec.id, "resource id", field="id")
            if spec.robot != robot:
                raise InvalidArgument(
                    f"resource {spec.id!r} belongs to {spec.robot!r}, not {robot!r}", robot=robot
                )
            if spec.id in seen:
                raise DuplicateId(f"resource id {spec.id!r} listed twice", resource_id=spec.id)
            seen.add(spec.id)
            owner = self._entries.get(spec.id)
            if owner is not None and owner.resource.robot != robot:
                raise DuplicateId(
                    f"resource id {spec.id!r} belongs to {owner.resource.robot!r}", resource_id=spec.id
                )
            expected = self._catalogue.resource_kinds.get(spec.kind)
            if expected is None:
                raise UnknownResourceKind(f"unknown resource kind {spec.kind!r}", kind=spec.kind)
            if spec.sharing is not expected:
                raise InvalidArgument(
                    f"resource kind {spec.kind!r} is {expected.value}, not {spec.sharing.value}",
                    kind=spec.kind,
                )
        return specs

    @staticmethod
    def _validate_config(timeout: float, interval: float) -> None:
        if not timeout > 0 or not interval > 0:
            raise InvalidArgument(
                f"heartbeat timeout and check interval must be positive (got {timeout}, {interval})",
                heartbeat_timeout=timeout,
            )

    async def _check_loop(self) -> None:
        last, skipped = self._clock.now(), False
        while True:
            await self._clock.sleep(self.config.check_interval)
            now = self._clock.now()
            late, last = now - last - self.config.check_interval, now
            if late > self.config.check_interval and not skipped:
                # This process itself stalled (a long collection, a blocking call, an overloaded
                # machine): the heartbeats that came in meanwhile are still unread, so the robots get
                # one more interval to be heard before the stall is held against them.
                skipped = True
                continue
            skipped = False
            await self.check_heartbeats()

    async def _publish(self, topic: str, **payload: Any) -> None:
        await self._bus.publish(topic, payload, source="resource")


def _spec_doc(resource: Resource) -> dict[str, Any]:
    """What is kept of a registered resource: its declaration, not its state."""
    return resource.model_dump(mode="json", include={"id", "robot", "kind", "sharing"})


def _parse_resource(robot: str, data: Mapping[str, Any]) -> Resource:
    try:
        return Resource.model_validate({"robot": robot, **data})
    except ValidationError as exc:
        error = exc.errors()[0]
        where = ".".join(str(p) for p in error["loc"]) or "resource"
        raise InvalidArgument(f"invalid resource: {where}: {error['msg']}", robot=robot) from exc


def _blocking_holders(entry: _Entry, holder: str) -> list[str]:
    if entry.resource.sharing is Sharing.SHARED:
        return []
    return [h for h in entry.resource.holders if h != holder]


def _unique(resource_ids: Iterable[str]) -> list[str]:
    if isinstance(resource_ids, str):
        raise InvalidArgument("resource ids must be a list, not a string", resource_ids=resource_ids)
    return list(dict.fromkeys(resource_ids))
