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
stays near-linear.
"""

from __future__ import annotations

import bisect
import heapq
import math
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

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
    _picks: dict[tuple[str, str], tuple[float, str]] = field(default_factory=dict)
    _tables: dict[tuple[str, ...], list[tuple[float, str]]] = field(default_factory=dict)

    @classmethod
    def build(cls, resources: Iterable[Resource], leases: Iterable[Lease]) -> ResourceView:
        view = cls({r.id: r for r in resources})
        for resource in view.resources.values():
            if resource.state is ResourceState.ONLINE:
                view.by_robot_kind[(resource.robot, resource.kind)].append(resource.id)
                view.robots_by_kind[resource.kind].add(resource.robot)
        for lease in leases:
            view.holder_priority[lease.holder] = max(
                lease.priority, view.holder_priority.get(lease.holder, -1)
            )
            view.holder_resources[lease.holder].add(lease.resource_id)
        return view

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
        key = (robot, kind)
        found = self._picks.get(key)
        if found is None:
            found = min(((self.cost(rid), rid) for rid in self.by_robot_kind.get(key, ())), default=_NO_PICK)
            self._picks[key] = found
        return found

    def table(self, kinds: tuple[str, ...]) -> list[tuple[float, str]]:
        """Robots having every kind online, as ``(cost, robot)`` sorted cheapest first."""
        table = self._tables.get(kinds)
        if table is None:
            robots = set.intersection(*(self.robots_by_kind.get(kind, set()) for kind in kinds))
            table = sorted((self._robot_cost(robot, kinds), robot) for robot in robots)
            self._tables[kinds] = table
        return table

    def _robot_cost(self, robot: str, kinds: tuple[str, ...]) -> float:
        return max(self.pick(robot, kind)[0] for kind in kinds)

    def take(self, holder: str, priority: int, resource_ids: Iterable[str]) -> None:
        """Record that ``holder`` now leases ``resource_ids`` (displacing blockers)."""
        touched = set()
        for rid in resource_ids:
            resource = self.resources[rid]
            for victim in self.blockers(rid):
                self.holder_resources[victim].discard(rid)
            holders = [] if resource.sharing is Sharing.EXCLUSIVE else list(resource.holders)
            resource.holders = [*holders, holder]
            self.holder_resources[holder].add(rid)
            touched.add(resource.robot)
        self.holder_priority[holder] = priority
        self._refresh(touched)

    def _refresh(self, robots: set[str]) -> None:
        for key in [key for key in self._picks if key[0] in robots]:
            del self._picks[key]
        for kinds, table in self._tables.items():
            kept = [entry for entry in table if entry[1] not in robots]
            for robot in robots:
                if all(robot in self.robots_by_kind.get(kind, ()) for kind in kinds):
                    bisect.insort(kept, (self._robot_cost(robot, kinds), robot))
            self._tables[kinds] = kept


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
        free = [robot for _, robot in table[:free_end]]
        if weight is None:
            free = free[: self.per_list]
        else:
            free = [r for _, r in heapq.nsmallest(self.per_list, ((weight(index, r), r) for r in free))]
        chosen = list(free)
        if len(chosen) < self.per_list:
            chosen += [robot for _, robot in table[free_end : min(viable_end, free_end + 4 * self.per_list)]]
        found = [
            self._candidate(
                view,
                [view.pick(robot, kind) for kind in kinds],
                robot,
                weight(index, robot) if weight else 0.0,
            )
            for robot in chosen
        ]
        return heapq.nsmallest(self.per_list, found, key=lambda c: c.rank)

    def _mixed(self, view: ResourceView, kinds: tuple[str, ...], priority: int) -> list[Candidate]:
        picks = []
        for kind in kinds:
            options = [view.pick(robot, kind) for robot in sorted(view.robots_by_kind.get(kind, ()))]
            best = min(options, default=_NO_PICK)
            if best[0] >= priority:
                return []
            picks.append(best)
        return [self._candidate(view, picks, "", 0.0)]

    @staticmethod
    def _candidate(
        view: ResourceView, picks: list[tuple[float, str]], robot: str, weight: float
    ) -> Candidate:
        ids = tuple(rid for _, rid in picks)
        exclusive = frozenset(rid for rid in ids if view.resources[rid].sharing is Sharing.EXCLUSIVE)
        victims = frozenset(v for rid in exclusive for v in view.blockers(rid))
        top = max((cost for cost, _ in picks), default=FREE)
        return Candidate(ids, exclusive, victims, robot, weight, (len(victims), top, weight))

    def _combine(self, view: ResourceView, per_list: list[list[Candidate]]) -> Plan | None:
        partials: list[tuple[Candidate, ...]] = [()]
        for candidates in per_list:
            grown = []
            for partial in partials:
                used = frozenset().union(*(c.exclusive for c in partial))
                grown.extend((*partial, c) for c in candidates if not (c.exclusive & used))
            if not grown:
                return None
            grown.sort(key=lambda combo: _score(view, combo))
            partials = grown[: self.beam]
        best = partials[0]
        dangling, _, weight = _score(view, best)
        return Plan(best, dangling, frozenset().union(*(c.victims for c in best)), weight)


def _score(view: ResourceView, combo: tuple[Candidate, ...]) -> tuple[int, tuple[int, ...], float]:
    victims = frozenset().union(*(c.victims for c in combo))
    taken = frozenset().union(*(c.exclusive for c in combo))
    dangling = sum(len(view.holder_resources.get(v, set()) - taken) for v in victims)
    priorities = tuple(sorted((view.holder_priority.get(v, 0) for v in victims), reverse=True))
    return dangling, priorities, sum(c.weight for c in combo)
