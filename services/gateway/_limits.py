"""Checks made before the application reads a body: the token, then the size."""

from __future__ import annotations

import json
from typing import Any

from ._auth import token_matches

__all__ = ["BodyLimit", "TokenGate"]

_READ_ONLY = frozenset({"GET", "HEAD", "OPTIONS"})


class TokenGate:
    """ASGI middleware: 401 for a mutating HTTP request without the token, before its body is read."""

    def __init__(self, app: Any, token: str) -> None:
        self.app = app
        self.token = token

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] == "http" and scope["method"] not in _READ_ONLY:
            header = dict(scope.get("headers", [])).get(b"authorization", b"").decode("latin-1")
            if not token_matches(header, self.token):
                await _send_error(
                    send,
                    401,
                    "Unauthorized",
                    "a valid bearer token is required",
                    [(b"www-authenticate", b"Bearer")],
                )
                return
        await self.app(scope, receive, send)


class BodyLimit:
    """ASGI middleware: 413 for an HTTP body over ``max_bytes`` (declared or streamed)."""

    def __init__(self, app: Any, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers", [])).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            await self._reject(send)
            return
        body, more = b"", True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            more = message.get("more_body", False)
            if len(body) > self.max_bytes:
                await self._reject(send)
                return
        replayed = False

        async def replay() -> dict[str, Any]:
            nonlocal replayed
            if replayed:
                return await receive()
            replayed = True
            return {"type": "http.request", "body": body, "more_body": False}

        await self.app(scope, replay, send)

    async def _reject(self, send: Any) -> None:
        await _send_error(send, 413, "BodyTooLarge", f"request body over {self.max_bytes} bytes")


async def _send_error(send: Any, status: int, kind: str, message: str, extra_headers=()) -> None:
    body = {"error": {"type": kind, "message": message, "field": None, "details": []}}
    content = json.dumps(body).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(content)).encode())]
    await send({"type": "http.response.start", "status": status, "headers": [*headers, *extra_headers]})
    await send({"type": "http.response.body", "body": content})
