"""The durable store: documents, counters and the append-only event log behind one small interface.

Backends: :class:`MemoryStore` (tests), :class:`SqliteStore` (the embedded
default, a file in the state directory) and :class:`PostgresStore`
(deployments, ``TXROBOT_DATABASE_URL``), chosen by :func:`make_store`.
"""

from txrobot.shared._lazy import lazy_exports

from ._gc import FREEZE_FROM, paused_gc
from ._schema import SCHEMA_VERSION
from .base import LoggedEvent, Store
from .exceptions import (
    BackupFailed,
    EventsExpired,
    SchemaTooNew,
    StoreError,
    StoreInUse,
    StoreUnavailable,
    UnknownStore,
)
from .factory import DEFAULT_STATE_DIR, STATE_FILE, STORE_KINDS, environment_url, make_store, store_url

__all__ = [
    "DEFAULT_STATE_DIR",
    "FREEZE_FROM",
    "SCHEMA_VERSION",
    "STATE_FILE",
    "STORE_KINDS",
    "BackupFailed",
    "BackupReport",
    "EventsExpired",
    "LoggedEvent",
    "MemoryStore",
    "PostgresStore",
    "SchemaTooNew",
    "SqliteStore",
    "Store",
    "StoreError",
    "StoreInUse",
    "StoreUnavailable",
    "UnknownStore",
    "backup",
    "environment_url",
    "make_store",
    "paused_gc",
    "restore",
    "store_url",
]

lazy_exports(
    __name__,
    {
        ".memory": ["MemoryStore"],
        ".sqlite": ["SqliteStore"],
        ".postgres": ["PostgresStore"],
        ".backups": ["BackupReport", "backup", "restore"],
    },
)
