"""The PostgreSQL store (``TXROBOT_DATABASE_URL=postgresql://...``), for deployments.

asyncpg, a small pool; documents and payloads are ``jsonb``. Durability is
PostgreSQL's ``synchronous_commit`` (``on`` by default: a commit is flushed
to the server's WAL before it returns); one commit per batch (group commit,
:class:`~txrobot.shared.store.Store`), and one statement, hence one round trip,
per commit (:data:`_COMMIT`; it was one per run of same-kind operations, plus
BEGIN, COMMIT and the pool's reset: docs/benchmarks.md, "Durable store").
Migrations take an advisory lock, so two processes starting against one
database migrate it once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from ._gc import paused_gc
from ._json import parse
from ._schema import check_version, pending
from .base import Append, Delete, LoggedEvent, Op, Put, RaiseCounter, Store
from .exceptions import StoreUnavailable

__all__ = ["PostgresStore"]

_MIGRATION_LOCK = 0x7478_726F  # "txro": the advisory lock id held while migrating

# One statement per batch, so a commit is one round trip: the batch collapsed to its net effect
# (the last write of each document, the highest value of each counter, every event), written by
# data-modifying CTEs on disjoint rows. A single statement is atomic without BEGIN/COMMIT.
_COMMIT = """
WITH put AS (
    INSERT INTO documents (collection, key, doc)
    SELECT c, k, d::jsonb FROM unnest($1::text[], $2::text[], $3::text[]) AS p(c, k, d)
    ON CONFLICT (collection, key) DO UPDATE SET doc = excluded.doc
), gone AS (
    DELETE FROM documents USING unnest($4::text[], $5::text[]) AS g(c, k)
    WHERE documents.collection = g.c AND documents.key = g.k
), counted AS (
    INSERT INTO counters (name, value) SELECT * FROM unnest($6::text[], $7::bigint[])
    ON CONFLICT (name) DO UPDATE SET value = greatest(counters.value, excluded.value)
), logged AS (
    INSERT INTO events (id, type, source, at, payload)
    SELECT i, t, s, a, p::jsonb FROM unnest($8::bigint[], $9::text[], $10::text[], $11::float8[], $12::text[])
        AS e(i, t, s, a, p)
)
SELECT 1
"""


def _columns(batch: Sequence[Op]) -> tuple[list, ...]:
    """The batch's net effect as the twelve arrays of :data:`_COMMIT`, applied in submission order."""
    docs: dict[tuple[str, str], str | None] = {}  # None: deleted
    counters: dict[str, int] = {}
    events: list[Append] = []
    for op in batch:
        if isinstance(op, Put):
            docs[(op.collection, op.key)] = op.text
        elif isinstance(op, Delete):
            docs[(op.collection, op.key)] = None
        elif isinstance(op, RaiseCounter):
            counters[op.name] = max(op.value, counters.get(op.name, op.value))
        else:
            events.append(op)
    puts = [(c, k, text) for (c, k), text in docs.items() if text is not None]
    gone = [(c, k) for (c, k), text in docs.items() if text is None]
    return (
        [c for c, _, _ in puts],
        [k for _, k, _ in puts],
        [t for _, _, t in puts],
        [c for c, _ in gone],
        [k for _, k in gone],
        list(counters),
        list(counters.values()),
        [a.event.id for a in events],
        [a.event.type for a in events],
        [a.event.source for a in events],
        [a.event.timestamp for a in events],
        [a.text for a in events],
    )


class PostgresStore(Store):
    """Documents, counters and the event log in a PostgreSQL database."""

    kind = "postgres"

    def __init__(self, url: str, *, migrate_to: int | None = None, pool_size: int = 4) -> None:
        super().__init__()
        if not url.startswith(("postgresql://", "postgres://")):
            raise ValueError(f"a PostgreSQL URL starts with postgresql://, got {redact(url)!r}")
        self.url = url
        self._migrate_to = migrate_to
        self._pool_size = pool_size
        self._pool: Any = None

    @property
    def location(self) -> str:
        return redact(self.url)

    async def _connect(self) -> None:
        import asyncpg  # only deployments with a database need it

        try:
            self._pool = await asyncpg.create_pool(
                self.url,
                min_size=1,
                max_size=self._pool_size,
                init=_codecs,
                reset=_keep_session,
                command_timeout=30,
            )
        except (OSError, asyncpg.PostgresError) as exc:
            raise StoreUnavailable(
                f"cannot reach PostgreSQL at {self.location}: {exc}", url=self.location
            ) from exc
        try:
            async with self._pool.acquire() as conn:
                await self._migrate(conn)
        except BaseException:
            await self._pool.close()
            self._pool = None
            raise

    async def _migrate(self, conn: Any) -> None:
        await conn.execute("SELECT pg_advisory_lock($1)", _MIGRATION_LOCK)
        try:
            found = await _version(conn)
            check_version(found, self.location)
            for migration in pending(found, self._migrate_to or 10**9):
                async with conn.transaction():
                    for statement in migration.postgres:
                        await conn.execute(statement)
                    await conn.execute(
                        "INSERT INTO meta (key, value) VALUES ('schema_version', $1) "
                        "ON CONFLICT (key) DO UPDATE SET value = excluded.value",
                        str(migration.version),
                    )
        finally:
            await conn.execute("SELECT pg_advisory_unlock($1)", _MIGRATION_LOCK)

    async def _disconnect(self) -> None:
        if self._pool is not None:
            await self._pool.close()
            self._pool = None

    async def _commit(self, batch: Sequence[Op]) -> None:
        async with self._acquire() as conn:
            await conn.execute(_COMMIT, *_columns(batch))

    async def load(self, collection: str) -> dict[str, dict[str, Any]]:
        with paused_gc():  # a restart's thousands of documents, all kept, decoded as they arrive
            rows = await self._fetch("SELECT key, doc FROM documents WHERE collection = $1", collection)
            return {row["key"]: row["doc"] for row in rows}

    async def counter(self, name: str) -> int:
        rows = await self._fetch("SELECT value FROM counters WHERE name = $1", name)
        return int(rows[0]["value"]) if rows else 0

    async def events_after(self, after: int, limit: int) -> list[LoggedEvent]:
        rows = await self._fetch(
            "SELECT id, type, payload, source, at FROM events WHERE id > $1 ORDER BY id LIMIT $2",
            after,
            max(0, limit),
        )
        return [LoggedEvent(r["id"], r["type"], r["payload"], r["source"], r["at"]) for r in rows]

    async def event_bounds(self) -> tuple[int, int]:
        rows = await self._fetch("SELECT coalesce(min(id), 0) AS lo, coalesce(max(id), 0) AS hi FROM events")
        return int(rows[0]["lo"]), int(rows[0]["hi"])

    async def trim_events(self, *, keep: int, older_than: float = -math.inf) -> int:
        floor = -1e308 if older_than == -math.inf else older_than
        async with self._acquire() as conn, conn.transaction():
            cutoff = await conn.fetchval(
                "SELECT id FROM events ORDER BY id DESC LIMIT 1 OFFSET $1", max(0, keep)
            )
            top = await conn.fetchval(
                "SELECT coalesce(max(id), 0) FROM events WHERE id <= $1 OR at < $2", cutoff or 0, floor
            )
            if top:
                await conn.execute("DELETE FROM events WHERE id <= $1 OR at < $2", cutoff or 0, floor)
        return int(top)

    async def schema_version(self) -> int:
        async with self._acquire() as conn:
            return await _version(conn)

    # -- plumbing -------------------------------------------------------------------

    def _acquire(self) -> Any:
        if self._pool is None:
            raise StoreUnavailable(f"the PostgreSQL store {self.location} is not open", url=self.location)
        return self._pool.acquire()

    async def _fetch(self, sql: str, *args: Any) -> list[Any]:
        import asyncpg

        try:
            async with self._acquire() as conn:
                return await conn.fetch(sql, *args)
        except (OSError, asyncpg.PostgresError) as exc:
            raise StoreUnavailable(f"PostgreSQL {self.location}: {exc}", url=self.location) from exc


async def _codecs(conn: Any) -> None:
    # Documents go in as the JSON text the store made at submission, and come back parsed (by
    # pydantic-core's parser: about twice as fast as json.loads on a restart's thousands of documents).
    await conn.set_type_codec("jsonb", encoder=lambda text: text, decoder=parse, schema="pg_catalog")


async def _keep_session(conn: Any) -> None:
    """Return a connection to the pool as it is: the store leaves no session state behind (the
    migration lock is released explicitly), and asyncpg's default reset costs a round trip per commit.
    An open transaction is still rolled back by asyncpg before this runs."""


async def _version(conn: Any) -> int:
    exists = await conn.fetchval("SELECT to_regclass('meta') IS NOT NULL")
    if not exists:
        return 0
    value = await conn.fetchval("SELECT value FROM meta WHERE key = 'schema_version'")
    return int(value) if value is not None else 0


def redact(url: str) -> str:
    """``url`` without its password."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    netloc = parts.netloc.replace(f":{parts.password}@", ":***@", 1)
    return urlunsplit(parts._replace(netloc=netloc))
