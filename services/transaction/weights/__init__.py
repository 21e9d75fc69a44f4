"""Pluggable attribute weights for the scheduler."""

from .base import AttributeWeight
from .prefer_robot import PreferRobot

__all__ = ["AttributeWeight", "PreferRobot", "default_weights"]


def default_weights() -> dict[str, AttributeWeight]:
    """The weights every transaction service knows."""
    return {PreferRobot.name: PreferRobot()}
