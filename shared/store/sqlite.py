"""The SQLite store: one file in the state directory, the embedded default.

The database runs in WAL mode on one connection owned by one thread (every
call goes through it, so reads see every commit before them). Durability:
``synchronous=FULL`` by default, so a committed batch survives a power cut,
not only a crash of the process; ``synchronous="normal"`` keeps commits
through a crash of the process (SIGKILL) but may lose the last ones on a
power cut, and is faster where fsync is slow. One fsync per batch, not per
operation (group commit, :class:`~txrobot.shared.store.Store`).
"""

from __future__ import annotations

import asyncio
import math
import sqlite3
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

from ._gc import paused_gc
from ._json import parse
from ._schema import check_version, pending
from .base import Append, Delete, LoggedEvent, Op, Put, RaiseCounter, Store
from .exceptions import StoreUnavailable

__all__ = ["SqliteStore"]

T = TypeVar("T")
_SYNC = {"full": "FULL", "normal": "NORMAL"}


class SqliteStore(Store):
    """Documents, counters and the event log in one SQLite file."""

    kind = "sqlite"

    def __init__(self, path: str | Path, *, synchronous: str = "full", migrate_to: int | None = None) -> None:
        """``migrate_to`` stops the migrations at that version (tests of the upgrade path)."""
        super().__init__()
        if synchronous not in _SYNC:
            raise ValueError(f"synchronous must be one of {sorted(_SYNC)}, got {synchronous!r}")
        self.path = Path(path)
        self._synchronous = _SYNC[synchronous]
        self._migrate_to = migrate_to
        self._db: sqlite3.Connection | None = None
        self._thread: ThreadPoolExecutor | None = None

    @property
    def location(self) -> str:
        return str(self.path)

    async def _connect(self) -> None:
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="txrobot-sqlite")
        try:
            await self._run(self._open_db)
        except BaseException:
            self._thread.shutdown(wait=False)
            self._thread = None
            raise

    def _open_db(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        except sqlite3.Error as exc:
            raise StoreUnavailable(
                f"cannot open the SQLite store {self.path}: {exc}", path=str(self.path)
            ) from exc
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute(f"PRAGMA synchronous={self._synchronous}")
            db.execute("PRAGMA busy_timeout=5000")
            self._migrate(db)
        except BaseException:
            db.close()
            raise
        self._db = db

    def _migrate(self, db: sqlite3.Connection) -> None:
        found = _version(db)
        check_version(found, str(self.path))
        for migration in pending(found, self._migrate_to or 10**9):
            db.execute("BEGIN IMMEDIATE")
            try:
                for statement in migration.sqlite:
                    db.execute(statement)
                db.execute(
                    "INSERT INTO meta (key, value) VALUES ('schema_version', ?) "
                    "ON CONFLICT (key) DO UPDATE SET value = excluded.value",
                    (str(migration.version),),
                )
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise

    async def _disconnect(self) -> None:
        if self._db is not None:
            await self._run(self._db.close)
            self._db = None
        if self._thread is not None:
            self._thread.shutdown(wait=True)
            self._thread = None

    async def _commit(self, batch: Sequence[Op]) -> None:
        await self._run(self._apply, batch)

    def _apply(self, batch: Sequence[Op]) -> None:
        db = self._conn()
        db.execute("BEGIN IMMEDIATE")
        try:
            for op in batch:
                if isinstance(op, Put):
                    db.execute(
                        "INSERT INTO documents (collection, key, doc) VALUES (?, ?, ?) "
                        "ON CONFLICT (collection, key) DO UPDATE SET doc = excluded.doc",
                        (op.collection, op.key, op.text),
                    )
                elif isinstance(op, Delete):
                    db.execute(
                        "DELETE FROM documents WHERE collection = ? AND key = ?", (op.collection, op.key)
                    )
                elif isinstance(op, RaiseCounter):
                    db.execute(
                        "INSERT INTO counters (name, value) VALUES (?, ?) ON CONFLICT (name) "
                        "DO UPDATE SET value = max(value, excluded.value)",
                        (op.name, op.value),
                    )
                elif isinstance(op, Append):
                    e = op.event
                    db.execute(
                        "INSERT INTO events (id, type, source, at, payload) VALUES (?, ?, ?, ?, ?)",
                        (e.id, e.type, e.source, e.timestamp, op.text),
                    )
            db.execute("COMMIT")
        except BaseException:
            db.execute("ROLLBACK")
            raise

    async def load(self, collection: str) -> dict[str, dict[str, Any]]:
        rows = await self._query("SELECT key, doc FROM documents WHERE collection = ?", (collection,))
        with paused_gc():  # a restart's thousands of documents, all kept
            return {key: parse(doc) for key, doc in rows}

    async def counter(self, name: str) -> int:
        rows = await self._query("SELECT value FROM counters WHERE name = ?", (name,))
        return int(rows[0][0]) if rows else 0

    async def events_after(self, after: int, limit: int) -> list[LoggedEvent]:
        rows = await self._query(
            "SELECT id, type, payload, source, at FROM events WHERE id > ? ORDER BY id LIMIT ?",
            (after, max(0, limit)),
        )
        return [LoggedEvent(i, t, parse(p), s, a) for i, t, p, s, a in rows]

    async def event_bounds(self) -> tuple[int, int]:
        rows = await self._query("SELECT coalesce(min(id), 0), coalesce(max(id), 0) FROM events", ())
        return int(rows[0][0]), int(rows[0][1])

    async def trim_events(self, *, keep: int, older_than: float = -math.inf) -> int:
        return await self._run(self._trim, max(0, keep), older_than)

    def _trim(self, keep: int, older_than: float) -> int:
        db = self._conn()
        row = db.execute("SELECT id FROM events ORDER BY id DESC LIMIT 1 OFFSET ?", (keep,)).fetchone()
        cutoff = row[0] if row else 0
        floor = -1e308 if older_than == -math.inf else older_than
        (top,) = db.execute(
            "SELECT coalesce(max(id), 0) FROM events WHERE id <= ? OR at < ?", (cutoff, floor)
        ).fetchone()
        if top:
            db.execute("BEGIN IMMEDIATE")
            db.execute("DELETE FROM events WHERE id <= ? OR at < ?", (cutoff, floor))
            db.execute("COMMIT")
        return int(top)

    async def schema_version(self) -> int:
        return await self._run(lambda: _version(self._conn()))

    # -- plumbing -------------------------------------------------------------------

    def _conn(self) -> sqlite3.Connection:
        if self._db is None:
            raise StoreUnavailable(f"the SQLite store {self.path} is not open", path=str(self.path))
        return self._db

    async def _query(self, sql: str, args: tuple) -> list[tuple]:
        return await self._run(lambda: self._conn().execute(sql, args).fetchall())

    async def _run(self, fn: Callable[..., T], *args: Any) -> T:
        if self._thread is None:
            raise StoreUnavailable(f"the SQLite store {self.path} is not open", path=str(self.path))
        try:
            return await asyncio.get_running_loop().run_in_executor(self._thread, fn, *args)
        except sqlite3.Error as exc:
            raise StoreUnavailable(f"SQLite store {self.path}: {exc}", path=str(self.path)) from exc


def _version(db: sqlite3.Connection) -> int:
    has_meta = db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'meta'").fetchone()
    if not has_meta:
        return 0
    row = db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    return int(row[0]) if row else 0
