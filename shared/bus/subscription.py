"""A subscriber's bounded queue of events.

Each subscription owns one bounded queue, so a slow subscriber never blocks
the publisher or other subscribers. When the queue is full the subscription's
:class:`Overflow` policy applies:

* ``DROP_OLDEST`` (default): the oldest queued event is dropped and
  :attr:`Subscription.dropped` counts it; the subscriber keeps the newest.
* ``DISCONNECT``: the subscription is closed; reading raises
  :class:`SubscriptionOverflow` once the queued events are consumed.

A subscription in a queue group (:attr:`Subscription.group`) shares the
events with the group's other members: each event goes to one of them.
"""

from __future__ import annotations

import asyncio
import enum
from collections import deque
from collections.abc import Callable
from typing import Any

from .exceptions import SubscriptionClosed, SubscriptionOverflow

__all__ = ["Overflow", "Subscription"]


class Overflow(enum.Enum):
    """What a full subscription queue does with a new event."""

    DROP_OLDEST = "drop_oldest"
    DISCONNECT = "disconnect"


class Subscription:
    """Events matching any of its patterns, in publication order, each once.

    Use it as an async iterator (ends when closed) or call :meth:`get`.
    Closing is idempotent; a closed subscription is removed from its bus.
    """

    def __init__(
        self,
        patterns: tuple[str, ...],
        *,
        maxsize: int,
        overflow: Overflow,
        on_close: Callable[[Subscription], None],
        on_change: Callable[[Subscription, tuple[str, ...]], None] | None = None,
        group: str | None = None,
    ) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be at least 1, got {maxsize}")
        self.patterns = patterns
        self.group = group
        """The queue group it belongs to (``None``: it gets every matching event)."""
        self._on_change = on_change
        self.maxsize = maxsize
        self.overflow = overflow
        self.dropped = 0
        self._queue: deque[Any] = deque()
        self._waiter: asyncio.Future[None] | None = None
        self._closed = False
        self._overflowed = False
        self._on_close = on_close

    @property
    def pattern(self) -> str:
        """The patterns, comma-separated (for messages)."""
        return ",".join(self.patterns)

    def set_patterns(self, patterns: tuple[str, ...]) -> None:
        """Replace the patterns; queued events stay, later ones follow the new patterns."""
        if self._on_change is None:
            raise TypeError("this subscription's patterns are fixed")
        self._on_change(self, patterns)

    @property
    def closed(self) -> bool:
        """Whether no more events will be delivered."""
        return self._closed

    def qsize(self) -> int:
        """Events waiting to be read."""
        return len(self._queue)

    def deliver(self, event: Any) -> None:
        """Queue ``event`` (called by the bus; never blocks)."""
        if self._closed:
            return
        if len(self._queue) >= self.maxsize:
            if self.overflow is Overflow.DISCONNECT:
                self._overflowed = True
                self.close()
                return
            self._queue.popleft()
            self.dropped += 1
        self._queue.append(event)
        self._wake()

    def get_nowait(self) -> Any:
        """The next event, or ``None`` if none is queued."""
        if self._queue:
            return self._queue.popleft()
        self._raise_if_closed()
        return None

    async def get(self, timeout: float | None = None) -> Any:
        """The next event; waits at most ``timeout`` seconds (``TimeoutError``)."""
        if self._queue:  # the common case under load: no waiting, no timeout scope
            return self._queue.popleft()
        if timeout is None:
            await self._wait_for_event()
        else:
            async with asyncio.timeout(timeout):
                await self._wait_for_event()
        return self._queue.popleft()

    async def _wait_for_event(self) -> None:
        while not self._queue:
            self._raise_if_closed()
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None

    def close(self) -> None:
        """Stop delivery and leave the bus (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._wake()
        self._on_close(self)

    def _raise_if_closed(self) -> None:
        if self._overflowed:
            raise SubscriptionOverflow(
                f"subscription {self.pattern!r} overflowed its queue of {self.maxsize}",
                pattern=self.pattern,
                maxsize=self.maxsize,
            )
        if self._closed:
            raise SubscriptionClosed(f"subscription {self.pattern!r} is closed", pattern=self.pattern)

    def _wake(self) -> None:
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    def __aiter__(self) -> Subscription:
        return self

    async def __anext__(self) -> Any:
        try:
            return await self.get()
        except SubscriptionOverflow:
            raise
        except SubscriptionClosed:
            raise StopAsyncIteration from None

    async def __aenter__(self) -> Subscription:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        if self.group is not None:
            state += f" group={self.group!r}"
        return f"<Subscription {self.pattern!r} {state} queued={len(self._queue)} dropped={self.dropped}>"
