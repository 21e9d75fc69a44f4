"""The HTTP server: uvicorn serving the app over the control plane (REST and the event websocket)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import TYPE_CHECKING

import uvicorn

from ._auth import load_tokens
from .app import create_app
from .config import GatewayConfig

if TYPE_CHECKING:
    from .plane import PlaneView

__all__ = ["Gateway"]

log = logging.getLogger(__name__)


class Gateway:
    """Serves ``plane`` (its services as the composition root built them) over HTTP until stopped."""

    def __init__(self, plane: PlaneView, config: GatewayConfig | None = None) -> None:
        self.plane = plane
        self.config = config or GatewayConfig()
        self.tokens, self.token, self.token_generated = load_tokens(
            self.config.token, self.config.tokens_file, self.config.state_dir
        )
        """Every valid token; :attr:`token` is the admin token of TXROBOT_TOKEN or the generated one
        (None when only a tokens file is configured), :attr:`token_generated` whether it is new."""
        self._server: uvicorn.Server | None = None
        self._serving: asyncio.Task[None] | None = None
        self.port = self.config.port

    @property
    def tls(self) -> bool:
        """Whether the gateway serves HTTPS (and wss)."""
        return self.config.tls_certfile is not None

    @property
    def url(self) -> str:
        """Base URL of the HTTP API."""
        return f"{'https' if self.tls else 'http'}://{self.config.host}:{self.port}"

    def login_url(self) -> str | None:
        """The page's address that logs a browser in with the admin token (in the fragment, which
        never reaches the server), or None without one."""
        return f"{self.url}/#token={self.token}" if self.token else None

    async def start(self) -> None:
        """Start the HTTP server; returns once it listens."""
        app = create_app(self.plane, self.tokens, self.config)
        uv_config = uvicorn.Config(
            app,
            host=self.config.host,
            port=self.config.port,
            log_level="warning",
            lifespan="off",
            ws_max_size=self.config.ws_max_message_bytes,
            ws_ping_interval=20.0,
            # Open websockets would otherwise hold a shutdown (Ctrl-C) for as long as they stay open.
            timeout_graceful_shutdown=2,
            **self._tls_options(),
        )
        self._server = uvicorn.Server(uv_config)
        # The caller owns the signals. uvicorn >= 0.29 captures them around serve() and raises a
        # captured SIGINT again as it returns: a second Ctrl-C that cancelled the caller's cleanup.
        self._server.install_signal_handlers = lambda: None
        self._server.capture_signals = contextlib.nullcontext  # type: ignore[method-assign]
        self._serving = asyncio.create_task(self._server.serve(), name="gateway-http")
        while not self._server.started:
            if self._serving.done():
                self._serving.result()  # raises the bind error
                raise RuntimeError("the HTTP server stopped before it started")
            await asyncio.sleep(0.01)
        self.port = self._server.servers[0].sockets[0].getsockname()[1]

    def _tls_options(self) -> dict[str, str]:
        cert, key = self.config.tls_certfile, self.config.tls_keyfile
        if cert is None and key is None:
            return {}
        if cert is None or key is None:
            raise ValueError("TLS needs both a certificate and its key (TXROBOT_TLS_CERT, TXROBOT_TLS_KEY)")
        return {"ssl_certfile": str(cert), "ssl_keyfile": str(key)}

    async def stop(self) -> None:
        """Stop serving (idempotent)."""
        if self._server is not None and self._serving is not None:
            self._server.should_exit = True
            with contextlib.suppress(Exception):
                async with asyncio.timeout(5):  # unlike wait_for (3.11), never loses a cancellation
                    await self._serving
            self._server = self._serving = None

    async def __aenter__(self) -> Gateway:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()
