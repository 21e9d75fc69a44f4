"""Simulated robots: the MuJoCo digital twin of the Loomo and its apartment, and the Loomo test double.

The names are imported on first use, so that the timing-only test double
(:class:`FakeLoomo`) and the failure codes do not load MuJoCo.
"""

from typing import TYPE_CHECKING

from txrobot.shared._lazy import lazy_exports

if TYPE_CHECKING:
    from ._params import drive_target
    from .apartment import APARTMENT, Apartment, Box, Room
    from .controller import FollowerConfig, PathFollower, RotateInPlace
    from .exceptions import FailureCode, failure_code
    from .fake_loomo import FakeLoomo, LoomoLimits
    from .grid import OccupancyGrid
    from .mjcf import world_mjcf
    from .planner import Path, PathPlanner
    from .sensors import Sighting
    from .sim_loomo import SimLoomo
    from .spec import LOOMO, LoomoSpec
    from .twin_map import MapConfig, TwinMap, twin_map
    from .user import SimulatedUser
    from .world import Pose, SimConfig, SimWorld

__all__ = [
    "APARTMENT",
    "LOOMO",
    "Apartment",
    "Box",
    "FailureCode",
    "FakeLoomo",
    "FollowerConfig",
    "LoomoLimits",
    "LoomoSpec",
    "MapConfig",
    "OccupancyGrid",
    "Path",
    "PathFollower",
    "PathPlanner",
    "Pose",
    "Room",
    "RotateInPlace",
    "Sighting",
    "SimConfig",
    "SimLoomo",
    "SimWorld",
    "SimulatedUser",
    "TwinMap",
    "drive_target",
    "failure_code",
    "twin_map",
    "world_mjcf",
]

lazy_exports(
    __name__,
    {
        "._params": ("drive_target",),
        ".apartment": ("APARTMENT", "Apartment", "Box", "Room"),
        ".controller": ("FollowerConfig", "PathFollower", "RotateInPlace"),
        ".exceptions": ("FailureCode", "failure_code"),
        ".fake_loomo": ("FakeLoomo", "LoomoLimits"),
        ".grid": ("OccupancyGrid",),
        ".mjcf": ("world_mjcf",),
        ".planner": ("Path", "PathPlanner"),
        ".sensors": ("Sighting",),
        ".sim_loomo": ("SimLoomo",),
        ".spec": ("LOOMO", "LoomoSpec"),
        ".twin_map": ("MapConfig", "TwinMap", "twin_map"),
        ".user": ("SimulatedUser",),
        ".world": ("Pose", "SimConfig", "SimWorld"),
    },
)
