"""Gateway: the REST + websocket API (FastAPI/uvicorn) over the control plane's services."""

from .app import create_app
from .config import GatewayConfig
from .plane import PlaneView, RobotPort
from .server import Gateway

__all__ = ["Gateway", "GatewayConfig", "PlaneView", "RobotPort", "create_app"]
