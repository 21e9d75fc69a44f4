"""A bus that hands every event it publishes to the event log, in the publisher's own step."""

from __future__ import annotations

import asyncio
from collections.abc import Mapping, Sequence
from typing import Any

from txrobot.shared.bus import DEFAULT_QUEUE_SIZE, Bus, Overflow, Subscription
from txrobot.shared.bus.base import _OWNER_DEFAULT
from txrobot.shared.models import Event

from .log import EventLog

__all__ = ["LoggedBus"]


class LoggedBus(Bus):
    """Publishes on ``inner`` and records each event in ``log`` before the publisher goes on.

    Recording is synchronous: a service that submits a change and then
    publishes its event has both in the store's next commit.
    """

    def __init__(self, inner: Bus, log: EventLog) -> None:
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
        event = await self.inner.publish(topic, payload, source=source, reply_to=reply_to)
        self.log.record(event)
        return event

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
