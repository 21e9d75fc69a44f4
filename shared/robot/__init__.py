"""Robot nodes: the base class, the runtime, and the links that connect it."""

from ._fence import EpochFence
from .exceptions import RobotError, TaskFailed, TaskRefused
from .inprocess_link import BusUplink, InProcessLink, ResourceRegistry
from .node import RobotNode, TaskContext
from .runtime import NodeRuntime
from .uplink import Uplink

__all__ = [
    "BusUplink",
    "EpochFence",
    "InProcessLink",
    "NodeRuntime",
    "ResourceRegistry",
    "RobotError",
    "RobotNode",
    "TaskContext",
    "TaskFailed",
    "TaskRefused",
    "Uplink",
]
