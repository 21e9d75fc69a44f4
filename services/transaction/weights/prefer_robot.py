"""A weight that prefers one named robot."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .base import AttributeWeight

__all__ = ["PreferRobot"]


class PreferRobot(AttributeWeight):
    """Weight 0 on the robot named by the argument, 1 elsewhere."""

    name = "prefer_robot"

    def validate(self, argument: str) -> None:
        if not argument:
            raise ValueError("prefer_robot needs a robot id as its argument")

    def weight(self, argument: str, tasks: Sequence[Any], robot: str) -> float:
        return 0.0 if robot == argument else 1.0
