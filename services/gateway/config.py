"""Gateway settings."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["GatewayConfig"]


def _env(name: str, default: str) -> str:
    return os.environ.get(name, default)


def _path(name: str) -> Path | None:
    value = os.environ.get(name)
    return Path(value) if value else None


def _flag(name: str, default: bool) -> bool:
    value = os.environ.get(name, "").strip().lower()
    return default if not value else value not in ("0", "false", "no", "off")


@dataclass
class GatewayConfig:
    """Where the gateway listens and what it accepts. Environment variables override the defaults."""

    host: str = field(default_factory=lambda: _env("TXROBOT_HOST", "127.0.0.1"))
    """HTTP/websocket bind address (TXROBOT_HOST)."""
    port: int = field(default_factory=lambda: int(_env("TXROBOT_PORT", "8765")))
    """HTTP/websocket port; 0 picks a free one (TXROBOT_PORT)."""
    robot_host: str = field(default_factory=lambda: _env("TXROBOT_ROBOT_HOST", "127.0.0.1"))
    """Bind address of the Thrift RobotGateway for robot nodes (TXROBOT_ROBOT_HOST)."""
    robot_port: int = field(default_factory=lambda: int(_env("TXROBOT_ROBOT_PORT", "9090")))
    """Thrift RobotGateway port; 0 picks a free one (TXROBOT_ROBOT_PORT)."""
    token: str | None = field(default_factory=lambda: os.environ.get("TXROBOT_TOKEN") or None)
    """An admin bearer token (TXROBOT_TOKEN); with neither it nor ``tokens_file``, one is generated."""
    tokens_file: Path | None = field(default_factory=lambda: _path("TXROBOT_TOKENS"))
    """A JSON or TOML file of tokens with roles (TXROBOT_TOKENS; docs/api.md, "Roles")."""
    open_reads: bool = field(default_factory=lambda: _flag("TXROBOT_OPEN_READS", True))
    """Reads need no token (TXROBOT_OPEN_READS, default on); off: they need a viewer token."""
    state_dir: Path = field(default_factory=lambda: Path(_env("TXROBOT_STATE_DIR", ".state")))
    """Where a generated token and API-created tokens (as hashes) are kept (TXROBOT_STATE_DIR)."""
    tls_certfile: Path | None = field(default_factory=lambda: _path("TXROBOT_TLS_CERT"))
    """PEM certificate (chain) for HTTPS and wss (TXROBOT_TLS_CERT); off unless set with the key."""
    tls_keyfile: Path | None = field(default_factory=lambda: _path("TXROBOT_TLS_KEY"))
    """PEM private key of ``tls_certfile`` (TXROBOT_TLS_KEY)."""
    max_body_bytes: int = 1 << 20
    """Largest accepted request body."""
    max_event_payload_bytes: int = 64 << 10
    """Largest accepted event payload (as JSON)."""
    ws_queue_size: int = 1000
    """Events queued per websocket before the connection is closed as too slow."""
    ws_max_message_bytes: int = 64 << 10
    """Largest websocket message from a client."""
    max_list: int = 10_000
    """Most items a list endpoint returns at once."""
    llm_requests_per_minute: float = 20.0
    """Plain-language requests per token per minute, on average."""
    llm_burst: int = 5
    """Plain-language requests a token may send at once before the rate applies."""
