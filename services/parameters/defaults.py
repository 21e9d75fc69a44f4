"""The parameters every deployment has.

``map.locations`` starts from the map's named locations,
:data:`~txrobot.shared.locations.DEFAULT_LOCATIONS` (re-exported here), the
names and coordinates that the LLM prompt, the evaluation set and the twin's
apartment use too.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from txrobot.shared.locations import DEFAULT_LOCATIONS

from .service import ParameterSpec

__all__ = ["DEFAULT_LOCATIONS", "Location", "default_parameters"]


class Location(BaseModel):
    """A named point of the map, in centimetres in the map frame."""

    model_config = ConfigDict(extra="forbid")

    x_cm: float = Field(ge=-100_000, le=100_000)
    """Map-frame x."""
    y_cm: float = Field(ge=-100_000, le=100_000)
    """Map-frame y."""


LocationName = Annotated[str, Field(min_length=1, max_length=64)]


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
            dict[LocationName, Location],
            DEFAULT_LOCATIONS,
            "Named locations of the map (name -> map-frame centimetres).",
        ),
    ]
