"""One service's share of the store: a collection of documents, its counters, and the commit it waits for.

A service writes through :class:`Durable` (never the store itself), so that
every service persists the same way: it *submits* a change as it makes it
(:meth:`Durable.save`, :meth:`Durable.drop`, :meth:`Durable.count`), in the
same step as the event that announces it, and awaits :meth:`Durable.commit`
before it acknowledges the change to its caller (an HTTP answer, a robot's
reply). Without a store (a service built on its own, in tests) nothing is
kept and commits return at once.
"""

from __future__ import annotations

from typing import Any

from txrobot.shared.store import Store

__all__ = ["TASK_RESULTS", "Durable"]

#: Task results a robot was told were accepted (written by the robot bridge before it answers),
#: kept until the transaction service has recorded them in its transaction (then dropped): a crash
#: between the two loses no acknowledged result.
TASK_RESULTS = "task_results"


class Durable:
    """The documents of one collection (``transactions``, ``triggers``, ...) in a store, or nowhere."""

    def __init__(self, store: Store | None, collection: str) -> None:
        self.store = store
        self.collection = collection

    @property
    def kept(self) -> bool:
        """Whether anything is stored at all."""
        return self.store is not None

    def save(self, key: str, doc: dict[str, Any]) -> None:
        """Submit the document ``key`` (replacing it)."""
        if self.store is not None:
            self.store.put(self.collection, key, doc)

    def drop(self, key: str) -> None:
        """Submit the removal of ``key``."""
        if self.store is not None:
            self.store.delete(self.collection, key)

    def count(self, value: int, name: str = "") -> None:
        """Submit that counter ``name`` (default: the collection's) has reached ``value``."""
        if self.store is not None:
            self.store.raise_counter(name or self.collection, value)

    async def commit(self) -> None:
        """Return once everything submitted so far is committed."""
        if self.store is not None:
            await self.store.flush()

    async def load(self) -> dict[str, dict[str, Any]]:
        """The committed documents, by key."""
        return await self.store.load(self.collection) if self.store is not None else {}

    async def counter(self, name: str = "") -> int:
        """A committed counter (default: the collection's), 0 without a store."""
        return await self.store.counter(name or self.collection) if self.store is not None else 0
