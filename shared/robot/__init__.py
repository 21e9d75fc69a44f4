"""Robot nodes: the base class and the in-process link."""

from ._fence import EpochFence
from .exceptions import RobotError, TaskFailed, TaskRefused
from .inprocess_link import InProcessLink
from .node import RobotNode, TaskContext

__all__ = [
    "EpochFence",
    "InProcessLink",
    "RobotError",
    "RobotNode",
    "TaskContext",
    "TaskFailed",
    "TaskRefused",
]
