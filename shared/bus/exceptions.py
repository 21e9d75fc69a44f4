"""Errors of the event bus.

Hierarchy::

    BusError
    ├── InvalidTopic            a topic or pattern that breaks the syntax
    ├── SubscriptionClosed      reading from a closed subscription
    │   └── SubscriptionOverflow  closed because its queue overflowed (DISCONNECT)
    ├── RequestTimeout          no reply to a request in time
    └── BusClosed               publishing on a closed bus
"""

from __future__ import annotations

from txrobot.shared.exceptions import TxrobotError

__all__ = [
    "BusClosed",
    "BusError",
    "InvalidTopic",
    "RequestTimeout",
    "SubscriptionClosed",
    "SubscriptionOverflow",
]


class BusError(TxrobotError):
    """Base of every bus error; keyword arguments are kept as attributes."""


class InvalidTopic(BusError):
    """A topic or subscription pattern that breaks the topic syntax."""


class SubscriptionClosed(BusError):
    """The subscription was closed; no more events will arrive."""


class SubscriptionOverflow(SubscriptionClosed):
    """The subscriber fell behind and was disconnected (``Overflow.DISCONNECT``)."""


class RequestTimeout(BusError):
    """A request got no reply within its timeout."""


class BusClosed(BusError):
    """The bus is closed."""
