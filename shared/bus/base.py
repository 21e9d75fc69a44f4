"""The bus interface every backend implements.

The API is deliberately small: :meth:`Bus.publish`, :meth:`Bus.subscribe`,
and request/reply on top of them (:meth:`Bus.request`, :meth:`Bus.reply`).
Subscriptions may form queue groups (``subscribe(..., group="name")``): each
event goes to one member of each group, so N workers share the work; requests
to a group's topic are load-balanced RPC.
The in-process backend is :class:`~txrobot.shared.bus.InProcessBus`; a
network broker backend for deployments across hosts implements the same base.
"""

from __future__ import annotations

import asyncio
import uuid
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

from txrobot.shared.models import Event

from .exceptions import InvalidTopic, RequestTimeout
from .subscription import Overflow, Subscription

__all__ = ["DEFAULT_QUEUE_SIZE", "Bus"]

DEFAULT_QUEUE_SIZE = 1024
_OWNER_DEFAULT: Any = object()


class Bus(ABC):
    """Topic-based publish/subscribe of :class:`~txrobot.shared.models.Event`."""

    @abstractmethod
    async def publish(
        self,
        topic: str,
        payload: Mapping[str, Any] | None = None,
        *,
        source: str = "",
        reply_to: str = "",
    ) -> Event:
        """Deliver an event to every subscription matching ``topic``; returns it."""

    @abstractmethod
    def subscribe(
        self,
        pattern: str | Sequence[str],
        *,
        maxsize: int = DEFAULT_QUEUE_SIZE,
        overflow: Overflow = Overflow.DROP_OLDEST,
        owner: asyncio.Task[Any] | None = _OWNER_DEFAULT,
        group: str | None = None,
    ) -> Subscription:
        """A new subscription to ``pattern`` (or several; wildcards ``*`` and ``**``).

        An event matching several of its patterns is delivered once.

        With a ``group`` name (letters, digits, ``_``, ``-``; else
        :class:`ValueError`), each event is delivered to exactly one of the
        open subscriptions of that group that match it (the group's members
        share the events); subscriptions of other groups and those without a
        group still get it. A closed member's share goes to the others.

        It is closed when ``owner`` finishes or is cancelled; ``owner``
        defaults to the calling task, and ``None`` ties it to no task.
        """

    @abstractmethod
    async def close(self) -> None:
        """Close every subscription and refuse further publishing (idempotent)."""

    async def request(
        self,
        topic: str,
        payload: Mapping[str, Any] | None = None,
        *,
        timeout: float = 5.0,
        source: str = "",
    ) -> Event:
        """Publish with a private reply topic and wait for the first reply."""
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        reply_to = f"_reply.{uuid.uuid4().hex}"
        async with self.subscribe(reply_to, maxsize=1, owner=None) as replies:
            await self.publish(topic, payload, source=source, reply_to=reply_to)
            try:
                return await replies.get(timeout=timeout)
            except TimeoutError as exc:
                raise RequestTimeout(
                    f"no reply to {topic!r} within {timeout} s", topic=topic, timeout=timeout
                ) from exc

    async def reply(
        self, request: Event, payload: Mapping[str, Any] | None = None, *, source: str = ""
    ) -> Event:
        """Answer ``request`` on its reply topic."""
        if not request.reply_to:
            raise InvalidTopic(f"event {request.type!r} expects no reply", topic=request.type)
        return await self.publish(request.reply_to, payload, source=source)
