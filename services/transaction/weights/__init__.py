"""Pluggable attribute weights for the scheduler."""

from .base import AttributeWeight
from .prefer_robot import PreferRobot
from .straight_line import StraightLineDistance

__all__ = ["AttributeWeight", "PreferRobot", "StraightLineDistance", "default_weights"]


def default_weights() -> dict[str, AttributeWeight]:
    """The weights every transaction service knows without outside state."""
    return {PreferRobot.name: PreferRobot()}
