"""The leader lease: one holder at a time of a named lease, with a term that rises at every change.

A holder :meth:`~LeaderLease.acquire`\\ s the lease (returns the *term*), renews it every
``period / 3`` (:meth:`~LeaderLease.keep`), and counts as leader only until ``period`` after it
*sent* its last successful renewal (less a margin), so it stops leading on its own before any
standby can take over. A standby takes over once the lease went unrenewed for ``period``: at most
about ``period`` plus one poll after the leader's last renewal, within two periods. Terms come from
the backend (the NATS KV revision, a counter in PostgreSQL) and rise across fail-overs, so
whatever a leader does can carry its term as a fencing token.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from abc import ABC, abstractmethod

from txrobot.shared.clock import Clock, MonotonicClock

from .exceptions import LeadershipError, LeaseLost

__all__ = ["LeaderLease"]

log = logging.getLogger(__name__)

#: Part of the period a leader gives up early: clocks of two hosts run at slightly different rates.
SAFETY = 0.1


class LeaderLease(ABC):
    """One contender for the lease ``name``; ``holder`` names this contender (unique per process)."""

    def __init__(self, name: str, holder: str, *, period: float, clock: Clock | None = None) -> None:
        if not period > 0:
            raise ValueError(f"the lease period must be positive, got {period}")
        self.name = name
        self.holder = holder
        self.period = float(period)
        self.clock = clock or MonotonicClock()
        self.lost = asyncio.Event()
        """Set when a term of this contender ends without :meth:`release` (taken over, expired)."""
        self._term: int | None = None
        self._valid_until = 0.0

    # -- what a backend implements --------------------------------------------------

    @abstractmethod
    async def _try_acquire(self) -> int | None:
        """One attempt to take the lease: the new term, or ``None`` while another holds it."""

    @abstractmethod
    async def _try_renew(self, term: int) -> bool:
        """Renew the lease of ``term``; ``False`` if it is no longer this contender's."""

    @abstractmethod
    async def _give_up(self, term: int) -> None:
        """Let the lease of ``term`` go at once (a standby need not wait for it to expire)."""

    async def close(self) -> None:
        """Release the lease if held and let go of the backend's connection."""
        await self.release()

    # -- the lease ------------------------------------------------------------------

    def current_term(self) -> int | None:
        """The term this contender leads in, or ``None``."""
        return self._term if self.is_leader() else None

    def is_leader(self) -> bool:
        """Whether this contender holds the lease now (cheap: a clock read)."""
        return self._term is not None and self.clock.now() < self._valid_until

    async def try_acquire(self) -> int | None:
        """One attempt: the term if this contender leads now, else ``None``."""
        if self.is_leader():
            return self._term
        sent = self.clock.now()
        term = await self._try_acquire()
        if term is not None:
            self._lead(term, sent)
        return term

    async def acquire(self, *, timeout: float | None = None) -> int:
        """Wait until this contender leads (polling every ``period / 10``); returns the term.

        An attempt that fails on the connection is retried (a campaign outlives a slow or restarting
        server); a :class:`LeadershipError` (a lease set up differently) is raised.
        """
        async with asyncio.timeout(timeout):
            while True:
                try:
                    term = await self.try_acquire()
                except LeadershipError:
                    raise
                except Exception as exc:
                    log.warning("taking the lease %r: %r", self.name, exc)
                    term = None
                if term is not None:
                    return term
                await self.clock.sleep(self.period / 10)

    async def renew(self) -> None:
        """Renew the lease once; :class:`LeaseLost` (and :attr:`lost` set) if it was lost."""
        term = self._term
        if term is None:
            raise LeaseLost(f"{self.holder!r} holds no lease of {self.name!r}", name=self.name)
        sent = self.clock.now()
        if sent >= self._valid_until:
            self._end(f"the lease of term {term} expired before it was renewed")
        renewed = await self._try_renew(term)
        if not renewed:
            self._end(f"the lease of term {term} was taken over")
        if self._term == term:
            self._valid_until = sent + self.period * (1.0 - SAFETY)

    async def keep(self) -> None:
        """Renew every ``period / 3`` while leading; returns once the lease is lost (or released).

        A renewal that fails on the connection is retried until the term's validity runs out.
        """
        while self._term is not None:
            await self.clock.sleep(self.period / 3)
            if self._term is None:
                return
            try:
                await self.renew()
            except LeaseLost:
                return
            except Exception as exc:  # the backend is unreachable: retry while the term is valid
                log.warning("renewing the lease %r: %r", self.name, exc)
                if not self.is_leader():
                    with contextlib.suppress(LeaseLost):
                        self._end(f"the lease could not be renewed: {exc!r}")
                    return

    async def release(self) -> None:
        """End this contender's term now (idempotent); :attr:`lost` stays clear."""
        term, self._term = self._term, None
        if term is not None:
            with contextlib.suppress(Exception):  # unreachable: the lease expires by itself
                await self._give_up(term)

    # -- internals ------------------------------------------------------------------

    def _lead(self, term: int, sent: float) -> None:
        self._term = term
        self._valid_until = sent + self.period * (1.0 - SAFETY)
        self.lost.clear()

    def _end(self, reason: str) -> None:
        term, self._term = self._term, None
        self.lost.set()
        raise LeaseLost(f"{self.holder!r} lost the lease {self.name!r}: {reason}", name=self.name, term=term)
