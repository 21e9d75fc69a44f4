"""Parameter server: shared typed settings, published on change."""

from .defaults import DEFAULT_LOCATIONS, Location, default_parameters
from .service import ParameterService, ParameterSpec

__all__ = ["DEFAULT_LOCATIONS", "Location", "ParameterService", "ParameterSpec", "default_parameters"]
