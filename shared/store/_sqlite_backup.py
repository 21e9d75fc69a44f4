"""Backing up and restoring the SQLite store with SQLite's online backup API.

A backup reads the live file in one read transaction (``sqlite3.Connection.backup`` in one step),
so it is a consistent snapshot while txrobot keeps writing (WAL: the writer is not blocked). The
copy is written next to the target and renamed into place once checked, as a self-contained file
(rollback journal, no ``-wal``), so it can be copied around as it is.

A restore first takes the store's file in SQLite's exclusive locking mode: any other connection
(a running txrobot holds one for as long as it runs) makes that fail, and the restore is refused.
It keeps the lock while it copies the backup in, so nothing can open the store half restored.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from ._schema import check_version
from .exceptions import BackupFailed, StoreInUse, StoreUnavailable
from .sqlite import _version

__all__ = ["backup", "restore"]


def backup(db_path: Path, target: Path) -> int:
    """Copy the store at ``db_path`` to ``target``; its schema version."""
    if not db_path.is_file():
        raise BackupFailed(f"there is no SQLite store at {db_path}", path=str(db_path))
    partial = target.with_name(target.name + ".partial")
    partial.unlink(missing_ok=True)
    try:
        source = sqlite3.connect(db_path, timeout=5)
        try:
            version = _version(source)
            if version == 0:
                raise BackupFailed(f"{db_path} is not a txrobot store (no schema version)", path=str(db_path))
            copy = sqlite3.connect(partial)
            try:
                source.backup(copy)  # one step: one read transaction, a consistent snapshot
                copy.execute("PRAGMA journal_mode=DELETE")  # one self-contained file
                _check(copy, partial)
            finally:
                copy.close()
        finally:
            source.close()
        os.replace(partial, target)
    except sqlite3.Error as exc:
        raise BackupFailed(f"cannot back up {db_path} to {target}: {exc}", path=str(db_path)) from exc
    finally:
        partial.unlink(missing_ok=True)
    return version


def restore(db_path: Path, source: Path) -> int:
    """Replace the store at ``db_path`` with the backup ``source``; the backup's schema version."""
    version = inspect(source)
    db_path.parent.mkdir(parents=True, exist_ok=True)
    try:
        store = sqlite3.connect(db_path, isolation_level=None, timeout=0)
    except sqlite3.Error as exc:
        raise StoreUnavailable(f"cannot open {db_path}: {exc}", path=str(db_path)) from exc
    try:
        _take(store, db_path)
        backup_db = sqlite3.connect(f"file:{source}?mode=ro", uri=True)
        try:
            backup_db.backup(store)
        finally:
            backup_db.close()
        _check(store, db_path)
    except sqlite3.Error as exc:
        raise BackupFailed(f"cannot restore {source} into {db_path}: {exc}", path=str(db_path)) from exc
    finally:
        store.close()
    return version


def inspect(source: Path) -> int:
    """The schema version of the backup ``source``, refused if it is none or newer than this code."""
    if not source.is_file():
        raise BackupFailed(f"there is no backup at {source}", path=str(source))
    try:
        db = sqlite3.connect(f"file:{source}?mode=ro", uri=True)
        try:
            version = _version(db)
            _check(db, source)
        finally:
            db.close()
    except sqlite3.Error as exc:  # e.g. "file is not a database"
        raise BackupFailed(f"{source} is not a SQLite backup: {exc}", path=str(source)) from exc
    if version == 0:
        raise BackupFailed(f"{source} is not a txrobot store backup (no schema version)", path=str(source))
    check_version(version, str(source))
    return version


def _take(store: sqlite3.Connection, db_path: Path) -> None:
    """Hold ``db_path`` exclusively, or refuse: another connection has it open."""
    try:
        store.execute("PRAGMA locking_mode=EXCLUSIVE")
        store.execute("BEGIN EXCLUSIVE")
        store.execute("SELECT count(*) FROM sqlite_master").fetchone()
        store.execute("COMMIT")  # the exclusive locking mode keeps the lock until the connection closes
    except sqlite3.OperationalError as exc:
        raise StoreInUse(
            f"{db_path} is in use (a running txrobot?): stop it before restoring ({exc})", path=str(db_path)
        ) from exc


def _check(db: sqlite3.Connection, where: Path) -> None:
    (result,) = db.execute("PRAGMA quick_check").fetchone()
    if result != "ok":
        raise BackupFailed(f"{where} fails SQLite's integrity check: {result}", path=str(where))
