"""The leader lease as a PostgreSQL advisory lock on a connection of its own.

The leader holds ``pg_try_advisory_lock`` on a dedicated session; the server releases it when that
session ends, and the session is set to end after ``period`` without a query
(``idle_session_timeout``), so a hung or cut-off leader loses it like a dead one. The term is a
counter in the table ``leader_terms`` of the same database (the store's), raised by every take-over;
renewing is a query on the session that also checks the counter still holds this contender's term.
"""

from __future__ import annotations

import contextlib
from typing import Any

import asyncpg

from txrobot.shared.clock import Clock

from .base import LeaderLease
from .exceptions import LeadershipError

__all__ = ["PostgresLease"]

#: The first key of the two-key advisory lock: txrobot's leader locks apart from anyone else's.
_LOCK_SPACE = 0x7478_726F  # "txro"

_SCHEMA = "CREATE TABLE IF NOT EXISTS leader_terms (name text PRIMARY KEY, term bigint NOT NULL)"
_NEXT_TERM = """
    INSERT INTO leader_terms (name, term) VALUES ($1, 1)
    ON CONFLICT (name) DO UPDATE SET term = leader_terms.term + 1 RETURNING term
"""


class PostgresLease(LeaderLease):
    """A contender for the lease ``name`` on ``connection`` (its own session); see :meth:`connect`."""

    def __init__(
        self,
        connection: asyncpg.Connection,
        name: str,
        holder: str,
        *,
        period: float,
        clock: Clock | None = None,
        url: str | None = None,
    ) -> None:
        """``url``: where to open a new session once this one ended (none: stay without)."""
        super().__init__(name, holder, period=period, clock=clock)
        self._conn = connection
        self._url = url
        self._locked = False  # advisory locks nest: take it once per session, release it once

    @classmethod
    async def connect(
        cls, url: str, name: str, holder: str, *, period: float, **kwargs: Any
    ) -> PostgresLease:
        """A contender on a new session to ``url`` (closed by :meth:`close`)."""
        return cls(await _session(url, name, period), name, holder, period=period, url=url, **kwargs)

    async def close(self) -> None:
        await super().close()
        with contextlib.suppress(Exception):
            await self._conn.close()

    async def _try_acquire(self) -> int | None:
        if self._conn.is_closed() and self._url is not None:  # the server ended it: a new session
            self._conn = await _session(self._url, self.name, self.period)
            self._locked = False
        if not self._locked:
            sql = "SELECT pg_try_advisory_lock($1, hashtext($2))"
            self._locked = bool(await self._conn.fetchval(sql, _LOCK_SPACE, self.name))
        if not self._locked:
            return None
        return int(await self._conn.fetchval(_NEXT_TERM, self.name))

    async def _try_renew(self, term: int) -> bool:
        current = await self._conn.fetchval("SELECT term FROM leader_terms WHERE name = $1", self.name)
        return current == term  # the session (and so the lock) is alive, and nobody took over

    async def _give_up(self, term: int) -> None:
        self._locked = False
        await self._conn.execute("SELECT pg_advisory_unlock($1, hashtext($2))", _LOCK_SPACE, self.name)


async def _session(url: str, name: str, period: float) -> asyncpg.Connection:
    try:
        connection = await asyncpg.connect(url)
        await connection.execute(_SCHEMA)
        # the server ends a session idle for a period, and with it the lock (a hung leader's too)
        await connection.execute(f"SET idle_session_timeout = {max(1, round(period * 1000))}")
    except (OSError, asyncpg.PostgresError) as exc:
        raise LeadershipError(f"cannot open the leader lease's session: {exc!r}", name=name) from exc
    return connection
