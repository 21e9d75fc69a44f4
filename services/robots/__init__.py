"""The robot port: robot nodes in other processes (Thrift ``RobotGateway``) bridged onto the bus."""

from .bridge import RobotBridge
from .credentials import RobotCredentials

__all__ = ["RobotBridge", "RobotCredentials"]
