"""The parameters every deployment has, with the apartment's named locations.

The map's named locations live here so that the LLM prompt, the evaluation
set and the map all use the same names (the twin issue replaces the
coordinates with those of its MJCF apartment).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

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

DEFAULT_LOCATIONS: dict[str, dict[str, float]] = {
    "living room": {"x_cm": 250.0, "y_cm": 250.0},
    "kitchen": {"x_cm": 750.0, "y_cm": 250.0},
    "bedroom": {"x_cm": 250.0, "y_cm": 750.0},
    "bathroom": {"x_cm": 750.0, "y_cm": 750.0},
    "hallway": {"x_cm": 500.0, "y_cm": 500.0},
    "T1": {"x_cm": 150.0, "y_cm": 150.0},
    "T2": {"x_cm": 850.0, "y_cm": 150.0},
    "T3": {"x_cm": 500.0, "y_cm": 850.0},
}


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
