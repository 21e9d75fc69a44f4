"""Gateway: REST + websocket API (FastAPI/uvicorn) and the Thrift robot-node protocol."""

from .app import create_app
from .config import GatewayConfig
from .robot_bridge import RobotBridge
from .server import Gateway

__all__ = ["Gateway", "GatewayConfig", "RobotBridge", "create_app"]
