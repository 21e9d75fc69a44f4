"""The robot port: robot nodes in other processes (Thrift ``RobotGateway``) bridged onto the bus."""

from .bridge import CONNECTED_TOPIC, RobotBridge
from .collaborators import RobotRegistry, RunLedger
from .credentials import RobotCredentials

__all__ = ["CONNECTED_TOPIC", "RobotBridge", "RobotCredentials", "RobotRegistry", "RunLedger"]
