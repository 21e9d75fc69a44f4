"""Errors of the durable store.

Hierarchy::

    StoreError                  (TxrobotError) anything the store could not do
    ├── StoreUnavailable        the database cannot be reached or a commit failed
    ├── SchemaTooNew            the store was written by a newer txrobot: refuse to start
    ├── UnknownStore            a store URL of no known kind
    └── EventsExpired           events asked for are older than the log's retention
"""

from __future__ import annotations

from txrobot.shared.exceptions import TxrobotError

__all__ = ["EventsExpired", "SchemaTooNew", "StoreError", "StoreUnavailable", "UnknownStore"]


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
