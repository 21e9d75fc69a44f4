"""The FastAPI application: REST over the services, events over a websocket.

The app translates HTTP to service calls and nothing more; see docs/api.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from txrobot import __version__
from txrobot.services.exceptions import Unavailable
from txrobot.webui import WEBUI_DIR

from . import (
    api_admin,
    api_chat,
    api_events,
    api_llm,
    api_map,
    api_parameters,
    api_resources,
    api_transactions,
    api_triggers,
)
from ._auth import TokenStore
from ._deps import plane_of
from ._errors import install_error_handlers
from ._limits import BodyGuard, TokenGate
from ._links import install_links
from ._rate import RateLimit
from .config import GatewayConfig
from .schemas import Health
from .websocket import events_socket

if TYPE_CHECKING:
    from .plane import PlaneView

__all__ = ["create_app"]

_DESCRIPTION = """
REST API of the txrobot control plane. Tokens have roles: `viewer` (reads,
the event websocket `/ws`), `operator` (transactions, triggers, events, the
emergency stop, plain-language requests, the chat), `admin` (parameters,
tokens, robot credentials; everything). Send `Authorization: Bearer TOKEN`;
reads are open unless the gateway runs with `TXROBOT_OPEN_READS=0`. A missing
or wrong token is a 401, a role too low a 403 naming the role needed.
Errors are JSON `{"error": {"type", "message", "field", "details"}}`.
"""


def create_app(plane: PlaneView, token: str | TokenStore, config: GatewayConfig | None = None) -> FastAPI:
    """An app serving ``plane``'s services to the tokens of ``token`` (a store, or one admin token).

    Which role each route needs is the table in ``_roles.py``, applied by :class:`TokenGate`.

    The app builds no service: the language model, the chat and the robot port are the plane's
    (``plane.llm``, ``plane.chat``, ``plane.bridge``), each absent when the plane has none.
    """
    config = config or GatewayConfig()
    app = FastAPI(title="txrobot", version=__version__, description=_DESCRIPTION)
    app.state.plane = plane
    store = TokenStore.single(token) if isinstance(token, str) else token
    app.state.tokens = store
    app.state.config = config
    app.state.llm_rate = RateLimit(config.llm_requests_per_minute, config.llm_burst)
    install_error_handlers(app)
    app.add_middleware(BodyGuard, max_bytes=config.max_body_bytes)
    # added last, so it runs first: no body is read for a caller without the role
    app.add_middleware(TokenGate, store=store, open_reads=config.open_reads)
    routers = (api_resources, api_transactions, api_triggers, api_parameters, api_events, api_llm)
    for module in (*routers, api_chat, api_map, api_admin):
        app.include_router(module.router)
    app.include_router(api_admin.whoami_router)
    app.add_api_websocket_route("/ws", events_socket)
    _serve_webui(app)
    install_links(app)  # the published schema says which answer feeds which operation

    @app.get("/health", response_model=Health, tags=["health"])
    async def health(request: Request) -> Health:
        """Liveness (``status`` is ``ok`` while it serves) and the language model's readiness; open."""
        plane = plane_of(request)
        robots = await plane.resources.robots()
        port = plane.bridge.port if plane.bridge is not None else 0
        llm = await _llm_readiness(plane)
        return Health(status="ok", version=__version__, robots=len(robots), robot_port=port, llm=llm)

    return app


async def _llm_readiness(plane: PlaneView) -> str | None:
    """The language model's readiness (None: none here, or its service does not answer)."""
    if plane.llm is None:
        return None
    try:
        return (await plane.llm.status()).state.value
    except Unavailable:  # a scheduler without a language model: /health still answers
        return None


def _serve_webui(app: FastAPI) -> None:
    """The browser page at ``/`` and its assets under ``/ui/`` (kept out of the API schema)."""
    app.mount("/ui", StaticFiles(directory=WEBUI_DIR), name="webui")

    @app.get("/", include_in_schema=False)
    async def index() -> FileResponse:
        return FileResponse(WEBUI_DIR / "index.html", headers={"cache-control": "no-cache"})
