"""Which role every route needs: the one table (docs/api.md, "Authentication and roles", explains it).

``READ`` is a viewer's call that anyone may make while ``GatewayConfig.open_reads`` is on (the
default: the page, robot nodes and health checks read without a token); with it off, reads need a
viewer token. Routes missing from the table are the page's static files, ``/docs`` and
``/openapi.json`` (open to ``GET``) and unknown paths (any valid token, then 404/405);
tests/test_api_trust.py checks that every operation of the app is in the table.
"""

from __future__ import annotations

import re
from typing import Final, Literal

from ._auth import Role

__all__ = ["OPEN", "READ", "ROUTE_ROLES", "WS_PUBLISH", "Need", "need_of"]

READ: Final = "read"
OPEN: Final = "open"
Need = Role | Literal["read", "open"]

#: The websocket's publish op (the connection itself is ("WS", "/ws")).
WS_PUBLISH: Final = ("WS", "/ws#publish")

_V, _O, _A = Role.VIEWER, Role.OPERATOR, Role.ADMIN

ROUTE_ROLES: Final[dict[tuple[str, str], Need]] = {
    ("GET", "/health"): OPEN,
    ("GET", "/whoami"): OPEN,
    ("GET", "/resources"): READ,
    ("GET", "/resources/{resource_id}"): READ,
    ("GET", "/robots"): READ,
    ("GET", "/robots/{robot}"): READ,
    ("GET", "/map"): READ,
    ("GET", "/transactions"): READ,
    ("GET", "/transactions/{transaction_id}"): READ,
    ("POST", "/transactions"): _O,
    ("DELETE", "/transactions/{transaction_id}"): _O,
    ("POST", "/transactions/{transaction_id}/abort"): _O,
    ("POST", "/estop"): _O,
    ("GET", "/triggers"): READ,
    ("GET", "/triggers/{trigger_id}"): READ,
    ("POST", "/triggers"): _O,
    ("DELETE", "/triggers/{trigger_id}"): _O,
    ("POST", "/events"): _O,
    ("GET", "/events"): READ,
    ("GET", "/parameters"): READ,
    ("GET", "/parameters/{name}"): READ,
    ("PUT", "/parameters/{name}"): _A,
    ("GET", "/llm"): READ,
    ("GET", "/llm/requests"): READ,
    ("GET", "/llm/requests/{request_id}"): READ,
    ("POST", "/llm/requests"): _O,
    ("POST", "/llm/requests/{request_id}/choose"): _O,
    # A chat session is a private view (its id is the key): a viewer opens one to watch.
    ("POST", "/chat/sessions"): _V,
    ("GET", "/chat/sessions/{session_id}"): _V,
    ("DELETE", "/chat/sessions/{session_id}"): _V,
    ("POST", "/chat/sessions/{session_id}/messages"): _O,
    ("POST", "/chat/sessions/{session_id}/pick"): _O,
    ("GET", "/admin/tokens"): _A,
    ("POST", "/admin/tokens"): _A,
    ("DELETE", "/admin/tokens/{token_id}"): _A,
    ("GET", "/admin/robots/credentials"): _A,
    ("POST", "/admin/robots/{robot}/credentials"): _A,
    ("PUT", "/admin/robots/{robot}/credentials"): _A,
    ("DELETE", "/admin/robots/{robot}/credentials"): _A,
    ("WS", "/ws"): _V,
    WS_PUBLISH: _O,
}

_READ_ONLY = frozenset({"GET", "HEAD", "OPTIONS"})


#: The table's templates as patterns (a ``{parameter}`` is one path segment), fixed paths first.
_PATTERNS: Final = sorted(
    (
        (method, re.compile(re.sub(r"\{[^}/]+\}", "[^/]+", template)), need)
        for (method, template), need in ROUTE_ROLES.items()
    ),
    key=lambda row: row[1].pattern.count("[^/]+"),
)


def need_of(method: str, path: str) -> Need:
    """What a call needs: its table entry, else open for reads and any valid token for the rest."""
    method = "GET" if method == "HEAD" else method
    for row_method, pattern, need in _PATTERNS:
        if row_method == method and pattern.fullmatch(path):
            return need
    return OPEN if method in _READ_ONLY else Role.VIEWER
