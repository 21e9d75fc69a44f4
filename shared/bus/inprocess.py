"""The in-process bus backend: asyncio, no copies, no I/O.

A queue group's members take turns: each event goes to the next of the
group's open subscriptions that match it (round-robin, one turn counter per group).
"""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Mapping, Sequence
from typing import Any

from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.models import Event

from ._topics import is_wildcard, matches, validate_group, validate_pattern, validate_topic
from .base import _OWNER_DEFAULT, DEFAULT_QUEUE_SIZE, Bus
from .exceptions import BusClosed, InvalidTopic
from .subscription import Overflow, Subscription

__all__ = ["InProcessBus"]


class InProcessBus(Bus):
    """Delivers events to subscriptions in the same event loop.

    ``publish`` never waits for a subscriber: each subscription has its own
    bounded queue (see :class:`Subscription` for the overflow policies).
    Subscribers receive events in publication order.
    """

    def __init__(self, clock: Clock | None = None) -> None:
        self._clock = clock or MonotonicClock()
        self._exact: dict[str, set[Subscription]] = {}
        self._wildcard: set[Subscription] = set()
        self._routes: dict[str, tuple[Subscription | _GroupRoute, ...]] = {}
        self._turns: dict[str, itertools.count[int]] = {}
        self._seq = itertools.count(1)
        self._closed = False

    def resume_seq(self, after: int) -> None:
        """Number the next events from ``after + 1`` (the event log resumes the ids of an earlier run)."""
        self._seq = itertools.count(after + 1)

    @property
    def subscription_count(self) -> int:
        """Open subscriptions."""
        exact = {s for subscribers in self._exact.values() for s in subscribers}
        return len(self._wildcard) + len(exact)

    async def publish(
        self,
        topic: str,
        payload: Mapping[str, Any] | None = None,
        *,
        source: str = "",
        reply_to: str = "",
    ) -> Event:
        if self._closed:
            raise BusClosed("the bus is closed", topic=topic)
        if payload is not None and not isinstance(payload, Mapping):
            raise TypeError(f"payload must be a mapping, got {type(payload).__name__}")
        route = self._routes.get(topic)
        if route is None:
            route = self._route(validate_topic(topic))
        event = Event.model_construct(
            type=topic,
            payload=dict(payload) if payload else {},
            source=source,
            seq=next(self._seq),
            timestamp=self._clock.now(),
            reply_to=reply_to,
        )
        for subscription in route:
            subscription.deliver(event)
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
        if self._closed:
            raise BusClosed("the bus is closed", topic=str(pattern))
        patterns = _patterns(pattern)
        subscription = Subscription(
            patterns,
            maxsize=maxsize,
            overflow=overflow,
            on_close=self._remove,
            on_change=self._repattern,
            group=validate_group(group),
        )
        self._index(subscription)
        if owner is _OWNER_DEFAULT:
            owner = _current_task()
        if owner is not None:
            owner.add_done_callback(lambda _task: subscription.close())
        return subscription

    def _index(self, subscription: Subscription) -> None:
        if any(is_wildcard(p) for p in subscription.patterns):
            self._wildcard.add(subscription)
        else:
            for p in subscription.patterns:
                self._exact.setdefault(p, set()).add(subscription)
        self._routes.clear()

    def _repattern(self, subscription: Subscription, patterns: Sequence[str]) -> None:
        checked = _patterns(patterns)
        if subscription.closed:
            return
        self._remove(subscription)
        subscription.patterns = checked
        self._index(subscription)

    async def close(self) -> None:
        self._closed = True
        for subscription in {*self._wildcard, *itertools.chain.from_iterable(self._exact.values())}:
            subscription.close()

    def _route(self, topic: str) -> tuple[Subscription | _GroupRoute, ...]:
        wild = (s for s in self._wildcard if any(matches(p, topic) for p in s.patterns))
        matching = dict.fromkeys([*self._exact.get(topic, ()), *wild])
        groups: dict[str, list[Subscription]] = {}
        for subscription in matching:
            if subscription.group is not None:
                groups.setdefault(subscription.group, []).append(subscription)
        route = (
            *(s for s in matching if s.group is None),
            *(_GroupRoute(tuple(members), self._turn(group)) for group, members in groups.items()),
        )
        if len(self._routes) > 10_000:  # bound the cache against unbounded topic spaces
            self._routes.clear()
        self._routes[topic] = route
        return route

    def _turn(self, group: str) -> itertools.count[int]:
        # kept across route rebuilds, so members joining or leaving do not restart the turns
        turn = self._turns.get(group)
        if turn is None:
            turn = self._turns[group] = itertools.count()
        return turn

    def _remove(self, subscription: Subscription) -> None:
        self._wildcard.discard(subscription)
        for p in subscription.patterns:
            subscribers = self._exact.get(p)
            if subscribers is not None:
                subscribers.discard(subscription)
                if not subscribers:
                    del self._exact[p]
        self._routes.clear()


class _GroupRoute:
    """A queue group's members that match one topic: each event goes to the next in turn."""

    __slots__ = ("members", "turn")

    def __init__(self, members: tuple[Subscription, ...], turn: itertools.count[int]) -> None:
        self.members = members
        self.turn = turn

    def deliver(self, event: Event) -> None:
        self.members[next(self.turn) % len(self.members)].deliver(event)


def _patterns(pattern: str | Sequence[str]) -> tuple[str, ...]:
    patterns = (pattern,) if isinstance(pattern, str) else tuple(pattern)
    if not patterns:
        raise InvalidTopic("a subscription needs at least one pattern", topic="")
    for p in patterns:
        validate_pattern(p)
    return tuple(dict.fromkeys(patterns))


def _current_task() -> asyncio.Task[Any] | None:
    try:
        return asyncio.current_task()
    except RuntimeError:
        return None
