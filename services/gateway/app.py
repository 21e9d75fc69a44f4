"""The FastAPI application: REST over the services, events over a websocket.

The app translates HTTP to service calls and nothing more; see docs/api.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from txrobot import __version__
from txrobot.webui import WEBUI_DIR

from . import (
    api_chat,
    api_events,
    api_llm,
    api_map,
    api_parameters,
    api_resources,
    api_transactions,
    api_triggers,
)
from ._deps import plane_of
from ._errors import install_error_handlers
from ._limits import BodyLimit, TokenGate
from ._rate import RateLimit
from .config import GatewayConfig
from .schemas import Health
from .websocket import events_socket

if TYPE_CHECKING:
    from txrobot.system import ControlPlane

__all__ = ["create_app"]

_DESCRIPTION = """
REST API of the txrobot control plane. Reads are open; every mutating call
and the event websocket (`/ws`) need `Authorization: Bearer TOKEN`.
Errors are JSON `{"error": {"type", "message", "field", "details"}}`.
"""


def create_app(plane: ControlPlane, token: str, config: GatewayConfig | None = None) -> FastAPI:
    """An app serving ``plane``'s services; ``token`` guards mutating calls and the websocket.

    The app builds no service: the language model, the chat and the robot port are the plane's
    (``plane.llm``, ``plane.chat``, ``plane.bridge``), each absent when the plane has none.
    """
    config = config or GatewayConfig()
    app = FastAPI(title="txrobot", version=__version__, description=_DESCRIPTION)
    app.state.plane = plane
    app.state.token = token
    app.state.config = config
    app.state.llm_rate = RateLimit(config.llm_requests_per_minute, config.llm_burst)
    install_error_handlers(app)
    app.add_middleware(BodyLimit, max_bytes=config.max_body_bytes)
    app.add_middleware(TokenGate, token=token)  # added last, so it runs first
    routers = (api_resources, api_transactions, api_triggers, api_parameters, api_events, api_llm)
    for module in (*routers, api_chat, api_map):
        app.include_router(module.router)
    app.add_api_websocket_route("/ws", events_socket)
    _serve_webui(app)

    @app.get("/health", response_model=Health, tags=["health"])
    async def health(request: Request) -> Health:
        """Liveness; open without a token."""
        plane = plane_of(request)
        robots = await plane.resources.robots()
        port = plane.bridge.port if plane.bridge is not None else 0
        return Health(status="ok", version=__version__, robots=len(robots), robot_port=port)

    return app


def _serve_webui(app: FastAPI) -> None:
    """The browser page at ``/`` and its assets under ``/ui/`` (kept out of the API schema)."""
    app.mount("/ui", StaticFiles(directory=WEBUI_DIR), name="webui")

    @app.get("/", include_in_schema=False)
    async def index() -> FileResponse:
        return FileResponse(WEBUI_DIR / "index.html", headers={"cache-control": "no-cache"})
