"""The store's versioned schema: one list of migrations that both SQL backends apply.

Each migration moves the schema from version ``n - 1`` to ``n`` and runs in
its own transaction together with the version bump, so a crash mid-way
leaves the previous version intact. The version lives in the ``meta`` table
(``schema_version``); a store at a version above :data:`SCHEMA_VERSION` was
written by newer code and is refused (:class:`SchemaTooNew`), never
downgraded.
"""

from __future__ import annotations

from dataclasses import dataclass

from .exceptions import SchemaTooNew

__all__ = ["MIGRATIONS", "SCHEMA_VERSION", "Migration", "check_version"]


@dataclass(frozen=True)
class Migration:
    version: int
    what: str
    sqlite: tuple[str, ...]
    postgres: tuple[str, ...]


MIGRATIONS: tuple[Migration, ...] = (
    Migration(
        1,
        "documents, counters, the event log",
        sqlite=(
            "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
            "CREATE TABLE documents (collection TEXT NOT NULL, key TEXT NOT NULL, doc TEXT NOT NULL,"
            " PRIMARY KEY (collection, key)) WITHOUT ROWID",
            "CREATE TABLE counters (name TEXT PRIMARY KEY, value INTEGER NOT NULL) WITHOUT ROWID",
            "CREATE TABLE events (id INTEGER PRIMARY KEY, type TEXT NOT NULL, source TEXT NOT NULL,"
            " at REAL NOT NULL, payload TEXT NOT NULL)",
        ),
        postgres=(
            "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
            "CREATE TABLE documents (collection TEXT NOT NULL, key TEXT NOT NULL, doc JSONB NOT NULL,"
            " PRIMARY KEY (collection, key))",
            "CREATE TABLE counters (name TEXT PRIMARY KEY, value BIGINT NOT NULL)",
            "CREATE TABLE events (id BIGINT PRIMARY KEY, type TEXT NOT NULL, source TEXT NOT NULL,"
            " at DOUBLE PRECISION NOT NULL, payload JSONB NOT NULL)",
        ),
    ),
    Migration(
        2,
        "an index for the event log's age-based retention",
        sqlite=("CREATE INDEX events_at ON events (at)",),
        postgres=("CREATE INDEX events_at ON events (at)",),
    ),
)

#: The schema version this code writes.
SCHEMA_VERSION = MIGRATIONS[-1].version


def check_version(found: int, where: str) -> None:
    """Refuse a store written by newer code."""
    if found > SCHEMA_VERSION:
        raise SchemaTooNew(
            f"the store at {where} has schema version {found}, newer than this txrobot's "
            f"{SCHEMA_VERSION}: upgrade txrobot (or point it at another store); it is never downgraded",
            found=found,
            supported=SCHEMA_VERSION,
        )


def pending(found: int, upto: int = SCHEMA_VERSION) -> list[Migration]:
    """The migrations that bring version ``found`` to ``upto``."""
    return [m for m in MIGRATIONS if found < m.version <= upto]
