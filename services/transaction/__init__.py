"""Transaction service: priorities, leases, take-overs and execution."""

from .bus_dispatcher import BusTaskDispatcher
from .dispatcher import TaskDispatcher
from .service import Positions, TransactionConfig, TransactionInput, TransactionService
from .weights import AttributeWeight, PreferRobot, StraightLineDistance, default_weights

__all__ = [
    "AttributeWeight",
    "BusTaskDispatcher",
    "Positions",
    "PreferRobot",
    "StraightLineDistance",
    "TaskDispatcher",
    "TransactionConfig",
    "TransactionInput",
    "TransactionService",
    "default_weights",
]
