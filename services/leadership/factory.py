"""Choosing the leader lease's backend by URL."""

from __future__ import annotations

from typing import Any

from .base import LeaderLease

__all__ = ["LEASE_SCHEMES", "make_leader_lease"]

LEASE_SCHEMES = ("nats", "tls", "postgresql", "postgres")
"""``nats://``, ``tls://``: a NATS KV bucket; ``postgresql://``: an advisory lock."""


async def make_leader_lease(url: str, name: str, holder: str, *, period: float, **kwargs: Any) -> LeaderLease:
    """A contender for the lease ``name`` on the backend ``url`` names, connected (``close()`` it).

    ``nats://host:4222`` (``?prefix=NAME`` as for the bus): :class:`NatsKvLease`;
    ``postgresql://...``: :class:`PostgresLease`. Any other scheme is a ``ValueError``.
    """
    scheme = url.partition(":")[0].lower() if ":" in url else ""
    if scheme in ("nats", "tls"):
        from urllib.parse import parse_qs, urlsplit

        from .nats_kv import NatsKvLease  # nats-py only where it is used

        query = parse_qs(urlsplit(url.split(",")[0]).query)
        prefix = query.get("prefix", ["txrobot"])[-1]
        bare = ",".join(part.split("?")[0] for part in url.split(","))
        return await NatsKvLease.connect(bare, name, holder, period=period, prefix=prefix, **kwargs)
    if scheme in ("postgresql", "postgres"):
        from .postgres import PostgresLease  # asyncpg only where it is used

        return await PostgresLease.connect(url, name, holder, period=period, **kwargs)
    known = ", ".join(LEASE_SCHEMES)
    raise ValueError(f"unknown leader lease URL {url!r}: the scheme must be one of {known}")
