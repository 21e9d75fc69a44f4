"""The event log across processes: a JetStream stream numbers, keeps and orders the events.

With several processes publishing on one NATS bus, no process can number the
events itself. Each publishes a logged event through the log's stream
(:meth:`NatsBus.publish_logged <txrobot.shared.bus.nats.NatsBus.publish_logged>`):
the server gives it the stream's next sequence number (its id, one order for
every process), stores it and republishes it to the subscribers with that id.
Paging and replay read the stream, so every process pages the same history;
retention is the stream's own (``keep_events`` messages, ``keep_seconds``);
the store keeps nothing of the log. See docs/architecture.md, "The event log
across processes".
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any

from txrobot.shared.bus import matches
from txrobot.shared.models import Event
from txrobot.shared.store import LoggedEvent

from .log import EventLog, EventLogConfig, expired

if TYPE_CHECKING:
    from txrobot.shared.bus.nats import LogState, NatsBus

__all__ = ["StreamEventLog"]


class StreamEventLog:
    """The event log of one process on a NATS bus shared with others (the interface of :class:`EventLog`).

    ``last_id`` is the newest id this process received; every id at or below
    what :meth:`horizon` returns is in the log, and every event with a higher
    id reaches the subscriptions made before the call.
    """

    def __init__(self, bus: NatsBus, config: EventLogConfig | None = None) -> None:
        self.bus = bus
        self.config = config or EventLogConfig()
        self._last = 0
        self._trimmed = 0

    async def start(self) -> None:
        """Create the stream, or bring its retention to this configuration."""
        state = await self.bus.ensure_log_stream(
            keep_events=self.config.keep_events, keep_seconds=self.config.keep_seconds
        )
        self._seen(state)
        self._last = max(self._last, state.last)

    async def stop(self) -> None:
        """Nothing to stop: the server keeps the stream and applies retention."""

    logged = staticmethod(EventLog.logged)

    async def publish(
        self, topic: str, payload: Mapping[str, Any] | None, *, source: str, reply_to: str
    ) -> Event:
        """Publish ``topic``: through the stream if it is history (returns once stored), else as it is."""
        if not self.logged(topic):
            return await self.bus.publish(topic, payload, source=source, reply_to=reply_to)
        event = await self.bus.publish_logged(
            topic, payload, source=source, reply_to=reply_to, timeout=self.config.ack_timeout
        )
        self.record(event)
        return event

    def record(self, event: Event) -> None:
        """Nothing to do: an event published through the stream is logged already.

        Its id does not raise :attr:`last_id`: the republished copy may still be on its way to this
        process's subscriptions, and a client told ``last_id`` must get every later delivery above it.
        """

    @property
    def last_id(self) -> int:
        """The newest id this process received (or the stream's last when it started): every event
        delivered to its subscriptions from now on has a higher id."""
        return max(self._last, self.bus.log_seen)

    async def horizon(self) -> int:
        """An id such that everything at or below it is in the log and every later event reaches the
        subscriptions made before this call (asked of the server after their subscriptions)."""
        state = await self.bus.log_state()
        self._seen(state)
        return state.last

    async def durable(self, event: Event) -> None:
        """At once: a logged event reaches subscribers only after the server stored it."""

    async def page(self, after: int, limit: int) -> list[LoggedEvent]:
        """Up to ``limit`` (at most ``page_max``) logged events after id ``after``."""
        self._check_id(after)
        rows = await self.bus.read_log(after, min(max(1, limit), self.config.page_max))
        await self._check_kept(after, rows)
        return [_logged(event, at) for event, at in rows]

    async def replay(
        self, after: int, patterns: Sequence[str], *, through: int
    ) -> AsyncIterator[LoggedEvent]:
        """The logged events after ``after`` up to id ``through`` that match ``patterns``, in order."""
        self._check_id(after)
        cursor = after
        while cursor < through:
            rows = await self.bus.read_log(cursor, self.config.page_max, upto=through)
            await self._check_kept(cursor, rows)
            if not rows:
                return
            for event, at in rows:
                if any(matches(p, event.type) for p in patterns):
                    yield _logged(event, at)
            cursor = rows[-1][0].seq

    async def oldest_id(self) -> int:
        """The oldest id still kept (0 for an empty log)."""
        state = await self.bus.log_state()
        self._seen(state)
        return state.first if state.messages else 0

    async def trim(self) -> int:
        """The server trims as it goes (the stream's limits): the highest id it dropped (0 if none)."""
        self._seen(await self.bus.log_state())
        return self._trimmed

    def _seen(self, state: LogState) -> None:
        self._trimmed = max(self._trimmed, state.trimmed)

    @staticmethod
    def _check_id(after: int) -> None:
        if after < 0:
            raise ValueError(f"after must be a non-negative event id, got {after}")

    async def _check_kept(self, after: int, rows: list[tuple[Event, float]]) -> None:
        """Raise :class:`EventsExpired` if retention dropped an event after ``after`` before it was read.

        The stream's ids are dense (every message is a logged event), so a first id above
        ``after + 1`` means the ones between were dropped.
        """
        if after <= 0:
            return
        if rows:
            if rows[0][0].seq > after + 1:
                self._trimmed = max(self._trimmed, rows[0][0].seq - 1)
            else:
                return
        else:
            self._seen(await self.bus.log_state())
        if after < self._trimmed:
            raise expired(after, self._trimmed, self.config)


def _logged(event: Event, at: float) -> LoggedEvent:
    return LoggedEvent(event.seq, event.type, dict(event.payload), event.source, at)
