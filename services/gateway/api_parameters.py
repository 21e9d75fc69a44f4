"""Parameters: list, get, set."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from ._deps import plane_of
from ._errors import ERROR_RESPONSES
from .schemas import ParameterValue

__all__ = ["router"]

router = APIRouter(tags=["parameters"], responses=ERROR_RESPONSES)


@router.get("/parameters", response_model=dict[str, Any], summary="List parameters")
async def list_parameters(request: Request) -> dict[str, Any]:
    """Every parameter's current value."""
    return await plane_of(request).parameters.list()


@router.get("/parameters/{name}", response_model=ParameterValue, summary="Get a parameter")
async def get_parameter(request: Request, name: str) -> ParameterValue:
    """One parameter's value."""
    values = await plane_of(request).parameters.list()
    await plane_of(request).parameters.get(name)  # 404 for an unknown name
    return ParameterValue(name=name, value=values[name])


@router.put("/parameters/{name}", response_model=ParameterValue)
async def set_parameter(request: Request, name: str, body: ParameterValue) -> ParameterValue:
    """Validate and set a parameter; ``parameter.changed`` is published."""
    parameters = plane_of(request).parameters
    await parameters.set(name, body.value)
    return ParameterValue(name=name, value=(await parameters.list())[name])
