"""Errors of the txrobot client.

Every error the client raises is an :class:`ApiError`; each carries
``status`` (the HTTP status, or ``None`` when no answer came), ``type`` (the
server's error class, e.g. ``InvalidPriority``), ``message`` (the server's
sentence saying what is wrong), ``field`` (the offending field, where one is
to blame) and ``details`` (every validation problem, for ``ValidationError``).

Hierarchy::

    ApiError                     base of every client error
    ├── AuthError                401: missing or wrong token; 403: the token's role is too low (the
    │                            message names the role needed), or the websocket refused it
    ├── NotFoundError            404: no such transaction, trigger, resource, robot, parameter
    ├── ConflictError            409: valid, but not in the current state (e.g. remove a running one)
    ├── InvalidRequest           422 (and 400): the request itself is wrong
    │   └── PayloadTooLarge      413: the body is over the server's limit
    ├── ServerError              5xx, or an answer that is not the API's
    ├── ConnectionFailed         no answer: server unreachable, connection lost, timed out
    ├── EventStreamClosed        the event websocket was closed (``code``, ``reason``; 1013: too slow)
    └── WaitTimeout              wait_transaction gave up (also a :class:`TimeoutError`)
"""

from __future__ import annotations

from typing import Any

from txrobot.shared.exceptions import TxrobotError

__all__ = [
    "ApiError",
    "AuthError",
    "ConflictError",
    "ConnectionFailed",
    "EventStreamClosed",
    "InvalidRequest",
    "NotFoundError",
    "PayloadTooLarge",
    "ServerError",
    "WaitTimeout",
    "error_for_status",
]


class ApiError(TxrobotError):
    """Base of every client error; ``status``, ``type``, ``field`` and ``details`` are always set."""

    def __init__(
        self,
        message: str,
        *,
        status: int | None = None,
        type: str | None = None,
        field: str | None = None,
        details: list[dict[str, Any]] | None = None,
        **context: object,
    ) -> None:
        type = type or self.__class__.__name__
        super().__init__(message, status=status, type=type, field=field, details=details or [], **context)

    def __str__(self) -> str:
        where = f" (field {self.field})" if self.field and self.field not in self.message else ""
        status = f"{self.status} " if self.status is not None else ""
        return f"{self.message}{where} [{status}{self.type}]"


class AuthError(ApiError):
    """401: the call needs a valid bearer token; 403: one with a higher role (viewer < operator < admin),
    or the websocket handshake was refused."""


class NotFoundError(ApiError):
    """404: the named object does not exist."""


class ConflictError(ApiError):
    """409: the request is valid but the object's state does not allow it."""


class InvalidRequest(ApiError):
    """422 (or 400): the request is malformed or names something unsupported."""


class PayloadTooLarge(InvalidRequest):
    """413: the request body is over the server's limit."""


class ServerError(ApiError):
    """5xx, or a response that is not the API's JSON."""


class ConnectionFailed(ApiError):
    """The server could not be reached or did not answer in time."""


class EventStreamClosed(ApiError):
    """The event websocket was closed; ``code`` and ``reason`` say why (1013: the client was too slow)."""

    def __init__(self, message: str, *, code: int | None = None, reason: str = "") -> None:
        super().__init__(message, type="EventStreamClosed", code=code, reason=reason)


class WaitTimeout(ApiError, TimeoutError):
    """``wait_transaction`` ran out of time; ``transaction`` is the last state seen."""

    def __init__(self, message: str, *, transaction: Any = None) -> None:
        super().__init__(message, type="WaitTimeout", transaction=transaction)


_BY_STATUS: dict[int, type[ApiError]] = {
    400: InvalidRequest,
    401: AuthError,
    403: AuthError,
    404: NotFoundError,
    409: ConflictError,
    413: PayloadTooLarge,
    422: InvalidRequest,
}


def error_for_status(status: int, body: Any, text: str = "") -> ApiError:
    """The typed error for an error response (``body``: its parsed JSON, or None)."""
    error = body.get("error") if isinstance(body, dict) else None
    cls = _BY_STATUS.get(status, ServerError if status >= 500 else ApiError)
    if isinstance(error, dict) and isinstance(error.get("message"), str):
        field = error.get("field")
        details = error.get("details")
        return cls(
            error["message"],
            status=status,
            type=str(error.get("type") or cls.__name__),
            field=field if isinstance(field, str) else None,
            details=details if isinstance(details, list) else None,
        )
    snippet = " ".join(text.split())[:200] or "no body"
    return cls(f"HTTP {status} without an API error body: {snippet}", status=status, type=f"HTTP{status}")
