"""The durable store: documents, counters and the append-only event log behind one small interface.

Backends: :class:`MemoryStore` (tests), :class:`SqliteStore` (the embedded
default, a file in the state directory) and :class:`PostgresStore`
(deployments, ``TXROBOT_DATABASE_URL``), chosen by :func:`make_store`.
"""

from txrobot.shared._lazy import lazy_exports

from ._schema import SCHEMA_VERSION
from .base import LoggedEvent, Store
from .exceptions import EventsExpired, SchemaTooNew, StoreError, StoreUnavailable, UnknownStore
from .factory import STATE_FILE, STORE_KINDS, make_store, store_url

__all__ = [
    "SCHEMA_VERSION",
    "STATE_FILE",
    "STORE_KINDS",
    "EventsExpired",
    "LoggedEvent",
    "MemoryStore",
    "PostgresStore",
    "SchemaTooNew",
    "SqliteStore",
    "Store",
    "StoreError",
    "StoreUnavailable",
    "UnknownStore",
    "make_store",
    "store_url",
]

lazy_exports(
    __name__, {".memory": ["MemoryStore"], ".sqlite": ["SqliteStore"], ".postgres": ["PostgresStore"]}
)
