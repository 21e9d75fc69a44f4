"""The leader lease: one scheduler (or any single-instance part) at a time, with a rising term.

:class:`LeaderLease` is the interface; :class:`~.nats_kv.NatsKvLease` (NATS KV, compare-and-set,
TTL) and :class:`~.postgres.PostgresLease` (a PostgreSQL advisory lock, the term from a counter)
implement it; :func:`make_leader_lease` picks one by URL. The implementations are imported lazily,
so importing this package loads neither nats-py nor asyncpg.
"""

from typing import TYPE_CHECKING, Any

from .base import LeaderLease
from .exceptions import LeadershipError, LeaseLost, NotLeader
from .factory import LEASE_SCHEMES, make_leader_lease

if TYPE_CHECKING:
    from .nats_kv import NatsKvLease
    from .postgres import PostgresLease

__all__ = [
    "LEASE_SCHEMES",
    "LeaderLease",
    "LeadershipError",
    "LeaseLost",
    "NatsKvLease",
    "NotLeader",
    "PostgresLease",
    "make_leader_lease",
]


def __getattr__(name: str) -> Any:
    if name == "NatsKvLease":
        from .nats_kv import NatsKvLease

        return NatsKvLease
    if name == "PostgresLease":
        from .postgres import PostgresLease

        return PostgresLease
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
