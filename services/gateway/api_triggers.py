"""Triggers: register, list, get, remove."""

from __future__ import annotations

from fastapi import APIRouter, Request

from txrobot.shared.models import Trigger

from ._deps import plane_of
from ._errors import ERROR_RESPONSES
from .schemas import TriggerRequest

__all__ = ["router"]

router = APIRouter(tags=["triggers"], responses=ERROR_RESPONSES)


@router.post("/triggers", response_model=Trigger, status_code=201)
async def register_trigger(request: Request, body: TriggerRequest) -> Trigger:
    """Register a trigger: on a matching event it registers its transaction."""
    return await plane_of(request).triggers.register(body.model_dump())


@router.get("/triggers", response_model=list[Trigger], summary="List triggers")
async def list_triggers(request: Request) -> list[Trigger]:
    """Every registered trigger, oldest first."""
    return await plane_of(request).triggers.list()


@router.get("/triggers/{trigger_id}", response_model=Trigger, summary="Get a trigger")
async def get_trigger(request: Request, trigger_id: str) -> Trigger:
    """One trigger, with how often it fired."""
    return await plane_of(request).triggers.get(trigger_id)


@router.delete("/triggers/{trigger_id}", response_model=Trigger)
async def remove_trigger(request: Request, trigger_id: str) -> Trigger:
    """Remove a trigger."""
    return await plane_of(request).triggers.remove(trigger_id)
