"""Errors of the durable store.

Hierarchy::

    StoreError                  (TxrobotError) anything the store could not do
    ├── StoreUnavailable        the database cannot be reached or a commit failed
    ├── SchemaTooNew            the store was written by a newer txrobot: refuse to start
    ├── UnknownStore            a store URL of no known kind
    ├── EventsExpired           events asked for are older than the log's retention
    ├── BackupFailed            a backup or a restore could not be made (nothing was replaced)
    └── StoreInUse              a restore was refused: a process has the store open
"""

from __future__ import annotations

from txrobot.shared.exceptions import TxrobotError

__all__ = [
    "BackupFailed",
    "EventsExpired",
    "SchemaTooNew",
    "StoreError",
    "StoreInUse",
    "StoreUnavailable",
    "UnknownStore",
]


class StoreError(TxrobotError):
    """Base of every store error; keyword arguments are kept as attributes."""


class StoreUnavailable(StoreError):
    """The database cannot be reached, or a commit failed (nothing submitted since was acknowledged)."""


class SchemaTooNew(StoreError):
    """The store's schema version is newer than this code knows: upgrade txrobot, or use another store."""


class UnknownStore(StoreError, ValueError):
    """A store URL of no known kind."""


class EventsExpired(StoreError):
    """Events after the requested id were dropped by retention."""


class BackupFailed(StoreError):
    """A backup or a restore could not be made (a missing tool, a file that is no txrobot store);
    nothing was replaced."""


class StoreInUse(StoreError):
    """A restore was refused because a process (a running txrobot) has the store open."""
