"""The Segway Loomo's physical facts as the twin models them.

Every part of the twin (the MJCF model, the occupancy grid's inflation, the
controller's limits, the task timings) reads these numbers from :data:`LOOMO`.
Its speed limits, head range and speaking rate are those of
:data:`~txrobot.shared.loomo.LOOMO_LIMITS` (:mod:`txrobot.shared.loomo`, the
home of what the rest of the system knows about a Loomo). Sources are listed
in ``docs/twin.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from txrobot.shared.loomo import LOOMO_LIMITS

__all__ = ["LOOMO", "LoomoSpec"]


@dataclass(frozen=True)
class LoomoSpec:
    """Physical facts and limits of one Loomo, in SI units unless the name says otherwise."""

    width_m: float = 0.573
    """Outer width across the two wheels (robot mode)."""
    depth_m: float = 0.31
    """Front-to-back depth of the base."""
    height_m: float = 0.65
    """Height in robot mode, head included."""
    mass_kg: float = 19.0
    """Total mass."""
    wheel_radius_m: float = 0.1334
    """Radius of the 10.5-inch tyres."""
    wheel_track_m: float = 0.48
    """Distance between the wheels' contact points (the differential drive's wheel base)."""
    max_linear_speed_m_s: float = LOOMO_LIMITS.drive_speed_cm_s / 100.0
    """Linear speed limit when driving autonomously indoors (the rider mode allows 18 km/h)."""
    max_angular_speed_deg_s: float = LOOMO_LIMITS.turn_speed_deg_s
    """Yaw-rate limit of the base."""
    max_linear_accel_m_s2: float = 1.0
    """Acceleration limit of the base (the balancing controller's comfortable range)."""
    head_pitch_deg: tuple[float, float] = LOOMO_LIMITS.head_pitch_deg
    """Head pitch range, positive = up."""
    head_yaw_deg: tuple[float, float] = LOOMO_LIMITS.head_yaw_deg
    """Head yaw range, positive = left."""
    head_speed_deg_s: float = 180.0
    """Head servo speed."""
    head_height_m: float = 0.6
    """Height of the head camera above the floor."""
    camera_fov_deg: float = 60.0
    """Horizontal field of view of the head's depth camera."""
    camera_range_m: float = 5.0
    """Range within which the head camera recognises a person."""
    seconds_per_word: float = LOOMO_LIMITS.seconds_per_word
    """Speaking time per word of the text-to-speech voice."""

    @property
    def radius_m(self) -> float:
        """Radius of the circle around the footprint: what the map is inflated by."""
        return math.hypot(self.width_m / 2, self.depth_m / 2)

    @property
    def max_wheel_speed_rad_s(self) -> float:
        """Wheel angular speed at the linear speed limit."""
        return self.max_linear_speed_m_s / self.wheel_radius_m


LOOMO = LoomoSpec()
"""The Loomo as the twin and the test double model it."""
