"""Operators' backups of the store named by a URL (``txrobot backup`` / ``txrobot restore``).

SQLite: SQLite's online backup API, a consistent copy while txrobot runs, one self-contained file
(``_sqlite_backup.py``). PostgreSQL: ``pg_dump``'s custom format and ``pg_restore``
(``_pg_backup.py``). A restore is refused while a process has the store open, and for a backup of
a newer schema than this code's (:class:`~txrobot.shared.store.SchemaTooNew`); an older one is
migrated by the next ``txrobot up``, as any store is. Neither ever leaves a half-written file: the
copy is made next to the target and renamed into place.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from pathlib import Path

from . import _pg_backup, _sqlite_backup
from .exceptions import BackupFailed, UnknownStore
from .factory import STORE_KINDS
from .postgres import redact

__all__ = ["BackupReport", "backup", "restore"]


@dataclass(frozen=True)
class BackupReport:
    """What a backup or restore did."""

    store: str
    """The store, as operators see it (a path, or a URL without its password)."""
    path: Path
    """The backup file."""
    schema_version: int
    """The backup's schema version."""
    size: int
    """The backup file's size in bytes."""


async def backup(url: str, target: Path, *, overwrite: bool = False) -> BackupReport:
    """Back up the store ``url`` to the file ``target`` (an existing one is replaced only if
    ``overwrite``)."""
    target = Path(target)
    if target.is_dir():
        raise BackupFailed(f"{target} is a directory: name the backup file", path=str(target))
    if target.exists() and not overwrite:
        raise BackupFailed(
            f"{target} exists: name another file, or replace it with --overwrite", path=str(target)
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    kind, where = _locate(url)
    if kind == "sqlite":
        version = await asyncio.to_thread(_sqlite_backup.backup, Path(where), target)
    else:
        version = await asyncio.to_thread(_pg_backup.backup, where, target)
    return BackupReport(_shown(kind, where), target, version, target.stat().st_size)


async def restore(url: str, source: Path) -> BackupReport:
    """Replace the store ``url`` with the backup ``source`` (refused while the store is in use)."""
    source = Path(source)
    kind, where = _locate(url)
    if kind == "sqlite":
        version = await asyncio.to_thread(_sqlite_backup.restore, Path(where), source)
    else:
        version = await _pg_backup.restore(where, source)
    return BackupReport(_shown(kind, where), source, version, source.stat().st_size)


def _locate(url: str) -> tuple[str, str]:
    """``("sqlite", path)`` or ``("postgres", url)``; the memory store or an unknown kind is an error."""
    if url.startswith("sqlite:///"):
        return "sqlite", url.removeprefix("sqlite:///")
    if url.startswith(("postgresql://", "postgres://")):
        return "postgres", url
    if url in ("memory:", "memory://"):
        raise BackupFailed(
            "the memory store keeps nothing to back up: set TXROBOT_STATE_DIR or TXROBOT_DATABASE_URL "
            "as for txrobot up",
            url=url,
        )
    scheme = url.split(":", 1)[0] if ":" in url else url
    raise UnknownStore(
        f"unknown store {scheme!r}: use sqlite:///PATH or postgresql://USER@HOST/DB",
        url=scheme,
        known=STORE_KINDS,
    )


def _shown(kind: str, where: str) -> str:
    return where if kind == "sqlite" else redact(where)
