"""The event bus: topic-based publish/subscribe with bounded queues.

:class:`InProcessBus` is the embedded default; :class:`NatsBus` (``nats://``)
spans processes. :func:`make_bus` picks one by URL. ``NatsBus`` is imported
lazily, so importing this package does not import nats-py.
"""

from typing import TYPE_CHECKING, Any

from ._topics import matches, validate_pattern, validate_topic
from .base import DEFAULT_QUEUE_SIZE, Bus
from .exceptions import (
    BusClosed,
    BusError,
    InvalidTopic,
    RequestTimeout,
    SubscriptionClosed,
    SubscriptionOverflow,
)
from .factory import BUS_SCHEMES, make_bus
from .inprocess import InProcessBus
from .subscription import Overflow, Subscription

if TYPE_CHECKING:
    from .nats import NatsBus

__all__ = [
    "BUS_SCHEMES",
    "DEFAULT_QUEUE_SIZE",
    "Bus",
    "BusClosed",
    "BusError",
    "InProcessBus",
    "InvalidTopic",
    "NatsBus",
    "Overflow",
    "RequestTimeout",
    "Subscription",
    "SubscriptionClosed",
    "SubscriptionOverflow",
    "make_bus",
    "matches",
    "validate_pattern",
    "validate_topic",
]


def __getattr__(name: str) -> Any:
    if name == "NatsBus":  # nats-py only for those who use it
        from .nats import NatsBus

        return NatsBus
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
