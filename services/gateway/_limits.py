"""Checks made before the application reads a body: the token and its role, then the body itself."""

from __future__ import annotations

import json
from typing import Any

from ._auth import Principal, Role, TokenStore, bearer_of
from ._json import JsonRefused, strict_loads
from ._roles import OPEN, READ, Need, need_of

__all__ = ["BodyGuard", "Refused", "TokenGate", "authorize"]

_NO_BODY = frozenset({"GET", "HEAD", "OPTIONS"})


class Refused(Exception):
    """A call the token may not make: 401 (no valid token) or 403 (a role too low)."""

    def __init__(self, status: int, kind: str, message: str) -> None:
        super().__init__(message)
        self.status, self.kind, self.message = status, kind, message


def authorize(store: TokenStore, offered: str | None, need: Need, *, open_reads: bool) -> Principal | None:
    """The caller's principal (None for an open call without a token), or :class:`Refused`."""
    principal = store.identify(bearer_of(offered))
    if need == OPEN or (need == READ and open_reads):
        return principal
    if principal is None:
        raise Refused(401, "Unauthorized", "a valid bearer token is required")
    role = need if isinstance(need, Role) else Role.VIEWER
    if not principal.role.allows(role):
        has = principal.role.value
        raise Refused(403, "Forbidden", f"this call needs the {role.value} role (this token is a {has})")
    return principal


class TokenGate:
    """ASGI middleware: 401/403 by the role table (``_roles.py``), before any body is read.

    The caller's :class:`Principal` is left in ``scope["state"]["principal"]`` for the routes
    (rate limits per token) and the websocket.
    """

    def __init__(self, app: Any, store: TokenStore, open_reads: bool = True) -> None:
        self.app = app
        self.store = store
        self.open_reads = open_reads

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)  # the websocket authorizes itself (it must close, not 401)
            return
        need = need_of(scope["method"], scope["path"])
        header = dict(scope.get("headers", [])).get(b"authorization", b"").decode("latin-1")
        try:
            principal = authorize(self.store, header, need, open_reads=self.open_reads)
        except Refused as refused:
            challenge = [(b"www-authenticate", b"Bearer")] if refused.status == 401 else []
            await _send_error(send, refused.status, refused.kind, refused.message, challenge)
            return
        scope.setdefault("state", {})["principal"] = principal
        await self.app(scope, receive, send)


class BodyGuard:
    """ASGI middleware on HTTP bodies: 413 over ``max_bytes``, 415 unless JSON, 422 unless strict JSON.

    Strict: UTF-8, nested at most :data:`~._json.MAX_JSON_DEPTH` deep, no lone surrogates; checked
    once here, so no route and no service ever sees such a body.
    """

    def __init__(self, app: Any, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers", []))
        declared = headers.get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            await self._too_large(send)
            return
        body, more = b"", True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            more = message.get("more_body", False)
            if len(body) > self.max_bytes:
                await self._too_large(send)
                return
        if body and scope["method"] not in _NO_BODY and not await _strict_body(body, headers, send):
            return
        replayed = False

        async def replay() -> dict[str, Any]:
            nonlocal replayed
            if replayed:
                return await receive()
            replayed = True
            return {"type": "http.request", "body": body, "more_body": False}

        await self.app(scope, replay, send)

    async def _too_large(self, send: Any) -> None:
        await _send_error(send, 413, "BodyTooLarge", f"request body over {self.max_bytes} bytes")


async def _strict_body(body: bytes, headers: dict[bytes, bytes], send: Any) -> bool:
    """Whether the body may go on; otherwise the error has been sent."""
    media = headers.get(b"content-type", b"").split(b";")[0].strip().lower().decode("latin-1")
    if media and not _is_json(media):
        message = f"bodies are JSON (application/json), not {media}"
        await _send_error(send, 415, "UnsupportedMediaType", message)
        return False
    try:
        strict_loads(body.decode("utf-8"))
    except UnicodeDecodeError:
        await _send_error(send, 422, "ValidationError", "body: not UTF-8 text", field="body")
        return False
    except JsonRefused as exc:
        await _send_error(send, 422, "ValidationError", f"body: {exc}", field="body")
        return False
    return True


def _is_json(media: str) -> bool:
    return media == "application/json" or (media.startswith("application/") and media.endswith("+json"))


async def _send_error(
    send: Any, status: int, kind: str, message: str, extra_headers=(), field: str | None = None
) -> None:
    body = {"error": {"type": kind, "message": message, "field": field, "details": []}}
    content = json.dumps(body).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(content)).encode())]
    await send({"type": "http.response.start", "status": status, "headers": [*headers, *extra_headers]})
    await send({"type": "http.response.body", "body": content})
