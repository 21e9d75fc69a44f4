"""Publishing events over HTTP (the websocket can publish too)."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, Query, Request

from txrobot.services.exceptions import InvalidArgument, UnknownEventType
from txrobot.shared.catalogue import Catalogue
from txrobot.shared.models import Event

from ._deps import plane_of
from ._errors import ERROR_RESPONSES
from .schemas import ErrorBody, EventPage, EventRequest, LoggedEventView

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


@router.get(
    "/events",
    response_model=EventPage,
    responses={410: {"model": ErrorBody, "description": "Events after that id were dropped by retention"}},
)
async def list_events(
    request: Request,
    after: int = Query(0, ge=0, le=2**62, description="Return events with ids above this one"),
    limit: int = Query(100, ge=1, le=1000, description="Most events in the page"),
) -> EventPage:
    """A page of the event log, oldest first; page on with ``after=`` the last id returned.

    Liveness (poses, task progress) is not logged. ``410`` when retention dropped events after ``after``.
    """
    log = plane_of(request).events
    if log is None:
        raise InvalidArgument(
            "this gateway keeps no event log (its bus numbers no events: neither in-process nor NATS)",
            field="after",
        )
    events = await log.page(after, limit)
    return EventPage(
        events=[LoggedEventView.of(e) for e in events],
        last_id=await log.horizon(),
        oldest_id=await log.oldest_id(),
    )
