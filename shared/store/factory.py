"""Choosing a store by URL: ``memory:``, ``sqlite:///PATH`` (``sqlite:////abs/path`` for an absolute
path) or ``postgresql://...``."""

from __future__ import annotations

import os
from pathlib import Path

from .base import Store
from .exceptions import UnknownStore

__all__ = ["DEFAULT_STATE_DIR", "STORE_KINDS", "environment_url", "make_store", "store_url"]

STORE_KINDS = ("memory", "sqlite", "postgresql")

#: The SQLite file's name inside the state directory.
STATE_FILE = "txrobot.db"

#: The state directory when ``TXROBOT_STATE_DIR`` is not set (``txrobot up``'s default as well).
DEFAULT_STATE_DIR = ".state"


def store_url(database_url: str | None, state_dir: Path | None) -> str:
    """The store a process uses: ``database_url`` if given, else the SQLite file in ``state_dir``,
    else memory."""
    if database_url:
        return database_url
    if state_dir is not None:
        return f"sqlite:///{(Path(state_dir) / STATE_FILE).resolve()}"
    return "memory:"


def environment_url(state_dir: Path | None = None) -> str:
    """The store ``txrobot up`` would use here: ``TXROBOT_DATABASE_URL`` if set, else the SQLite file in
    ``state_dir`` (default: ``TXROBOT_STATE_DIR``, else :data:`DEFAULT_STATE_DIR`)."""
    if state_dir is None:
        state_dir = Path(os.environ.get("TXROBOT_STATE_DIR", DEFAULT_STATE_DIR))
    return store_url(os.environ.get("TXROBOT_DATABASE_URL") or None, state_dir)


def make_store(url: str, *, synchronous: str = "full") -> Store:
    """The store ``url`` names; an unknown kind is :class:`UnknownStore` naming the known ones.

    ``synchronous`` is SQLite's fsync level (``full`` or ``normal``); PostgreSQL follows the server's
    ``synchronous_commit``.
    """
    if url in ("memory:", "memory://"):
        from .memory import MemoryStore

        return MemoryStore()
    if url.startswith("sqlite:///"):
        from .sqlite import SqliteStore

        return SqliteStore(url.removeprefix("sqlite:///"), synchronous=synchronous)
    if url.startswith(("postgresql://", "postgres://")):
        from .postgres import PostgresStore

        return PostgresStore(url)
    scheme = url.split(":", 1)[0] if ":" in url else url
    raise UnknownStore(
        f"unknown store {scheme!r}: use memory:, sqlite:///PATH or postgresql://USER@HOST/DB",
        url=scheme,
        known=STORE_KINDS,
    )
