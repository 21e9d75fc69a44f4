"""The store interface every backend implements, and the group commit they share.

A store keeps JSON documents in named collections (``transactions``,
``triggers``, ...), monotonic counters, and the append-only event log. Writes
are *submitted* synchronously (:meth:`Store.put`, :meth:`Store.delete`,
:meth:`Store.raise_counter`, :meth:`Store.append_event`) and committed by one
writer task in batches: everything submitted while a commit runs goes into
the next one (group commit), in submission order, in one database
transaction. :meth:`Store.flush` returns once everything submitted before the
call is committed; a service acknowledges a mutation only after it.

Because a service submits the change and the event describing it without an
``await`` in between, both land in the same transaction: after a crash the
log has the event exactly when the store has the change.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from .exceptions import StoreError, StoreUnavailable

__all__ = ["Append", "Delete", "LoggedEvent", "Op", "Put", "RaiseCounter", "Store"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Put:
    """Insert or replace the document ``key`` of ``collection`` (``text``: its JSON)."""

    collection: str
    key: str
    text: str


@dataclass(frozen=True, slots=True)
class Delete:
    """Delete the document ``key`` of ``collection`` (no error if absent)."""

    collection: str
    key: str


@dataclass(frozen=True, slots=True)
class RaiseCounter:
    """Set counter ``name`` to ``value`` unless it is higher already (counters never go down)."""

    name: str
    value: int


@dataclass(frozen=True, slots=True)
class LoggedEvent:
    """One entry of the event log."""

    id: int
    type: str
    payload: dict[str, Any]
    source: str
    timestamp: float
    """Wall-clock seconds since the epoch when it was published."""


@dataclass(frozen=True, slots=True)
class Append:
    """Append ``event`` to the log (ids increase; the caller assigns them); ``text``: its payload's JSON."""

    event: LoggedEvent
    text: str


Op = Put | Delete | RaiseCounter | Append


class Store(ABC):
    """Documents, counters and the event log, committed in groups.

    Lifecycle: ``await store.open()`` (connects, migrates, starts the
    writer), submit and flush, ``await store.close()`` (commits what is
    pending). Reads see committed data only.
    """

    #: The backend's name as used in URLs and reports.
    kind: str = ""

    def __init__(self) -> None:
        self._pending: list[Op] = []
        self._submitted = 0
        self._committed = 0
        self._failure: StoreError | None = None
        self._wake = asyncio.Event()
        self._progress = asyncio.Condition()
        self._writer: asyncio.Task[None] | None = None
        self._opened = False

    # -- lifecycle ---------------------------------------------------------------

    async def open(self) -> None:
        """Connect, bring the schema to this code's version, start the writer (idempotent)."""
        if self._opened:
            return
        await self._connect()
        self._opened = True
        self._writer = asyncio.create_task(self._write_loop(), name=f"store-{self.kind}-writer")

    async def close(self) -> None:
        """Commit what is pending, stop the writer, disconnect (idempotent)."""
        if not self._opened:
            return
        with contextlib.suppress(StoreError):
            await self.flush()
        if self._writer is not None:
            self._writer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._writer
            self._writer = None
        self._opened = False
        await self._disconnect()

    async def __aenter__(self) -> Store:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    @property
    def location(self) -> str:
        """Where the data lives, for operators (a path or a URL without its password)."""
        return self.kind

    # -- writes --------------------------------------------------------------------

    def put(self, collection: str, key: str, doc: dict[str, Any]) -> None:
        """Submit a document write; a document that is not strict JSON is a ValueError here, not later."""
        self._submit(Put(collection, key, json.dumps(doc, allow_nan=False, separators=(",", ":"))))

    def delete(self, collection: str, key: str) -> None:
        """Submit a document delete."""
        self._submit(Delete(collection, key))

    def raise_counter(self, name: str, value: int) -> None:
        """Submit ``counter[name] = max(counter[name], value)``."""
        self._submit(RaiseCounter(name, int(value)))

    def append_event(self, event: LoggedEvent) -> None:
        """Submit an event for the log (a payload value JSON cannot hold is logged as its ``str``)."""
        self._submit(Append(event, _event_json(event.payload)))

    def _submit(self, op: Op) -> None:
        if not self._opened:
            raise StoreError(f"the {self.kind} store is not open", store=self.kind)
        self._pending.append(op)
        self._submitted += 1
        self._wake.set()

    @property
    def submitted(self) -> int:
        """Operations submitted so far (a position to wait for with :meth:`committed_through`)."""
        return self._submitted

    async def flush(self) -> None:
        """Return once everything submitted before this call is committed; raise if a commit failed."""
        await self.committed_through(self._submitted)

    async def committed_through(self, position: int) -> None:
        """Return once the first ``position`` submitted operations are committed."""
        if self._committed >= position:
            return
        async with self._progress:
            while self._committed < position:
                if self._failure is not None:
                    raise self._failure
                if self._writer is None or self._writer.done():
                    raise StoreUnavailable(f"the {self.kind} store's writer stopped", store=self.kind)
                await self._progress.wait()

    async def _write_loop(self) -> None:
        delay = 0.05
        while True:
            await self._wake.wait()
            self._wake.clear()
            if not self._pending:
                continue
            batch, self._pending = self._pending, []
            try:
                await self._commit(batch)
            except Exception as exc:  # keep the batch: nothing in it was acknowledged
                self._pending = batch + self._pending
                self._failure = _as_store_error(exc, self.kind)
                log.error("the %s store could not commit %d operations: %s", self.kind, len(batch), exc)
                async with self._progress:
                    self._progress.notify_all()
                await asyncio.sleep(delay)
                delay = min(delay * 2, 2.0)
                self._wake.set()
                continue
            delay, self._failure = 0.05, None
            self._committed += len(batch)
            async with self._progress:
                self._progress.notify_all()

    # -- reads -----------------------------------------------------------------------

    @abstractmethod
    async def load(self, collection: str) -> dict[str, dict[str, Any]]:
        """Every committed document of ``collection``, by key."""

    @abstractmethod
    async def counter(self, name: str) -> int:
        """A counter's committed value (0 if never raised)."""

    @abstractmethod
    async def events_after(self, after: int, limit: int) -> list[LoggedEvent]:
        """Up to ``limit`` logged events with ids above ``after``, in id order."""

    @abstractmethod
    async def event_bounds(self) -> tuple[int, int]:
        """The lowest and highest logged ids, ``(0, 0)`` for an empty log."""

    @abstractmethod
    async def trim_events(self, *, keep: int, older_than: float = -math.inf) -> int:
        """Delete events beyond the newest ``keep`` and those logged before ``older_than`` (wall
        seconds); return the highest id deleted (0 if none)."""

    @abstractmethod
    async def schema_version(self) -> int:
        """The schema version the store is at."""

    # -- backend hooks -------------------------------------------------------------

    @abstractmethod
    async def _connect(self) -> None:
        """Connect and migrate; raise :class:`SchemaTooNew` for a newer schema."""

    @abstractmethod
    async def _disconnect(self) -> None:
        """Release the connection."""

    @abstractmethod
    async def _commit(self, batch: Sequence[Op]) -> None:
        """Apply ``batch`` in order in one transaction, durably."""


def _event_json(payload: dict[str, Any]) -> str:
    try:
        return json.dumps(payload, allow_nan=False, separators=(",", ":"), default=str)
    except ValueError:  # NaN or Infinity somewhere: keep the event, with those numbers as text
        return json.dumps(_finite(payload), allow_nan=False, separators=(",", ":"), default=str)


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _as_store_error(exc: Exception, kind: str) -> StoreError:
    if isinstance(exc, StoreError):
        return exc
    return StoreUnavailable(f"the {kind} store could not commit: {exc}", store=kind)
