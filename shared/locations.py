"""The map's named locations: one list for the LLM prompt, the evaluation set, the twin and the parameters.

Coordinates are map-frame centimetres in the twin's apartment
(:data:`~txrobot.twin.APARTMENT`); the parameter server's ``map.locations``
starts from them.
"""

from __future__ import annotations

__all__ = ["DEFAULT_LOCATIONS", "MAP_DEPTH_CM", "MAP_WIDTH_CM"]

MAP_WIDTH_CM = 1000.0
"""Extent of the map along x: points lie in [0, width] (the twin's apartment, 10 m)."""
MAP_DEPTH_CM = 1000.0
"""Extent of the map along y: points lie in [0, depth] (10 m)."""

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
"""Name -> ``{"x_cm", "y_cm"}`` in the map frame."""
