"""The scheduler's queue, indexed by what each transaction waits for (issue 20).

Queued transactions with the same *signature* (priority and needed resource
kinds, :attr:`Record.signature`) fit the same resources, so they wait in one
*lane*, first registered first. A tick serves the lanes in queue order
(highest priority first, then first registered) and, as before, stops
serving a lane at its first transaction that cannot start: that lane is then
*blocked*, and stays blocked across ticks until a resource of a kind it needs
comes online or gets cheaper (:meth:`IndexedQueue.wake`). A tick therefore
re-examines only the lanes a registration or a resource change may have
unblocked, and one with nothing new examines none.
"""

from __future__ import annotations

import bisect
import heapq
from collections import defaultdict
from collections.abc import Iterable, Iterator
from operator import attrgetter

from ._record import Record

__all__ = ["IndexedQueue"]

_ORDER = attrgetter("order")


def _kinds(signature: tuple) -> frozenset[str]:
    _priority, needs = signature
    return frozenset(kind for kinds in needs for kind in kinds)


class IndexedQueue:
    """Queued records in lanes by signature, with the lanes a tick must look at again."""

    def __init__(self) -> None:
        self._lanes: dict[tuple, list[Record]] = {}
        self._by_kind: dict[str, set[tuple]] = defaultdict(set)
        self._pending: set[tuple] = set()
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[Record]:
        """Every queued record, in queue order."""
        return heapq.merge(*list(self._lanes.values()), key=_sort_key)

    def add(self, record: Record) -> None:
        """Queue ``record``; a new lane is examined at the next tick, a blocked one stays blocked."""
        signature = record.signature
        lane = self._lanes.get(signature)
        if lane is None:
            lane = self._lanes[signature] = []
            for kind in _kinds(signature):
                self._by_kind[kind].add(signature)
            self._pending.add(signature)
        if not lane or lane[-1].order < record.order:
            lane.append(record)
        else:  # restored out of order (after a restart)
            bisect.insort(lane, record, key=_ORDER)
        self._count += 1

    def remove(self, record: Record) -> None:
        """Take ``record`` out of the queue; raises ``ValueError`` if it is not queued."""
        signature = record.signature
        lane = self._lanes.get(signature, [])
        index = bisect.bisect_left(lane, record.order, key=_ORDER)
        if index == len(lane) or lane[index] is not record:
            raise ValueError(f"transaction {record.id!r} is not queued")
        del lane[index]
        self._count -= 1
        if not lane:
            del self._lanes[signature]
            self._pending.discard(signature)
            for kind in _kinds(signature):
                lanes = self._by_kind[kind]
                lanes.discard(signature)
                if not lanes:
                    del self._by_kind[kind]

    def block(self, signature: tuple) -> None:
        """The lane's head cannot start: skip the lane until :meth:`wake` names a kind it needs."""
        self._pending.discard(signature)

    def wake(self, kinds: Iterable[str]) -> None:
        """Resources of ``kinds`` came online or got cheaper: their lanes are examined again."""
        for kind in kinds:
            self._pending.update(self._by_kind.get(kind, ()))

    def wake_all(self) -> None:
        """Examine every lane again (a full re-scan)."""
        self._pending = set(self._lanes)

    @property
    def pending(self) -> int:
        """Lanes the next tick examines."""
        return len(self._pending)

    def ready(self) -> Iterator[Record]:
        """The heads of the lanes to examine, in queue order.

        The caller either starts the record it gets (:meth:`remove`: the lane's next record follows
        in order) or blocks its lane (:meth:`block`); the lanes are read again after each record,
        so changes made meanwhile (while the caller awaited) are seen. Lanes added meanwhile wait
        for the next tick, as records registered during a tick always did.
        """
        heap = [
            (lane[0].sort_key, signature) for signature in self._pending if (lane := self._lanes[signature])
        ]
        heapq.heapify(heap)
        while heap:
            key, signature = heapq.heappop(heap)
            lane = self._lanes.get(signature)
            if not lane or signature not in self._pending:
                continue
            head = lane[0]
            if head.sort_key != key:  # the lane changed while the caller awaited
                heapq.heappush(heap, (head.sort_key, signature))
                continue
            yield head
            lane = self._lanes.get(signature)
            if lane and signature in self._pending and lane[0] is not head:
                heapq.heappush(heap, (lane[0].sort_key, signature))


def _sort_key(record: Record) -> tuple[int, int]:
    return record.sort_key
