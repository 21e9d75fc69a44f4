"""Settings of the robot port that come from the environment (``txrobot up``)."""

from __future__ import annotations

import os
import ssl
from dataclasses import dataclass, field

from txrobot.shared._thrift import server_tls_context

__all__ = ["RobotPortConfig"]


def _env(name: str) -> str | None:
    return os.environ.get(name) or None


@dataclass
class RobotPortConfig:
    """TLS and authentication of the Thrift robot port; environment variables override the defaults."""

    tls_certfile: str | None = field(default_factory=lambda: _env("TXROBOT_ROBOT_TLS_CERT"))
    """PEM certificate chain of the robot port (TXROBOT_ROBOT_TLS_CERT); unset: plain TCP."""
    tls_keyfile: str | None = field(default_factory=lambda: _env("TXROBOT_ROBOT_TLS_KEY"))
    """Its private key (TXROBOT_ROBOT_TLS_KEY); unset: the key is in the certificate file."""
    authenticate: bool = field(default_factory=lambda: (_env("TXROBOT_ROBOT_AUTH") or "on") != "off")
    """Check the robots' secrets (TXROBOT_ROBOT_AUTH=off turns it off, on a loopback robot host only)."""

    def server_tls(self) -> ssl.SSLContext | None:
        """The server's TLS context, or ``None`` without a certificate."""
        if self.tls_certfile is None:
            return None
        return server_tls_context(self.tls_certfile, self.tls_keyfile)
