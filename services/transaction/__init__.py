"""Transaction service: priorities, leases, take-overs and execution."""

from .bus_dispatcher import BusTaskDispatcher
from .dispatcher import TaskDispatcher
from .service import TransactionConfig, TransactionService
from .weights import AttributeWeight, PreferRobot, StraightLineDistance, default_weights

__all__ = [
    "AttributeWeight",
    "BusTaskDispatcher",
    "PreferRobot",
    "StraightLineDistance",
    "TaskDispatcher",
    "TransactionConfig",
    "TransactionService",
    "default_weights",
]
