"""The robot port: robot nodes in other processes (Thrift ``RobotGateway``) bridged onto the bus."""

from .bridge import RobotBridge

__all__ = ["RobotBridge"]
