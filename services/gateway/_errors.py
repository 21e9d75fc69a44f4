"""Every error becomes a JSON :class:`ErrorBody`; none leaks a stack trace."""

from __future__ import annotations

import logging
import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from txrobot.services.exceptions import (
    Conflict,
    InvalidArgument,
    NotFound,
    ServiceError,
    TooManyRequests,
    Unavailable,
)
from txrobot.shared.bus import BusError
from txrobot.shared.store import EventsExpired, StoreError

from .schemas import ErrorBody, ErrorDetail

__all__ = ["ERROR_RESPONSES", "error_response", "install_error_handlers", "status_of"]

log = logging.getLogger(__name__)

ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {"model": ErrorBody, "description": text}
    for status, text in (
        (401, "Missing or wrong bearer token"),
        (403, "The token's role may not make this call (the message names the role needed)"),
        (404, "No such object"),
        (409, "Not allowed in the current state"),
        (413, "Body too large"),
        (415, "The body is not JSON (application/json)"),
        (422, "Invalid request"),
        (429, "Over the request rate or concurrency limit"),
        (503, "A dependency (e.g. the language model) is unavailable"),
    )
}


def status_of(exc: ServiceError) -> int:
    """The HTTP status of a service error's family."""
    if isinstance(exc, NotFound):
        return 404
    if isinstance(exc, Unavailable):
        return 503
    if isinstance(exc, TooManyRequests):
        return 429
    if isinstance(exc, Conflict):
        return 409
    return 422 if isinstance(exc, InvalidArgument) else 400


def error_response(
    status: int, kind: str, message: str, field: str | None = None, details=None
) -> JSONResponse:
    """A JSON error response."""
    body = ErrorBody(error=ErrorDetail(type=kind, message=message, field=field, details=details or []))
    return JSONResponse(status_code=status, content=body.model_dump(mode="json"))


def _field_of(context: dict[str, Any]) -> str | None:
    value = context.get("field")
    return value if isinstance(value, str) else None


async def _service_error(request: Request, exc: ServiceError) -> JSONResponse:
    return error_response(status_of(exc), type(exc).__name__, exc.message, _field_of(exc.context))


async def _store_error(request: Request, exc: StoreError) -> JSONResponse:
    if isinstance(exc, EventsExpired):
        return error_response(410, "EventsExpired", exc.message, "after")
    log.error("store error on %s %s: %s", request.method, request.url.path, exc)
    return error_response(503, type(exc).__name__, exc.message)


async def _bus_error(request: Request, exc: BusError) -> JSONResponse:
    return error_response(422, type(exc).__name__, str(exc), "type")


async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = jsonable_encoder(exc.errors(), custom_encoder={Exception: str})
    for error in errors:
        error.pop("input", None)  # may be large; the client has it
        error.pop("url", None)
    first = errors[0] if errors else {"loc": (), "msg": "invalid request"}
    where = ".".join(str(part) for part in first.get("loc", ()))
    message = f"{where}: {first.get('msg')}" if where else str(first.get("msg"))
    return error_response(422, "ValidationError", message, where or None, errors)


async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    if exc.status_code == 400:  # an unparsable body (e.g. not UTF-8): the same family as bad JSON
        return error_response(422, "ValidationError", f"body: {exc.detail}", "body")
    kind = {
        401: "Unauthorized",
        403: "Forbidden",
        404: "NotFound",
        405: "MethodNotAllowed",
        413: "BodyTooLarge",
        415: "UnsupportedMediaType",
    }.get(exc.status_code, "HTTPError")
    response = error_response(exc.status_code, kind, str(exc.detail))
    if exc.headers:
        response.headers.update(exc.headers)
    if exc.status_code == 405:
        response.headers["allow"] = ", ".join(_allowed_methods(request))
    return response


def _allowed_methods(request: Request) -> list[str]:
    """Every method served at this path (Starlette names only the first matching route's)."""
    methods: set[str] = set()
    for template, operations in request.app.openapi().get("paths", {}).items():
        if re.fullmatch(re.sub(r"\{[^}/]+\}", "[^/]+", template), request.url.path):
            methods |= {method.upper() for method in operations}
    return sorted(methods)


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unexpected error on %s %s", request.method, request.url.path)
    return error_response(500, "InternalError", "internal error; the server log has the details")


def install_error_handlers(app: FastAPI) -> None:
    """Register the handlers on ``app``."""
    app.add_exception_handler(ServiceError, _service_error)
    app.add_exception_handler(BusError, _bus_error)
    app.add_exception_handler(StoreError, _store_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(Exception, _unexpected)
