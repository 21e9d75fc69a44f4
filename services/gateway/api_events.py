"""Publishing events over HTTP (the websocket can publish too)."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, Request

from txrobot.services.exceptions import InvalidArgument, UnknownEventType
from txrobot.shared.catalogue import Catalogue
from txrobot.shared.models import Event

from ._deps import plane_of
from ._errors import ERROR_RESPONSES
from .schemas import EventRequest

__all__ = ["check_publishable", "router"]

router = APIRouter(tags=["events"], responses=ERROR_RESPONSES)


def check_publishable(catalogue: Catalogue, event_type: str, payload: Any, max_bytes: int) -> None:
    """Raise unless a client may publish this event."""
    if not catalogue.is_publishable(event_type):
        known = ", ".join(sorted(t for t in catalogue.event_types if catalogue.is_publishable(t)))
        raise UnknownEventType(f"clients may not publish {event_type!r} (allowed: {known})", field="type")
    if not isinstance(payload, dict):
        raise InvalidArgument("payload must be a JSON object", field="payload")
    try:
        size = len(json.dumps(payload, allow_nan=False))
    except ValueError as exc:  # NaN and Infinity are not JSON; subscribers could not parse them
        raise InvalidArgument(f"payload is not strict JSON: {exc}", field="payload") from exc
    if size > max_bytes:
        raise InvalidArgument(f"payload over {max_bytes} bytes", field="payload")


@router.post("/events", response_model=Event, status_code=202)
async def publish_event(request: Request, body: EventRequest) -> Event:
    """Publish an event (e.g. PersonFall) on the bus; triggers react to it."""
    plane = plane_of(request)
    check_publishable(
        plane.catalogue, body.type, body.payload, request.app.state.config.max_event_payload_bytes
    )
    return await plane.bus.publish(body.type, body.payload, source="api")
