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

wins; on a tie the first found. To keep this polynomial, each task list keeps
only its ``per_list`` best candidates and the combination is a beam search
of width ``beam``: exact while ``per_list ** lists <= beam``.
"""

from __future__ import annotations

import heapq
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

from txrobot.shared.models import Lease, Resource, ResourceState, Sharing

__all__ = ["Candidate", "Plan", "Planner", "ResourceView"]

WeightFn = Callable[[int, str], float]


@dataclass
class ResourceView:
    """A snapshot of the resource service, indexed for planning."""

    resources: dict[str, Resource]
    holder_priority: dict[str, int] = field(default_factory=dict)
    holder_resources: dict[str, set[str]] = field(default_factory=lambda: defaultdict(set))
    by_robot_kind: dict[tuple[str, str], list[str]] = field(default_factory=lambda: defaultdict(list))
    robots_by_kind: dict[str, set[str]] = field(default_factory=lambda: defaultdict(set))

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

    def blockers(self, resource_id: str, holder: str = "") -> list[str]:
        """Holders that keep ``holder`` from leasing an exclusive resource."""
        resource = self.resources[resource_id]
        if resource.sharing is Sharing.SHARED:
            return []
        return [h for h in resource.holders if h != holder]

    def take(self, holder: str, priority: int, resource_ids: Iterable[str]) -> None:
        """Record that ``holder`` now leases ``resource_ids`` (displacing blockers)."""
        for rid in resource_ids:
            resource = self.resources[rid]
            for victim in self.blockers(rid, holder):
                self.holder_resources[victim].discard(rid)
            holders = [] if resource.sharing is Sharing.EXCLUSIVE else list(resource.holders)
            resource.holders = [*holders, holder]
            self.holder_resources[holder].add(rid)
        self.holder_priority[holder] = priority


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
        holder: str,
        weight: WeightFn | None = None,
    ) -> Plan | None:
        """The best plan, or ``None`` if the transaction cannot start now."""
        per_list = []
        for index, kinds in enumerate(needs):
            candidates = self._candidates(view, kinds, priority, holder, index, weight)
            if not candidates:
                return None
            per_list.append(candidates)
        return self._combine(view, per_list)

    def _candidates(
        self,
        view: ResourceView,
        kinds: tuple[str, ...],
        priority: int,
        holder: str,
        index: int,
        weight: WeightFn | None,
    ) -> list[Candidate]:
        if not kinds:
            return [Candidate((), frozenset(), frozenset(), "", 0.0, (0, -1, 0.0))]
        robots = set.intersection(*(view.robots_by_kind.get(kind, set()) for kind in kinds))
        found = []
        for robot in sorted(robots):
            picks = [self._pick(view, view.by_robot_kind[(robot, kind)], priority, holder) for kind in kinds]
            if None not in picks:
                found.append(self._candidate(view, picks, robot, weight(index, robot) if weight else 0.0))
        if not found and robots == set():
            found = self._mixed(view, kinds, priority, holder)
        return heapq.nsmallest(self.per_list, found, key=lambda c: c.rank)

    def _mixed(
        self, view: ResourceView, kinds: tuple[str, ...], priority: int, holder: str
    ) -> list[Candidate]:
        picks = []
        for kind in kinds:
            ids = [
                rid
                for robot in sorted(view.robots_by_kind.get(kind, ()))
                for rid in view.by_robot_kind[(robot, kind)]
            ]
            picks.append(self._pick(view, ids, priority, holder))
        if None in picks:
            return []
        return [self._candidate(view, picks, "", 0.0)]

    @staticmethod
    def _pick(view: ResourceView, ids: list[str], priority: int, holder: str) -> tuple[str, int] | None:
        """The resource of ``ids`` cheapest to lease, with the highest priority it displaces."""
        best: tuple[str, int] | None = None
        for rid in ids:
            blockers = view.blockers(rid, holder)
            cost = max((view.holder_priority.get(b, priority) for b in blockers), default=-1)
            if cost >= priority:
                continue
            if best is None or cost < best[1]:
                best = (rid, cost)
                if cost < 0:
                    break
        return best

    @staticmethod
    def _candidate(view: ResourceView, picks: list, robot: str, weight: float) -> Candidate:
        ids = tuple(rid for rid, _ in picks)
        exclusive = frozenset(rid for rid in ids if view.resources[rid].sharing is Sharing.EXCLUSIVE)
        victims = frozenset(v for rid in exclusive for v in view.blockers(rid))
        top = max((cost for _, cost in picks), default=-1)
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
