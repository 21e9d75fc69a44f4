"""Clocks: the real monotonic one, and a manual one that tests advance.

Every service takes a :class:`Clock` so that timeouts (heartbeats, task
delays) can be tested without sleeping.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import time
from abc import ABC, abstractmethod

__all__ = ["Clock", "ManualClock", "MonotonicClock"]


class Clock(ABC):
    """Time source and sleeper."""

    @abstractmethod
    def now(self) -> float:
        """Seconds on this clock."""

    @abstractmethod
    async def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of this clock's time."""


class MonotonicClock(Clock):
    """The process' monotonic clock; ``sleep`` is :func:`asyncio.sleep`."""

    def now(self) -> float:
        return time.monotonic()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds))


class ManualClock(Clock):
    """A clock that moves only when :meth:`advance` is called.

    Sleepers wake in deadline order as time passes them; ``advance`` yields
    to the event loop after each wake-up so that woken tasks run before time
    moves on.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)
        self._sleepers: list[tuple[float, int, asyncio.Future[None]]] = []
        self._counter = itertools.count()

    def now(self) -> float:
        return self._now

    async def sleep(self, seconds: float) -> None:
        if seconds <= 0:
            await asyncio.sleep(0)
            return
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._sleepers, (self._now + seconds, next(self._counter), future))
        await future

    @property
    def pending(self) -> int:
        """Number of tasks sleeping on this clock."""
        return sum(1 for *_, f in self._sleepers if not f.done())

    async def advance(self, seconds: float, *, settle: int = 5) -> None:
        """Move time forward by ``seconds``, waking sleepers on the way."""
        if seconds < 0:
            raise ValueError(f"cannot move a clock backwards (seconds={seconds})")
        target = self._now + seconds
        while self._sleepers and self._sleepers[0][0] <= target:
            deadline, _, future = heapq.heappop(self._sleepers)
            self._now = max(self._now, deadline)
            if not future.done():
                future.set_result(None)
            await _settle(settle)
        self._now = target
        await _settle(settle)

    async def stall(self, seconds: float, *, settle: int = 5) -> None:
        """Move time forward by ``seconds`` as a stalled process sees it: the sleepers whose
        deadlines passed meanwhile wake only afterwards, all at once and late."""
        if seconds < 0:
            raise ValueError(f"cannot move a clock backwards (seconds={seconds})")
        self._now += seconds
        await self.advance(0.0, settle=settle)


async def _settle(rounds: int) -> None:
    for _ in range(rounds):
        await asyncio.sleep(0)
