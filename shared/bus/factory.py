"""Choosing the bus backend by URL (``TXROBOT_BUS_URL``)."""

from __future__ import annotations

from txrobot.shared.clock import Clock

from .base import Bus
from .inprocess import InProcessBus

__all__ = ["BUS_SCHEMES", "make_bus"]

BUS_SCHEMES = ("inprocess", "nats", "tls")
"""``inprocess:`` (also an empty or missing URL): the embedded bus; ``nats://``, ``tls://``: NATS."""


async def make_bus(url: str | None = None, *, clock: Clock | None = None) -> Bus:
    """The bus ``url`` names, connected; close it with ``await bus.close()``.

    ``None``, ``""`` or ``inprocess:`` give an :class:`InProcessBus`;
    ``nats://host:port`` or ``tls://host:port`` (several comma-separated, an
    optional ``?prefix=NAME``) a connected :class:`~txrobot.shared.bus.nats.NatsBus`.
    """
    scheme = _scheme(url)
    if scheme == "inprocess":
        return InProcessBus(clock)
    if scheme in ("nats", "tls"):
        from .nats import NatsBus  # nats-py only where a NATS bus is wanted

        return await NatsBus.connect(url or "", clock=clock)
    raise ValueError(f"unknown bus URL {url!r}: the scheme must be one of {', '.join(BUS_SCHEMES)}")


def _scheme(url: str | None) -> str:
    if not url or not url.strip():
        return "inprocess"
    scheme, colon, _ = url.strip().partition(":")
    return scheme.lower() if colon else ""
