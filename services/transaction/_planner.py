"""Choosing resources for a queued transaction (thesis 3.2.1, figure 3.2).

For each task list the planner lists *candidates*: one resource of every
needed kind, all from one robot group where any robot has them all, else
the best resource of each kind wherever it is. A candidate may need to take
resources over from lower-priority holders; it is impossible if an equal or
higher priority holds one. Candidates of all task lists are then combined
(no exclusive resource twice) and the combination with the least

1. dangling resources (what the displaced transactions hold but the new one
   does not take: it is freed and left unused),
2. priorities taken over (the displaced priorities, highest first, compared
   lexicographically: none beats any),
3. total attribute weight,

wins; on a tie the first found (robots in id order).

To stay polynomial the search is pruned: each task list keeps its
``per_list`` best candidates (free ones first; candidates that displace
someone are pre-selected by the highest priority they displace) and the
combination is a beam search of width ``beam``, exact while
``per_list ** lists <= beam``. The view caches, per set of needed kinds, the
robots sorted by the highest priority they would displace, and updates only
the robots a start touches, so admitting many transactions in one tick
stays near-linear. The scheduler keeps one view across ticks and applies
only the resources that changed (:meth:`ResourceView.sync`), which also says
which kinds became easier to get: what a waiting transaction may now start
with.
"""

from __future__ import annotations

import bisect
import heapq
import math
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace

from txrobot.shared.models import Lease, Resource, ResourceState, Sharing

__all__ = ["FREE", "Candidate", "Plan", "Planner", "ResourceView"]

WeightFn = Callable[[int, str], float]

#: The displacement cost of a free resource.
FREE = -1
_NO_PICK = (math.inf, "")


@dataclass
class ResourceView:
    """A snapshot of the resource service, indexed for planning.

    Planning is for transactions that hold nothing yet, so every holder of an
    exclusive resource blocks it.
    """

    resources: dict[str, Resource]
    holder_priority: dict[str, int] = field(default_factory=dict)
    holder_resources: dict[str, set[str]] = field(default_factory=lambda: defaultdict(set))
    by_robot_kind: dict[tuple[str, str], list[str]] = field(default_factory=lambda: defaultdict(list))
    robots_by_kind: dict[str, set[str]] = field(default_factory=lambda: defaultdict(set))
    _lease_priority: dict[str, dict[str, int]] = field(default_factory=lambda: defaultdict(dict))
    _picks: dict[str, dict[str, tuple[float, str]]] = field(default_factory=dict)
    _candidates: dict[str, dict[tuple[str, ...], Candidate]] = field(default_factory=dict)
    _tables: dict[tuple[str, ...], list[tuple[float, str]]] = field(default_factory=dict)
    _table_costs: dict[tuple[str, ...], dict[str, float]] = field(default_factory=dict)

    @classmethod
    def build(cls, resources: Iterable[Resource], leases: Iterable[Lease]) -> ResourceView:
        view = cls({r.id: r for r in resources})
        for resource in view.resources.values():
            if resource.state is ResourceState.ONLINE:
                view._index(resource)
        for lease in leases:
            view._lease_priority[lease.holder][lease.resource_id] = lease.priority
            view.holder_resources[lease.holder].add(lease.resource_id)
        for holder, priorities in view._lease_priority.items():
            view.holder_priority[holder] = max(priorities.values())
        return view

    def sync(
        self, resource_ids: Iterable[str], resources: Iterable[Resource], leases: Iterable[Lease]
    ) -> set[str]:
        """Apply the current state of ``resource_ids``: ``resources`` are those of them that still
        exist, ``leases`` all their leases (a :meth:`ResourceService.snapshot_of` of them).

        Returns the kinds of resources that came online, got cheaper to lease (lower blockers) or
        changed blockers at the same cost: only a transaction needing one of them can have become
        startable (what only gets dearer, goes offline or goes away blocks more, never less).
        """
        ids = set(resource_ids)
        before = {rid: self._availability(rid) for rid in ids}
        previous = {rid: self._holders(rid) for rid in ids}
        robots: set[str] = set()
        holders: set[str] = set()
        for rid in ids:
            old = self.resources.pop(rid, None)
            if old is None:
                continue
            robots.add(old.robot)
            if old.state is ResourceState.ONLINE:
                self._unindex(old)
            for holder in old.holders:
                self._drop_lease(holder, rid)
                holders.add(holder)
        for resource in resources:
            self.resources[resource.id] = resource
            robots.add(resource.robot)
            if resource.state is ResourceState.ONLINE:
                self._index(resource)
        for lease in leases:
            self._lease_priority[lease.holder][lease.resource_id] = lease.priority
            self.holder_resources[lease.holder].add(lease.resource_id)
            holders.add(lease.holder)
        woken = self._reprice(holders, robots)
        for rid in ids:
            resource = self.resources.get(rid)
            if resource is None:
                continue
            after = self._availability(rid)
            if after < before[rid] or (after == before[rid] and self._holders(rid) != previous[rid]):
                woken.add(resource.kind)
        self._refresh(robots)
        return woken

    def blockers(self, resource_id: str) -> list[str]:
        """Holders that keep a newcomer from leasing an exclusive resource."""
        resource = self.resources[resource_id]
        return [] if resource.sharing is Sharing.SHARED else list(resource.holders)

    def cost(self, resource_id: str) -> float:
        """The highest priority a lease of the resource displaces (FREE if none)."""
        blockers = self.blockers(resource_id)
        return max((self.holder_priority.get(b, math.inf) for b in blockers), default=FREE)

    def pick(self, robot: str, kind: str) -> tuple[float, str]:
        """The robot's cheapest online resource of ``kind``: ``(cost, id)``."""
        picks = self._picks.get(robot)
        if picks is None:
            picks = self._picks[robot] = {}
        found = picks.get(kind)
        if found is None:
            options = self.by_robot_kind.get((robot, kind), ())
            found = picks[kind] = min(((self.cost(rid), rid) for rid in options), default=_NO_PICK)
        return found

    def candidate(self, robot: str, kinds: tuple[str, ...]) -> Candidate:
        """The robot's cheapest resources of ``kinds`` (all online) as an unweighted candidate."""
        cached = self._candidates.get(robot)
        if cached is None:
            cached = self._candidates[robot] = {}
        found = cached.get(kinds)
        if found is None:
            found = cached[kinds] = _candidate(self, [self.pick(robot, kind) for kind in kinds], robot, 0.0)
        return found

    def table(self, kinds: tuple[str, ...]) -> list[tuple[float, str]]:
        """Robots having every kind online, as ``(cost, robot)`` sorted cheapest first."""
        table = self._tables.get(kinds)
        if table is None:
            robots = set.intersection(*(self.robots_by_kind.get(kind, set()) for kind in kinds))
            costs = {robot: self._robot_cost(robot, kinds) for robot in robots}
            table = sorted((cost, robot) for robot, cost in costs.items())
            self._tables[kinds], self._table_costs[kinds] = table, costs
        return table

    def _robot_cost(self, robot: str, kinds: tuple[str, ...]) -> float:
        return max(self.pick(robot, kind)[0] for kind in kinds)

    def take(self, holder: str, priority: int, resource_ids: Iterable[str]) -> None:
        """Record that ``holder`` now leases ``resource_ids`` (displacing blockers)."""
        touched = set()
        for rid in resource_ids:
            resource = self.resources[rid]
            for victim in self.blockers(rid):
                self._drop_lease(victim, rid)
            holders = [] if resource.sharing is Sharing.EXCLUSIVE else list(resource.holders)
            resource.assign_trusted(holders=[*holders, holder])  # the view's own copy, on the hot path
            self.holder_resources[holder].add(rid)
            self._lease_priority[holder][rid] = priority
            touched.add(resource.robot)
        self.holder_priority[holder] = priority
        self._refresh(touched)

    # -- keeping the indexes ---------------------------------------------

    def _index(self, resource: Resource) -> None:
        self.by_robot_kind[(resource.robot, resource.kind)].append(resource.id)
        self.robots_by_kind[resource.kind].add(resource.robot)

    def _unindex(self, resource: Resource) -> None:
        key = (resource.robot, resource.kind)
        ids = self.by_robot_kind.get(key, [])
        if resource.id in ids:
            ids.remove(resource.id)
        if not ids:
            self.by_robot_kind.pop(key, None)
            robots = self.robots_by_kind.get(resource.kind)
            if robots is not None:
                robots.discard(resource.robot)
                if not robots:
                    del self.robots_by_kind[resource.kind]

    def _drop_lease(self, holder: str, resource_id: str) -> None:
        held = self.holder_resources.get(holder)
        if held is not None:
            held.discard(resource_id)
        priorities = self._lease_priority.get(holder)
        if priorities is not None:
            priorities.pop(resource_id, None)

    def _holders(self, resource_id: str) -> tuple[str, ...]:
        """The blockers of ``resource_id`` (none for a shared or missing one), in a fixed order."""
        return tuple(sorted(self.blockers(resource_id))) if resource_id in self.resources else ()

    def _availability(self, resource_id: str) -> float:
        resource = self.resources.get(resource_id)
        if resource is None or resource.state is not ResourceState.ONLINE:
            return math.inf
        return self.cost(resource_id)

    def _reprice(self, holders: set[str], robots: set[str]) -> set[str]:
        """Recompute the priorities of ``holders``; adds the robots whose costs change to ``robots``
        and returns the kinds a lower priority makes cheaper."""
        woken: set[str] = set()
        for holder in holders:
            old = self.holder_priority.get(holder)
            priorities = self._lease_priority.get(holder)
            if not priorities:  # a holder without leases is forgotten
                self._lease_priority.pop(holder, None)
                self.holder_resources.pop(holder, None)
                self.holder_priority.pop(holder, None)
                continue
            new = self.holder_priority[holder] = max(priorities.values())
            if new == old:
                continue
            for rid in self.holder_resources.get(holder, ()):
                resource = self.resources.get(rid)
                if resource is not None:
                    robots.add(resource.robot)
                    if old is not None and new < old:
                        woken.add(resource.kind)
        return woken

    def _refresh(self, robots: set[str]) -> None:
        """Drop the cached picks of ``robots`` and re-rank them in every table."""
        for robot in robots:
            self._picks.pop(robot, None)
            self._candidates.pop(robot, None)
        for kinds, table in self._tables.items():
            costs = self._table_costs[kinds]
            for robot in robots:
                old = costs.pop(robot, None)
                if old is not None:
                    del table[bisect.bisect_left(table, (old, robot))]
                if all(robot in self.robots_by_kind.get(kind, ()) for kind in kinds):
                    cost = costs[robot] = self._robot_cost(robot, kinds)
                    bisect.insort(table, (cost, robot))


@dataclass(frozen=True)
class Candidate:
    """Resources for one task list."""

    resources: tuple[str, ...]
    exclusive: frozenset[str]
    victims: frozenset[str]
    robot: str
    weight: float
    rank: tuple


@dataclass(frozen=True)
class Plan:
    """The chosen resources: one candidate per task list."""

    candidates: tuple[Candidate, ...]
    dangling: int
    victims: frozenset[str]
    weight: float

    @property
    def resource_ids(self) -> list[str]:
        """Every resource the plan leases, without repeats."""
        return list(dict.fromkeys(rid for c in self.candidates for rid in c.resources))


@dataclass
class Planner:
    """Finds the best :class:`Plan` for a transaction in a :class:`ResourceView`."""

    per_list: int = 8
    """Candidates kept per task list."""
    beam: int = 64
    """Partial combinations kept while combining task lists."""

    def plan(
        self,
        view: ResourceView,
        needs: Sequence[tuple[str, ...]],
        priority: int,
        weight: WeightFn | None = None,
    ) -> Plan | None:
        """The best plan, or ``None`` if the transaction cannot start now."""
        per_list = []
        for index, kinds in enumerate(needs):
            candidates = self._candidates(view, kinds, priority, index, weight)
            if not candidates:
                return None
            per_list.append(candidates)
        return self._combine(view, per_list)

    def _candidates(
        self, view: ResourceView, kinds: tuple[str, ...], priority: int, index: int, weight: WeightFn | None
    ) -> list[Candidate]:
        if not kinds:
            return [Candidate((), frozenset(), frozenset(), "", 0.0, (0, FREE, 0.0))]
        table = view.table(kinds)
        if not table:
            return self._mixed(view, kinds, priority)
        viable_end = bisect.bisect_left(table, (priority, ""))
        free_end = bisect.bisect_left(table, (FREE + 0.5, ""))
        if weight is None:  # the first free robots in id order: no need to copy them all
            free = [robot for _, robot in table[: min(free_end, self.per_list)]]
        else:
            weighed = ((weight(index, robot), robot) for _, robot in table[:free_end])
            free = [robot for _, robot in heapq.nsmallest(self.per_list, weighed)]
        chosen = list(free)
        if len(chosen) < self.per_list:
            chosen += [robot for _, robot in table[free_end : min(viable_end, free_end + 4 * self.per_list)]]
        found = [view.candidate(robot, kinds) for robot in chosen]
        if weight is None and len(chosen) == len(free):  # all free and unweighted: all rank the same
            return found
        if weight is not None:
            found = [replace(c, weight=(w := weight(index, c.robot)), rank=(*c.rank[:2], w)) for c in found]
        return heapq.nsmallest(self.per_list, found, key=lambda c: c.rank)

    def _mixed(self, view: ResourceView, kinds: tuple[str, ...], priority: int) -> list[Candidate]:
        picks = []
        for kind in kinds:
            options = [view.pick(robot, kind) for robot in sorted(view.robots_by_kind.get(kind, ()))]
            best = min(options, default=_NO_PICK)
            if best[0] >= priority:
                return []
            picks.append(best)
        return [_candidate(view, picks, "", 0.0)]

    def _combine(self, view: ResourceView, per_list: list[list[Candidate]]) -> Plan | None:
        partials: list[tuple[Candidate, ...]] = [()]
        last = len(per_list) - 1
        # Free, unweighted candidates score the same in every combination: the (stable) sort would
        # keep the order it found them in, so it is left out.
        uniform = all(not c.victims and not c.weight for candidates in per_list for c in candidates)
        for step, candidates in enumerate(per_list):
            grown = []
            for partial in partials:
                used = frozenset().union(*(c.exclusive for c in partial))
                grown.extend((*partial, c) for c in candidates if not (c.exclusive & used))
            if not grown:
                return None
            if uniform:
                partials = grown[:1] if step == last else grown[: self.beam]
            elif step == last:  # only the best is needed: min keeps the first of equals, as the sort did
                partials = [min(grown, key=lambda combo: _score(view, combo))]
            else:
                grown.sort(key=lambda combo: _score(view, combo))
                partials = grown[: self.beam]
        best = partials[0]
        dangling, _, weight = _score(view, best)
        return Plan(best, dangling, frozenset().union(*(c.victims for c in best)), weight)


def _candidate(view: ResourceView, picks: list[tuple[float, str]], robot: str, weight: float) -> Candidate:
    ids = tuple(rid for _, rid in picks)
    exclusive = frozenset(rid for rid in ids if view.resources[rid].sharing is Sharing.EXCLUSIVE)
    victims = frozenset(v for rid in exclusive for v in view.blockers(rid))
    top = max((cost for cost, _ in picks), default=FREE)
    return Candidate(ids, exclusive, victims, robot, weight, (len(victims), top, weight))


def _score(view: ResourceView, combo: tuple[Candidate, ...]) -> tuple[int, tuple[int, ...], float]:
    if not any(c.victims for c in combo):  # the common case: free resources only
        return 0, (), sum(c.weight for c in combo)
    victims = frozenset().union(*(c.victims for c in combo))
    taken = frozenset().union(*(c.exclusive for c in combo))
    dangling = sum(len(view.holder_resources.get(v, set()) - taken) for v in victims)
    priorities = tuple(sorted((view.holder_priority.get(v, 0) for v in victims), reverse=True))
    return dangling, priorities, sum(c.weight for c in combo)
