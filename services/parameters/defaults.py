"""The parameters every deployment has.

``map.locations`` starts from the map's named locations,
:data:`~txrobot.shared.locations.DEFAULT_LOCATIONS` (re-exported here), the
names and coordinates that the LLM prompt, the evaluation set and the twin's
apartment use too.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from txrobot.shared.locations import DEFAULT_LOCATIONS, MAP_DEPTH_CM, MAP_WIDTH_CM

from .service import ParameterSpec

__all__ = ["DEFAULT_LOCATIONS", "Location", "default_parameters"]


class Location(BaseModel):
    """A named point of the map, in centimetres in the map frame, inside the map's bounds."""

    model_config = ConfigDict(extra="forbid")

    x_cm: float = Field(ge=0, le=MAP_WIDTH_CM)
    """Map-frame x, 0..MAP_WIDTH_CM."""
    y_cm: float = Field(ge=0, le=MAP_DEPTH_CM)
    """Map-frame y, 0..MAP_DEPTH_CM."""


def _printable_name(name: str) -> str:
    if name != name.strip() or not name.isprintable():
        raise ValueError("a location name is printable, without spaces at either end")
    return name


#: 1-64 characters, printable, no space at either end ("living room", "T1").
LocationName = Annotated[str, Field(min_length=1, max_length=64), AfterValidator(_printable_name)]
#: At least one named location (a drive "to the kitchen" needs a map that names places).
Locations = Annotated[dict[LocationName, Location], Field(min_length=1, max_length=256)]


def default_parameters() -> list[ParameterSpec]:
    """Declarations of the built-in parameters."""
    return [
        ParameterSpec(
            "heartbeat.timeout",
            Annotated[float, Field(gt=0, le=3600)],
            3.0,
            "Seconds without a heartbeat after which a robot's resources go offline.",
        ),
        ParameterSpec(
            "map.locations",
            Locations,
            DEFAULT_LOCATIONS,
            "Named locations of the map (name -> map-frame centimetres inside the map; at least one).",
        ),
    ]
