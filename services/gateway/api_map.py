"""The apartment map for the browser page: walls, furniture and rooms of the twin, and the named locations."""

from __future__ import annotations

from fastapi import APIRouter, Request
from pydantic import BaseModel

from txrobot.twin import APARTMENT, Box

from ._deps import plane_of
from ._errors import ERROR_RESPONSES

__all__ = ["MapView", "Rect", "router"]

router = APIRouter(tags=["map"], responses=ERROR_RESPONSES)


class Rect(BaseModel):
    """An axis-aligned rectangle of the floor plan (map centimetres)."""

    name: str
    x_cm: float
    """Centre x."""
    y_cm: float
    """Centre y."""
    half_x_cm: float
    half_y_cm: float


class RoomView(BaseModel):
    """A labelled room."""

    name: str
    x_range_cm: tuple[float, float]
    y_range_cm: tuple[float, float]


class MapView(BaseModel):
    """Everything static on the map, plus the named locations as they are now."""

    width_cm: float
    depth_cm: float
    walls: list[Rect]
    furniture: list[Rect]
    rooms: list[RoomView]
    locations: dict[str, dict[str, float]]
    """Name → ``{x_cm, y_cm}`` (the ``map.locations`` parameter)."""


def _rect(box: Box) -> Rect:
    return Rect(name=box.name, x_cm=box.x_cm, y_cm=box.y_cm, half_x_cm=box.half_x_cm, half_y_cm=box.half_y_cm)


@router.get("/map", response_model=MapView)
async def get_map(request: Request) -> MapView:
    """The twin's apartment (thesis figure 3.6) and the named locations, in map centimetres."""
    apartment = APARTMENT
    return MapView(
        width_cm=apartment.width_cm,
        depth_cm=apartment.depth_cm,
        walls=[_rect(box) for box in apartment.walls],
        furniture=[_rect(box) for box in apartment.furniture],
        rooms=[
            RoomView(name=r.name, x_range_cm=r.x_range_cm, y_range_cm=r.y_range_cm) for r in apartment.rooms
        ],
        locations={
            name: {"x_cm": float(p["x_cm"]), "y_cm": float(p["y_cm"])}
            for name, p in (await plane_of(request).map_locations()).items()
        },
    )
