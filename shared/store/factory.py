"""Choosing a store by URL: ``memory:``, ``sqlite:///PATH`` (``sqlite:////abs/path`` for an absolute
path) or ``postgresql://...``."""

from __future__ import annotations

from pathlib import Path

from .base import Store
from .exceptions import UnknownStore

__all__ = ["STORE_KINDS", "make_store", "store_url"]

STORE_KINDS = ("memory", "sqlite", "postgresql")

#: The SQLite file's name inside the state directory.
STATE_FILE = "txrobot.db"


def store_url(database_url: str | None, state_dir: Path | None) -> str:
    """The store a process uses: ``database_url`` if given, else the SQLite file in ``state_dir``,
    else memory."""
    if database_url:
        return database_url
    if state_dir is not None:
        return f"sqlite:///{(Path(state_dir) / STATE_FILE).resolve()}"
    return "memory:"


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
