"""A bus that hands every event it publishes to the event log, in the publisher's own step."""

from __future__ import annotations

import asyncio
from collections.abc import Mapping, Sequence
from typing import Any

from txrobot.shared.bus import DEFAULT_QUEUE_SIZE, Bus, Overflow, Subscription
from txrobot.shared.bus.base import _OWNER_DEFAULT
from txrobot.shared.models import Event

from .log import EventLog
from .stream import StreamEventLog

__all__ = ["LoggedBus"]


class LoggedBus(Bus):
    """Publishes on ``inner`` and records each event in ``log`` before the publisher goes on.

    With an :class:`EventLog` recording is synchronous: a service that submits
    a change and then publishes its event has both in the store's next commit.
    With a :class:`StreamEventLog` a logged event is published through the
    log's stream and ``publish`` returns once the server stored it.
    """

    def __init__(self, inner: Bus, log: EventLog | StreamEventLog) -> None:
        self.inner = inner
        self.log = log

    async def publish(
        self,
        topic: str,
        payload: Mapping[str, Any] | None = None,
        *,
        source: str = "",
        reply_to: str = "",
    ) -> Event:
        if isinstance(self.log, StreamEventLog):  # the stream numbers (and keeps) what is logged
            return await self.log.publish(topic, payload, source=source, reply_to=reply_to)
        event = await self.inner.publish(topic, payload, source=source, reply_to=reply_to)
        self.log.record(event)
        return event

    async def request(
        self,
        topic: str,
        payload: Mapping[str, Any] | None = None,
        *,
        timeout: float = 5.0,
        source: str = "",
    ) -> Event:
        """In one process a request is published (and logged) like any event; across processes it is
        the bus' own request/reply (NATS): a call, not history, and no stream round trip."""
        if isinstance(self.log, StreamEventLog):
            return await self.inner.request(topic, payload, timeout=timeout, source=source)
        return await super().request(topic, payload, timeout=timeout, source=source)

    def subscribe(
        self,
        pattern: str | Sequence[str],
        *,
        maxsize: int = DEFAULT_QUEUE_SIZE,
        overflow: Overflow = Overflow.DROP_OLDEST,
        owner: asyncio.Task[Any] | None = _OWNER_DEFAULT,
        group: str | None = None,
    ) -> Subscription:
        if owner is _OWNER_DEFAULT:  # the caller's task, as the inner bus would take it
            try:
                owner = asyncio.current_task()
            except RuntimeError:
                owner = None
        return self.inner.subscribe(pattern, maxsize=maxsize, overflow=overflow, owner=owner, group=group)

    async def close(self) -> None:
        await self.inner.close()

    @property
    def subscription_count(self) -> int:
        """The inner bus's open subscriptions."""
        return getattr(self.inner, "subscription_count", 0)
