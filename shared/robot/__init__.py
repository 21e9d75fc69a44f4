"""Robot nodes: the base class, the runtime, and the links that connect it."""

from ._fence import EpochFence
from .bus_protocol import CommandHandler, CommandServer, StartReply, StartTask, TaskProgress
from .exceptions import RobotError, TaskFailed, TaskRefused
from .inprocess_link import BusUplink, InProcessLink, ResourceRegistry
from .node import RobotNode, TaskContext
from .runtime import NodeRuntime
from .uplink import Uplink

__all__ = [
    "BusUplink",
    "CommandHandler",
    "CommandServer",
    "EpochFence",
    "InProcessLink",
    "NodeRuntime",
    "ResourceRegistry",
    "RobotError",
    "RobotNode",
    "StartReply",
    "StartTask",
    "TaskContext",
    "TaskFailed",
    "TaskProgress",
    "TaskRefused",
    "Uplink",
]
