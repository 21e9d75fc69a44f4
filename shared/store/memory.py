"""The in-memory store: nothing survives the process (tests, and the baseline of the benchmarks)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

from ._json import parse
from ._schema import SCHEMA_VERSION
from .base import Append, Delete, LoggedEvent, Op, Put, RaiseCounter, Store

__all__ = ["MemoryStore"]


class MemoryStore(Store):
    """Keeps everything in dictionaries; documents are copied through JSON like the real backends."""

    kind = "memory"

    def __init__(self) -> None:
        super().__init__()
        self._docs: dict[str, dict[str, str]] = {}
        self._counters: dict[str, int] = {}
        self._events: dict[int, LoggedEvent] = {}

    async def _connect(self) -> None:
        pass

    async def _disconnect(self) -> None:
        pass

    async def _commit(self, batch: Sequence[Op]) -> None:
        for op in batch:
            if isinstance(op, Put):
                self._docs.setdefault(op.collection, {})[op.key] = op.text
            elif isinstance(op, Delete):
                self._docs.get(op.collection, {}).pop(op.key, None)
            elif isinstance(op, RaiseCounter):
                self._counters[op.name] = max(self._counters.get(op.name, 0), op.value)
            elif isinstance(op, Append):
                event = op.event
                self._events[event.id] = LoggedEvent(
                    event.id, event.type, json.loads(op.text), event.source, event.timestamp
                )

    async def load(self, collection: str) -> dict[str, dict[str, Any]]:
        return {key: parse(text) for key, text in self._docs.get(collection, {}).items()}

    async def counter(self, name: str) -> int:
        return self._counters.get(name, 0)

    async def events_after(self, after: int, limit: int) -> list[LoggedEvent]:
        ids = sorted(i for i in self._events if i > after)[: max(0, limit)]
        return [self._events[i] for i in ids]

    async def event_bounds(self) -> tuple[int, int]:
        return (min(self._events), max(self._events)) if self._events else (0, 0)

    async def trim_events(self, *, keep: int, older_than: float = -math.inf) -> int:
        ids = sorted(self._events)
        doomed = set(ids[: max(0, len(ids) - keep)])
        doomed |= {i for i, e in self._events.items() if e.timestamp < older_than}
        for i in doomed:
            del self._events[i]
        return max(doomed, default=0)

    async def schema_version(self) -> int:
        return SCHEMA_VERSION
