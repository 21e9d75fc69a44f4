"""The event bus: topic-based publish/subscribe with bounded queues."""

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
from .inprocess import InProcessBus
from .subscription import Overflow, Subscription

__all__ = [
    "DEFAULT_QUEUE_SIZE",
    "Bus",
    "BusClosed",
    "BusError",
    "InProcessBus",
    "InvalidTopic",
    "Overflow",
    "RequestTimeout",
    "Subscription",
    "SubscriptionClosed",
    "SubscriptionOverflow",
    "matches",
    "validate_pattern",
    "validate_topic",
]
