"""What the gateway needs of an event log, whichever numbers the events (a Protocol)."""

from __future__ import annotations

from collections.abc import AsyncIterator, Sequence
from typing import Protocol

from txrobot.shared.models import Event
from txrobot.shared.store import LoggedEvent

__all__ = ["EventHistory"]


class EventHistory(Protocol):
    """What ``/events`` and ``/ws`` read of :class:`~.log.EventLog` and :class:`~.stream.StreamEventLog`."""

    @property
    def last_id(self) -> int: ...

    async def horizon(self) -> int:
        """An id such that every id at or below it is in the log and every later event reaches the
        subscriptions made before the call."""
        ...

    async def durable(self, event: Event) -> None: ...

    async def page(self, after: int, limit: int) -> list[LoggedEvent]: ...

    def replay(self, after: int, patterns: Sequence[str], *, through: int) -> AsyncIterator[LoggedEvent]: ...

    async def oldest_id(self) -> int: ...
