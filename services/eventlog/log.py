"""The append-only event log: every event but liveness, with monotonic ids, kept in the store.

Ids are the bus's sequence numbers, made durable: a start resumes them above
a reserved mark that is committed before any event uses it, so an id a
client saw is never given to another event, across restarts and crashes.
The websocket sends a logged event only once it is committed
(:meth:`EventLog.durable`), so a client never sees an event the log lost.

This numbering is for one publishing process (the in-process bus, or one
process alone on NATS); processes sharing a NATS bus use
:class:`~txrobot.services.eventlog.StreamEventLog` (:func:`event_log_for`).

Liveness is not history: poses, task progress and reply topics are not
logged (:data:`UNLOGGED`). Retention is bounded by count and age
(:class:`EventLogConfig`); asking for events older than that is
:class:`~txrobot.shared.store.EventsExpired`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator, Sequence
from dataclasses import dataclass

from txrobot.shared.bus import InProcessBus, matches
from txrobot.shared.models import Event
from txrobot.shared.store import EventsExpired, LoggedEvent, Store
from txrobot.shared.timestamps import wall_time

__all__ = ["UNLOGGED", "EventLog", "EventLogConfig"]

log = logging.getLogger(__name__)

#: Topics that are liveness, not history.
UNLOGGED = ("robot.pose", "robot.*.task.progress", "_reply.**", "_idle")

_RESERVED = "events.reserved"
_TRIMMED = "events.trimmed"


@dataclass
class EventLogConfig:
    """Retention and paging of the event log."""

    keep_events: int = 100_000
    """Events kept at most; the oldest go first (``TXROBOT_EVENTS_KEEP``)."""
    keep_seconds: float = 7 * 24 * 3600.0
    """Events older than this go (``TXROBOT_EVENTS_KEEP_SECONDS``)."""
    page_max: int = 1000
    """Most events one page of ``GET /events`` returns."""
    reserve: int = 100_000
    """Ids reserved (committed) ahead of use, so ids survive a crash unused."""
    trim_interval: float = 60.0
    """Seconds between retention passes."""
    ack_timeout: float = 5.0
    """On NATS (:class:`~txrobot.services.eventlog.StreamEventLog`): seconds a publish of a logged
    event waits for the stream to store it before :class:`~txrobot.shared.bus.RequestTimeout`."""

    def __post_init__(self) -> None:
        if self.keep_events < 1 or self.keep_seconds <= 0 or self.page_max < 1:
            raise ValueError("keep_events, keep_seconds and page_max must be positive")
        if self.reserve < 1000 or self.trim_interval <= 0:
            raise ValueError("reserve must be at least 1000 and trim_interval positive")
        if not 0 < self.ack_timeout <= 600:
            raise ValueError(f"ack_timeout must be in (0, 600] seconds, got {self.ack_timeout}")


class EventLog:
    """Records the bus's events in the store and replays them by id."""

    def __init__(self, store: Store, bus: InProcessBus, config: EventLogConfig | None = None) -> None:
        self.store = store
        self.bus = bus
        self.config = config or EventLogConfig()
        self._reserved = 0
        self._last = 0
        self._durable_seq = 0
        self._trimmed = 0
        self._trimmer: asyncio.Task[None] | None = None

    async def start(self) -> None:
        """Resume the ids above everything earlier runs could have used; start retention."""
        _, top = await self.store.event_bounds()
        start = max(await self.store.counter(_RESERVED), top)
        self._trimmed = await self.store.counter(_TRIMMED)
        self._reserved = start + self.config.reserve
        self.store.raise_counter(_RESERVED, self._reserved)
        await self.store.flush()
        self.bus.resume_seq(start)
        self._last = self._durable_seq = start
        self._trimmer = asyncio.create_task(self._trim_loop(), name="event-log-retention")

    async def stop(self) -> None:
        if self._trimmer is not None:
            self._trimmer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._trimmer
            self._trimmer = None

    @staticmethod
    def logged(topic: str) -> bool:
        """Whether events of ``topic`` are history (logged) rather than liveness."""
        return not any(matches(pattern, topic) for pattern in UNLOGGED)

    def record(self, event: Event) -> None:
        """Submit ``event`` (just published) to the log; synchronous, so it shares the publisher's commit."""
        self._last = event.seq
        if event.seq > self._reserved - self.config.reserve // 2:
            self._reserved = event.seq + self.config.reserve
            self.store.raise_counter(_RESERVED, self._reserved)
        if self.logged(event.type):
            self.store.append_event(
                LoggedEvent(event.seq, event.type, dict(event.payload), event.source, wall_time())
            )

    @property
    def last_id(self) -> int:
        """The id of the newest event published."""
        return self._last

    async def horizon(self) -> int:
        """:attr:`last_id`, without suspending: in one process every later event has a higher id and
        reaches the subscriptions made before (the websocket replays up to it, then goes on live)."""
        return self._last

    async def durable(self, event: Event) -> None:
        """Return once ``event`` is committed (at once for liveness events)."""
        if event.seq <= self._durable_seq or not self.logged(event.type):
            return
        target = self._last
        await self.store.flush()
        self._durable_seq = max(self._durable_seq, target)

    async def page(self, after: int, limit: int) -> list[LoggedEvent]:
        """Up to ``limit`` (at most ``page_max``) committed events after id ``after``."""
        self._check(after)
        await self.store.flush()
        return await self.store.events_after(after, min(max(1, limit), self.config.page_max))

    async def replay(
        self, after: int, patterns: Sequence[str], *, through: int
    ) -> AsyncIterator[LoggedEvent]:
        """The committed events after ``after`` up to id ``through`` that match ``patterns``, in order."""
        self._check(after)
        await self.store.flush()
        cursor = after
        while cursor < through:
            page = await self.store.events_after(cursor, self.config.page_max)
            if not page:
                return
            for event in page:
                if event.id > through:
                    return
                if any(matches(p, event.type) for p in patterns):
                    yield event
            cursor = page[-1].id

    async def oldest_id(self) -> int:
        """The oldest id still kept (0 for an empty log)."""
        low, _ = await self.store.event_bounds()
        return low

    def _check(self, after: int) -> None:
        if after < 0:
            raise ValueError(f"after must be a non-negative event id, got {after}")
        if 0 < after < self._trimmed:
            raise expired(after, self._trimmed, self.config)

    async def trim(self) -> int:
        """One retention pass; returns the highest id dropped (0 if none)."""
        await self.store.flush()
        top = await self.store.trim_events(
            keep=self.config.keep_events, older_than=wall_time() - self.config.keep_seconds
        )
        if top:
            self._trimmed = max(self._trimmed, top)
            self.store.raise_counter(_TRIMMED, self._trimmed)
            await self.store.flush()
        return top

    async def _trim_loop(self) -> None:
        while True:
            await asyncio.sleep(self.config.trim_interval)
            try:
                await self.trim()
            except Exception:  # retention must not stop the log
                log.exception("event log retention failed")


def expired(after: int, trimmed: int, config: EventLogConfig) -> EventsExpired:
    """The error for an ``after`` older than what retention kept (both logs raise it)."""
    return EventsExpired(
        f"events after {after} are no longer kept: retention dropped every event up to "
        f"{trimmed} (keep {config.keep_events} events, {config.keep_seconds:g} s); "
        "start again from after=0",
        after=after,
        trimmed=trimmed,
    )
